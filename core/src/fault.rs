//! How far an estimate can be trusted, and what went wrong with a camera, as `Copy` data.

/// How far an estimate can be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Every camera delivered and enough map elements were in range.
    Ok,
    /// Refined, but with cameras missing, bad frames, an unsynchronized set, or a map denser
    /// than the model reads (a longitudinal cue left out of the encoder's slots, or more
    /// vectors than the head's splat capacity).
    Degraded,
    /// Too few map elements in range: the initial pose is passed through, flagged.
    Unconstrained,
}

/// Why one camera gave no features to a step (the step goes on without it, degraded).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraFault {
    /// The source delivered no frame for this camera in the set.
    NoFrame,
    /// The frame could not be decoded (a corrupt JPEG, a wrong length).
    Decode,
    /// The decoded frame could not be cropped and resized to the model's input.
    Resize,
    /// The trunk failed on this camera's image.
    Inference,
}

impl CameraFault {
    /// The name the records use (the serde name).
    pub const fn as_str(self) -> &'static str {
        match self {
            CameraFault::NoFrame => "no_frame",
            CameraFault::Decode => "decode",
            CameraFault::Resize => "resize",
            CameraFault::Inference => "inference",
        }
    }
}

impl core::fmt::Display for CameraFault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One camera's fault in one step: the rig index of the camera and what went wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CameraFaultAt {
    /// The camera's index in the rig (and in the frame set).
    pub camera: u8,
    pub fault: CameraFault,
}
