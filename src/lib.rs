//! vrprops: turn a real object, rigid or soft, into a tracked virtual prop for VR and AR.
//!
//! The crate is laid out by pipeline stage (the data contracts: `docs/design.md`): [`mesh`]
//! imports and exports triangle meshes, [`fem`] simulates deformations, [`align`] and
//! [`blendshape`] make the shape model, [`dataset`] and `train` (feature `train`) make the
//! network, [`prop`] is the package contract, [`capture`], [`vision`] and [`track`] are the run
//! time, [`ffi`] its C API; [`camera`] is the pinhole and D435 model shared by rendering and
//! tracking, [`math`] holds the nalgebra aliases.
//!
//! Unsafe code is denied everywhere but the C boundary, [`ffi`], and the calls out into
//! librealsense that realsense-rust does not wrap (`capture::realsense::sys`, feature
//! `realsense`).
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod align;
pub mod blendshape;
pub mod camera;
pub mod capture;
pub mod dataset;
pub mod fem;
pub mod ffi;
pub mod fsio;
#[doc(hidden)]
pub mod fuzzing;
pub mod math;
pub mod mesh;
pub mod npy;
pub mod progress;
pub mod prop;
pub mod render;
pub mod report;
pub mod rng;
pub mod stages;
pub mod stats;
pub mod track;
#[cfg(feature = "train")]
pub mod train;
pub mod vision;
