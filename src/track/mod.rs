//! The run-time half: prediction through ONNX Runtime ([`predict`]), target decoding
//! ([`params`]), temporal filters ([`filter`]) and the tracker with its background threads
//! ([`tracker`]), several of them on one [`camera`]; [`eval`] measures a model on a synthetic test set.

pub mod camera;
pub mod clock;
pub mod eval;
pub(crate) mod feed;
pub mod filter;
/// The network's output layout belongs to the prop's contract ([`crate::prop::params`]).
pub use crate::prop::params;
pub mod predict;
pub mod refine;
pub mod registration;
pub mod session;
pub mod tracker;

pub use camera::Camera;
pub use params::{Decoded, ParamLayout, RotationFrame, RotationRepr};
pub use predict::{image_to_chw, ExecutionProvider, PredictError, Predictor, PredictorOptions};
pub use tracker::{
    robust_depth_m, Latency, Pipeline, RunState, TrackError, TrackState, TrackStatus, Tracker,
    TrackerOptions,
};
