//! Timestamp rules of a frame set: each camera's stamps advance, and a set's frames lie
//! within a tolerance of each other.

use crate::error::CaptureError;
use crate::frame::{FrameSet, MAX_CAMS};

/// The default spread allowed within a set: a third of a frame at 30 Hz, so two frames of one
/// camera never both qualify.
pub const DEFAULT_TOLERANCE_NS: u64 = 10_000_000;

/// Per-camera last stamps and the set tolerance.
#[derive(Debug, Clone)]
pub struct Synchronizer {
    last: [Option<u64>; MAX_CAMS],
    tolerance_ns: u64,
}

impl Synchronizer {
    pub fn new(tolerance_ns: u64) -> Synchronizer {
        Synchronizer {
            last: [None; MAX_CAMS],
            tolerance_ns,
        }
    }

    pub fn tolerance_ns(&self) -> u64 {
        self.tolerance_ns
    }

    /// Accepts camera `cam`'s next stamp, or says why not: a stamp equal to or older than the
    /// camera's previous one is a repeated or out-of-order frame.
    pub fn accept(&mut self, cam: usize, camera: &str, stamp_ns: u64) -> Result<(), CaptureError> {
        let Some(last) = self.last.get_mut(cam) else {
            return Err(CaptureError::CameraCount {
                what: "synchronizer".into(),
                expected: MAX_CAMS,
                actual: cam + 1,
            });
        };
        if let Some(prev) = *last
            && stamp_ns <= prev
        {
            return Err(CaptureError::Stamp {
                camera: camera.to_string(),
                reason: format!(
                    "timestamp {stamp_ns} ns does not advance past the previous frame's {prev} ns (repeated or out of order)"
                ),
            });
        }
        *last = Some(stamp_ns);
        Ok(())
    }

    /// Forgets a camera's history (after a reopen, whose clock may restart).
    pub fn forget(&mut self, cam: usize) {
        if let Some(l) = self.last.get_mut(cam) {
            *l = None;
        }
    }

    /// The present camera with the oldest frame, if the present frames spread over more than
    /// the tolerance; `None` when the set is synchronized.
    pub fn oldest_out_of_tolerance(&self, set: &FrameSet) -> Option<usize> {
        let present = set.slots.iter().enumerate().filter(|(_, s)| s.present);
        let (mut lo, mut hi) = (None::<(usize, u64)>, 0u64);
        for (i, s) in present {
            hi = hi.max(s.stamp_ns);
            if lo.is_none_or(|(_, t)| s.stamp_ns < t) {
                lo = Some((i, s.stamp_ns));
            }
        }
        lo.filter(|&(_, t)| hi - t > self.tolerance_ns)
            .map(|(i, _)| i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::PixelFormat;
    use crate::frame::StreamSpec;

    fn set(stamps: &[Option<u64>]) -> FrameSet {
        let specs: Vec<StreamSpec> = (0..stamps.len())
            .map(|i| StreamSpec {
                camera: format!("C{i}"),
                width: 2,
                height: 1,
                format: PixelFormat::Rgb24,
            })
            .collect();
        let mut s = FrameSet::new(&specs).unwrap();
        for (slot, st) in s.slots.iter_mut().zip(stamps) {
            if let Some(t) = st {
                slot.fill(&[0; 6], *t, 0).unwrap();
            }
        }
        s
    }

    #[test]
    fn repeated_and_out_of_order_stamps_are_named_errors() {
        let mut s = Synchronizer::new(DEFAULT_TOLERANCE_NS);
        s.accept(0, "CAM_A", 100).unwrap();
        s.accept(0, "CAM_A", 200).unwrap();
        let e = s.accept(0, "CAM_A", 200).unwrap_err();
        assert!(
            e.to_string().contains("CAM_A") && e.to_string().contains("repeated"),
            "{e}"
        );
        assert!(s.accept(0, "CAM_A", 150).is_err());
        // Another camera has its own history.
        s.accept(1, "CAM_B", 150).unwrap();
        s.forget(0);
        s.accept(0, "CAM_A", 10).unwrap();
    }

    #[test]
    fn the_oldest_frame_is_named_when_a_set_spreads_too_far() {
        let s = Synchronizer::new(10);
        assert_eq!(
            s.oldest_out_of_tolerance(&set(&[Some(100), Some(105), Some(110)])),
            None
        );
        assert_eq!(
            s.oldest_out_of_tolerance(&set(&[Some(100), Some(95), Some(111)])),
            Some(1)
        );
        // Absent cameras do not count.
        assert_eq!(
            s.oldest_out_of_tolerance(&set(&[Some(100), None, Some(104)])),
            None
        );
    }
}
