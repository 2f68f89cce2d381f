//! Which longitudinal cues the cameras resolve at a pose.
//!
//! A cue is "in view" when some camera resolves a point of it at
//! [`MIN_PX_PER_M`](super::MIN_PX_PER_M) or better ([`Oracle::sees`]): a point of a stop line
//! or crossing (sampled every [`CUE_STEP_M`] along its runs), a pole's foot, or the real end of
//! a mapped dash. The same definition gives the split statistics and the oracle's per-cue
//! figures.

use bevloc_map::{ElementClass, LocalMap};
use nalgebra::Point2;
use serde::Serialize;

use super::Oracle;

/// Sampling step along stop lines and crossing outlines, metres.
pub const CUE_STEP_M: f64 = 0.25;

/// The longitudinal cues in view at one pose.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct CuesInView {
    pub stop_line: bool,
    pub crossing: bool,
    pub pole: bool,
    /// A real dash end (start or end of a mapped dash part).
    pub dash_end: bool,
}

impl CuesInView {
    /// True if any cue is in view.
    pub fn any(&self) -> bool {
        self.stop_line || self.crossing || self.pole || self.dash_end
    }

    /// The cue kinds' names and flags, in report order.
    pub fn named(&self) -> [(&'static str, bool); 4] {
        [
            ("stop_line", self.stop_line),
            ("crossing", self.crossing),
            ("pole", self.pole),
            ("dash_end", self.dash_end),
        ]
    }
}

fn any_point_seen(oracle: &Oracle, pts: &[[f32; 2]]) -> bool {
    let seen = |p: [f64; 2]| oracle.sees(&Point2::new(p[0], p[1]));
    if pts.len() == 1 {
        return seen([pts[0][0] as f64, pts[0][1] as f64]);
    }
    pts.windows(2).any(|w| {
        let a = [w[0][0] as f64, w[0][1] as f64];
        let b = [w[1][0] as f64, w[1][1] as f64];
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (len / CUE_STEP_M).ceil().max(1.0) as usize;
        (0..=n).any(|k| {
            let t = k as f64 / n as f64;
            seen([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])])
        })
    })
}

/// The cues of `local` (a query at the true pose, vehicle frame) that `oracle`'s cameras see.
pub fn cues_in_view(oracle: &Oracle, local: &LocalMap) -> CuesInView {
    let mut cues = CuesInView::default();
    for e in local.elements() {
        for run in local.runs(e) {
            let pts = local.points(run);
            if pts.is_empty() {
                continue;
            }
            match e.class {
                ElementClass::StopLine => cues.stop_line |= any_point_seen(oracle, pts),
                ElementClass::Crossing => cues.crossing |= any_point_seen(oracle, pts),
                ElementClass::Pole => cues.pole |= any_point_seen(oracle, &pts[..1]),
                ElementClass::Divider => {
                    let first = pts[0];
                    let last = pts[pts.len() - 1];
                    cues.dash_end |= (run.start_is_real && any_point_seen(oracle, &[first]))
                        || (run.end_is_real && any_point_seen(oracle, &[last]));
                }
                ElementClass::Boundary => {}
            }
        }
    }
    cues
}
