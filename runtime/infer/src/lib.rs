//! The model bundle of bevloc and its inference with tract.
//!
//! A bundle is a folder with `manifest.json`, `trunk.onnx` (one camera: u8 image to feature
//! map), `view.onnx` (all feature maps to the cameras' top views) and `head.onnx` (the fused
//! BEV grid and the map tensor to the pose offset, and optionally its per-axis sigma), as
//! `model/` exports it; the view fusion between the last two is [`ViewFusion`], with the
//! rig's warp tables. [`Bundle::open`] checks
//! the manifest, each file's size and SHA-256, and each graph's interface before tract
//! optimizes it, and cuts two graphs for the two cores (`split`): the view graph into one
//! graph per camera, the head at the manifest's `head_split` into its map branch, its BEV
//! branch and its decoder. [`TrunkRunner`] and [`HeadRunner`] then run the plans with input
//! buffers allocated once, the second core's share on a [`Worker`].

pub mod bundle;
pub mod correlation;
mod correlation_graph;
pub mod engine;
pub mod error;
pub mod fusion;
pub mod golden;
pub mod kept_packs;
pub mod manifest;
pub mod profile;
mod split;
pub mod worker;

pub use bundle::{
    Bundle, DecoderFeed, HeadPlans, MANIFEST_FILE, MAX_CAMS, NativeDecoder, feature_input,
    parse_manifest,
};
pub use correlation::{Correlation, CorrelationSpec};
pub use engine::{HeadRunner, HeadStages, HeadTables, MapInputs, TrunkRunner};
pub use error::{BundleError, InferError};
pub use fusion::ViewFusion;
pub use golden::Golden;
pub use manifest::{IpmGrid, Manifest, MapTensorLayout, TensorSpec, ViewKind};
pub use profile::{GraphProfile, OpTime, ProfileBy, profile_bundle};
/// tract's value type, in which the trunk hands its features to the head.
pub use tract_onnx::prelude::{TValue, Tensor};
pub use worker::{Worker, WorkerPanicked};
