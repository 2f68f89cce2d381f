//! bevloc's runtime: six camera frames, an initial pose and the HD map in; the refined pose
//! out, on two cores, with every buffer allocated at start.
//!
//! - [`Localizer`]: the step (decode, crop and resize, trunk per camera on two lanes, map
//!   query and encoding, head, SE(2) composition) and its [`PoseEstimate`].
//! - frame sources: replay and V4L2 in `bevloc-capture`; the simulated one is
//!   `bevloc_sim::SimFrameSource`, which this crate does not link (the ECU build has no
//!   simulator).
//! - [`pose`]: SE(2) helpers (ISO 8855 vehicle frame, yaw counter-clockwise, radians).

pub mod localizer;
pub mod pose;
pub use bevloc_infer::worker;

pub use bevloc_capture as capture;
pub use bevloc_infer as infer;
pub use localizer::{
    Localizer, LocalizerOptions, SetupError, StepError, bev_range, view_tables, warp_spec,
};
pub use pose::{
    CameraFault, CameraFaultAt, Latency, Pose2, PoseEstimate, Status, error_in_vehicle, isometry,
    pose2, refine, relative,
};
