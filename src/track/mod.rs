//! The run-time half: prediction through ONNX Runtime ([`predict`]); the tracker (capture,
//! filtering, background thread) arrives with its issue.

pub mod eval;
pub mod params;
pub mod predict;

pub use params::{Decoded, ParamLayout, RotationRepr};
pub use predict::{image_to_chw, PredictError, Predictor, PredictorOptions};
