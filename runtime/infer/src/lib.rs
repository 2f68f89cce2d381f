//! The model bundle of bevloc and its inference with tract.
//!
//! A bundle is a folder with `manifest.json`, `trunk.onnx` (one camera: u8 image to feature
//! map) and `head.onnx` (all features, the rig's warp tables and the map tensor to the pose
//! offset), as `model/` exports it. [`Bundle::open`] checks the manifest, each file's size
//! and SHA-256, and each graph's interface before tract optimizes it; [`TrunkRunner`] and
//! [`HeadRunner`] then run the plans with input buffers allocated once.

pub mod bundle;
pub mod engine;
pub mod error;
pub mod golden;
pub mod manifest;
pub mod profile;

pub use bundle::{Bundle, MANIFEST_FILE, MAX_CAMS, feature_input};
pub use engine::{HeadRunner, HeadTables, MapInputs, TrunkRunner};
pub use error::{BundleError, InferError};
pub use golden::Golden;
pub use manifest::{Manifest, TensorSpec};
pub use profile::{GraphProfile, OpTime, profile_bundle};
/// tract's value type, in which the trunk hands its features to the head.
pub use tract_onnx::prelude::{TValue, Tensor};
