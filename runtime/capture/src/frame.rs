//! Frames and frame sets whose buffers are allocated once, at start.

use crate::error::CaptureError;
use crate::format::PixelFormat;

/// Most cameras in a set (the rig and model limit; defined in `bevloc-core`).
pub use bevloc_core::{MAX_CAMS, Pose2};

/// What one camera delivers: its name, size and format.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct StreamSpec {
    pub camera: String,
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
}

impl StreamSpec {
    /// Checks that the size and format make sense together.
    pub fn validate(&self) -> Result<(), CaptureError> {
        let bad = |reason: String| CaptureError::BadCamera {
            camera: self.camera.clone(),
            reason,
        };
        if self.width == 0 || self.height == 0 || self.width > 8192 || self.height > 8192 {
            return Err(bad(format!(
                "impossible resolution {}x{} (1..=8192 each)",
                self.width, self.height
            )));
        }
        if self.format == PixelFormat::Yuyv && !self.width.is_multiple_of(2) {
            return Err(bad(format!("YUYV needs an even width, got {}", self.width)));
        }
        Ok(())
    }
}

/// One camera's frame in a set: a byte buffer with fixed capacity, its stamp and whether the
/// camera delivered at all this time.
#[derive(Debug, Clone)]
pub struct FrameSlot {
    pub spec: StreamSpec,
    data: Vec<u8>,
    len: usize,
    /// Capture time, nanoseconds (the device's buffer timestamp, or the source's clock).
    pub stamp_ns: u64,
    /// The source's frame counter for this camera.
    pub sequence: u64,
    /// False when the camera gave no frame for this set (the set is then degraded).
    pub present: bool,
}

impl FrameSlot {
    /// A slot with room for the largest frame of `spec`.
    pub fn new(spec: StreamSpec) -> Result<FrameSlot, CaptureError> {
        spec.validate()?;
        let cap = spec.format.max_len(spec.width, spec.height);
        Ok(FrameSlot {
            spec,
            data: vec![0; cap],
            len: 0,
            stamp_ns: 0,
            sequence: 0,
            present: false,
        })
    }

    /// The frame's bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.data[..self.len]
    }

    /// Copies a delivered frame in, checking its length for the format. Allocates nothing.
    pub fn fill(&mut self, bytes: &[u8], stamp_ns: u64, sequence: u64) -> Result<(), CaptureError> {
        self.check_len(bytes.len())?;
        self.data[..bytes.len()].copy_from_slice(bytes);
        self.commit(bytes.len(), stamp_ns, sequence)
    }

    /// A frame of `len` bytes fits the format (exact for raw formats, 1..=capacity for MJPEG);
    /// otherwise the slot is marked absent and the error names the camera.
    fn check_len(&mut self, len: usize) -> Result<(), CaptureError> {
        let s = &self.spec;
        let ok = match s.format.frame_len(s.width, s.height) {
            Some(n) => len == n,
            None => len > 0 && len <= self.data.len(),
        };
        if ok {
            return Ok(());
        }
        self.present = false;
        Err(CaptureError::FrameLength {
            camera: s.camera.clone(),
            format: s.format,
            width: s.width,
            height: s.height,
            expected: s.format.max_len(s.width, s.height),
            actual: len,
        })
    }

    /// The whole buffer, for a source that writes in place (then [`FrameSlot::commit`]).
    pub fn buffer_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// Marks `len` bytes written in place by [`FrameSlot::buffer_mut`] as a frame.
    pub fn commit(&mut self, len: usize, stamp_ns: u64, sequence: u64) -> Result<(), CaptureError> {
        self.check_len(len)?;
        self.len = len;
        self.stamp_ns = stamp_ns;
        self.sequence = sequence;
        self.present = true;
        Ok(())
    }

    /// Marks the camera absent from this set.
    pub fn mark_missing(&mut self) {
        self.present = false;
        self.len = 0;
    }
}

/// One frame per camera, in rig order, plus what the source knows about the vehicle.
#[derive(Debug, Clone)]
pub struct FrameSet {
    pub slots: heapless::Vec<FrameSlot, MAX_CAMS>,
    /// The set's stamp: the newest frame's, nanoseconds.
    pub stamp_ns: u64,
    /// The initial `world_from_vehicle` for this set, if the source has one (simulation,
    /// replay): plain data, so capture stays free of the pose algebra.
    pub initial: Option<Pose2>,
    /// The true `world_from_vehicle`, if known (simulation, annotated replay).
    pub truth: Option<Pose2>,
    /// Frames the source dropped while assembling this set (out of tolerance), reported so
    /// that no frame is lost silently.
    pub dropped: u32,
    /// The present frames still spread over more than the source's tolerance after it tried
    /// to resynchronize (the set is then degraded).
    pub unsynchronized: bool,
}

impl FrameSet {
    /// A set with one slot per stream, buffers allocated now.
    pub fn new(streams: &[StreamSpec]) -> Result<FrameSet, CaptureError> {
        if streams.is_empty() || streams.len() > MAX_CAMS {
            return Err(CaptureError::CameraCount {
                what: "frame set".into(),
                expected: MAX_CAMS,
                actual: streams.len(),
            });
        }
        let mut slots = heapless::Vec::new();
        for s in streams {
            // Cannot overflow: the length was checked against the capacity above.
            let _ = slots.push(FrameSlot::new(s.clone())?);
        }
        Ok(FrameSet {
            slots,
            stamp_ns: 0,
            initial: None,
            truth: None,
            dropped: 0,
            unsynchronized: false,
        })
    }

    /// The stream specs, in order.
    pub fn streams(&self) -> impl Iterator<Item = &StreamSpec> {
        self.slots.iter().map(|s| &s.spec)
    }

    /// Number of cameras whose frame is present.
    pub fn present(&self) -> usize {
        self.slots.iter().filter(|s| s.present).count()
    }

    /// Clears per-set state before a source fills it.
    pub fn reset(&mut self) {
        for s in self.slots.iter_mut() {
            s.mark_missing();
        }
        self.stamp_ns = 0;
        self.initial = None;
        self.truth = None;
        self.dropped = 0;
        self.unsynchronized = false;
    }
}
