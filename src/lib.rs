//! vrprops: turn a real object, rigid or soft, into a tracked virtual prop for VR and AR.
//!
//! The crate is laid out by pipeline stage (see `DESIGN.md` and the README): [`mesh`] imports
//! and exports triangle meshes, [`camera`] is the pinhole camera model shared by rendering and
//! tracking, [`math`] holds the nalgebra aliases. Later stages (fem, align, blendshape, render,
//! vision, dataset, train, track, capture, prop, ffi) arrive as their own modules.
//!
//! Unsafe code is denied everywhere but the C boundary, [`ffi`].
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod align;
pub mod blendshape;
pub mod build;
pub mod camera;
pub mod capture;
pub mod dataset;
pub mod fem;
pub mod ffi;
pub mod fsio;
pub mod math;
pub mod mesh;
pub mod npy;
pub mod prop;
pub mod render;
pub mod report;
pub mod rng;
pub mod track;
#[cfg(feature = "train")]
pub mod train;
pub mod vision;
