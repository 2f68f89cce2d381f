//! Capture errors, each naming the camera or file at fault.

use bevloc_core::ErrorKind;
use std::path::PathBuf;

use crate::format::PixelFormat;

/// A frame, a frame set or a source that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// A frame's byte length does not fit its declared format and size.
    #[error(
        "camera {camera}: {format} frame of {width}x{height} has {actual} bytes, expected {expected}"
    )]
    FrameLength {
        camera: String,
        format: PixelFormat,
        width: u32,
        height: u32,
        expected: usize,
        actual: usize,
    },
    /// A frame's size or format differs from what the camera was opened with.
    #[error("camera {camera}: frame is {found}, the camera was set up for {expected}")]
    FrameShape {
        camera: String,
        expected: String,
        found: String,
    },
    /// An MJPEG frame cannot be decoded (truncated, corrupt, or not a JPEG).
    #[error("camera {camera}: MJPEG frame cannot be decoded: {reason}")]
    Jpeg { camera: String, reason: String },
    /// A camera's settings cannot be used (odd YUYV width, zero size).
    #[error("camera {camera}: {reason}")]
    BadCamera { camera: String, reason: String },
    /// Wrong number of cameras for the rig or the model.
    #[error("{what}: {expected} cameras expected, {actual} given")]
    CameraCount {
        what: String,
        expected: usize,
        actual: usize,
    },
    /// A frame's timestamp does not advance (repeated, out of order) or is too old.
    #[error("camera {camera}: {reason}")]
    Stamp { camera: String, reason: String },
    /// A replay file cannot be read or parsed.
    #[error("{path}: {reason}")]
    Replay { path: PathBuf, reason: String },
    /// A V4L2 device cannot be opened, configured or streamed.
    #[error("camera {camera} ({device}): {reason}")]
    Device {
        camera: String,
        device: String,
        reason: String,
    },
}

impl CaptureError {
    /// The kind of failure: a camera device that fails is the system's; a frame, stamp, camera
    /// list or replay folder that is wrong is the caller's input.
    pub fn kind(&self) -> ErrorKind {
        match self {
            CaptureError::Device { .. } => ErrorKind::System,
            CaptureError::FrameLength { .. }
            | CaptureError::FrameShape { .. }
            | CaptureError::Jpeg { .. }
            | CaptureError::BadCamera { .. }
            | CaptureError::CameraCount { .. }
            | CaptureError::Stamp { .. }
            | CaptureError::Replay { .. } => ErrorKind::Input,
        }
    }
}
