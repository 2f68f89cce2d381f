//! The synthetic multi-camera world of bevloc.
//!
//! [`scene`] turns an HD map into what is physically on the ground and around it; [`look`]
//! draws the seeded randomisation of one sample (light, wear, occluders, jitter); [`render`]
//! ray-casts each camera's pixels into the scene; [`sim_world`] is the map variant the scene is
//! built from, and the one the network is given. [`trajectory`] samples vehicle poses along
//! lanelets with the training perturbation, and [`dataset`] writes model-ready shards.

// Rendering: scene -> look -> render.
pub mod look;
pub mod render;
pub mod scene;
pub mod world;

// Datasets: trajectory -> dataset.
pub mod dataset;
pub mod trajectory;

// The simulator as a camera frame source (demo, eval, a simulated `run`, recordings).
pub mod frame_source;

// Procedural Lanelet2 towns.
pub mod town;

// The ceiling the data allows: brute-force localization on the renderer's ground truth.
pub mod oracle;

// Which places make up the training, validation and test splits.
pub mod places;

// Re-exports of the rendering side:
pub use look::{Look, MAX_JITTER_ROTATION_RAD, MAX_JITTER_TRANSLATION_M, REFERENCE_FOCAL_PX};
pub use render::{CameraImage, MAX_SUPERSAMPLE, RenderError, RenderOptions, Renderer};
pub use scene::{GroundClass, PixelClass, Scene, SceneStats};
pub use world::sim_world;

// Re-exports of the dataset side:
pub use dataset::{
    DatasetError, DatasetIndex, DatasetMeta, DatasetOptions, InputFile, SampleSource, SimSource,
    WritePlan, write_dataset,
};
pub use frame_source::{SimFrameError, SimFrameOptions, SimFrameSource, SimPath};
pub use town::{
    SeedCheck, Town, TownError, TownOptions, TownSummary, check_seeds, generate_town, write_town,
};
pub use trajectory::{
    Perturbation, PerturbedPose, RouteSpec, SamplePose, Split, TrajectoryConfig, TrajectoryError,
    TrajectorySampler,
};
