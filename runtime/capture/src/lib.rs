//! Camera frames for bevloc: where they come from and how they become RGB.
//!
//! A [`FrameSource`] (a [`ReplaySource`] folder, a [`CameraSource`] of N live cameras, V4L2
//! devices on the car (`V4l2Source`), or the simulator in `bevloc-sim`) fills a caller-owned
//! [`FrameSet`] whose buffers were allocated once; a [`Decoder`] per camera turns each frame into RGB8 for the preprocessor.
//! Every error names the camera (or file) at fault; a camera that gives no frame leaves its
//! slot absent, and the set is reported degraded rather than dropped.

pub mod camera;
pub mod decode;
pub mod error;
pub mod format;
pub mod frame;
pub mod replay;
pub mod source;
pub mod sync;
#[cfg(all(feature = "v4l2", target_os = "linux"))]
pub mod v4l2;

pub use camera::{
    CameraConfig, CameraDriver, CameraOptions, CameraSource, CameraStream, DriverFrame,
};
pub use decode::{Decoder, yuyv_to_rgb};
pub use error::CaptureError;
pub use format::PixelFormat;
pub use frame::{FrameSet, FrameSlot, MAX_CAMS, Pose2, StreamSpec};
pub use replay::{ReplaySource, ReplayWriter};
pub use source::FrameSource;
pub use sync::{DEFAULT_TOLERANCE_NS, Synchronizer};
#[cfg(all(feature = "v4l2", target_os = "linux"))]
pub use v4l2::{V4l2Driver, V4l2Source, V4l2Stream};
