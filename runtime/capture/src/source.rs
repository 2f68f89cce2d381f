//! The one interface every frame source implements.

use crate::error::CaptureError;
use crate::frame::{FrameSet, StreamSpec};

/// Something that delivers synchronized frame sets: a simulator, a replay folder, V4L2
/// devices. A source fills a caller-owned [`FrameSet`] (made from [`FrameSource::streams`]) so
/// that its buffers are allocated once.
pub trait FrameSource {
    /// The cameras, in rig order.
    fn streams(&self) -> &[StreamSpec];

    /// Fills `set` with the next set. Returns `Ok(false)` at the end of a finite source. A
    /// camera that gives no frame leaves its slot absent (`present == false`): the set is
    /// still returned, degraded, so no frame set is lost silently.
    fn next_set(&mut self, set: &mut FrameSet) -> Result<bool, CaptureError>;
}
