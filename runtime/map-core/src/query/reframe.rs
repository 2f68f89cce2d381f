//! Re-framing a local map: the elements of a [`LocalMap`] seen from another vehicle pose,
//! clipped to a range box with the clipping rules of [`CompiledMap::query`].
//!
//! Training stores, per sample, the local map around the *true* pose in a box with a margin
//! ([`margin_range`]); per use it draws a fresh initial-pose deviation and re-frames that map
//! into the initial (perturbed) vehicle frame, clipped to [`BevRange::PAPER`]. The result is
//! what `CompiledMap::query` at the initial pose gives, up to the f32 rounding of the stored
//! points (see `tests/reframe.rs` for how close, and when it is not exact).
//!
//! Convention: `delta_init` is the initial pose in the true vehicle frame (`world_from_init =
//! world_from_true * delta_init`); the re-frame takes `new_from_old = init_from_true =
//! delta_init.inverse()`.
//!
//! The Python mirror of [`LocalMap::reframe`] followed by [`crate::encode`] is
//! `model/bevloc_model/map_encode.py` (`reframe_and_encode`).

use crate::math;
use nalgebra::Isometry2;

use super::{
    BevRange, ElementSink, LocalMap, Piece, QueryError, QueryStats, check_pose_and_range,
    clip_piece, transform_fn,
};
use crate::element::Shape;

#[cfg(doc)]
use crate::compiled::CompiledMap;

/// Extra margin of [`margin_range`] beyond the exact bound, in metres: the margin box's edges
/// (where the stored runs were cut) then lie at least this far outside every perturbed box, so
/// a stored cut point is never inside the re-framed range.
pub const MARGIN_PAD_M: f64 = 0.5;

/// The smallest axis-aligned box (plus [`MARGIN_PAD_M`] on every side) that holds `range` as
/// seen from every pose `delta_init = (dx, dy, dyaw)` with `|dx| <= max_dx_m`,
/// `|dy| <= max_dy_m`, `|dyaw| <= max_dyaw_rad`, where `(dx, dy)` is the translation of the
/// initial pose in the true frame. For [`BevRange::PAPER`] and 2 m, 1 m, 2 deg:
/// x [-33.005, 33.005], y [-17.538, 17.538].
///
/// A non-finite bound gives a range that is not valid ([`BevRange::is_valid`]), which the query
/// then rejects with [`QueryError::InvalidRange`].
pub fn margin_range(range: &BevRange, max_dx_m: f64, max_dy_m: f64, max_dyaw_rad: f64) -> BevRange {
    let (dx, dy, a) = (max_dx_m.abs(), max_dy_m.abs(), max_dyaw_rad.abs());
    if !(dx.is_finite() && dy.is_finite() && a.is_finite()) {
        return BevRange {
            x_min_m: f64::NAN,
            x_max_m: f64::NAN,
            y_min_m: f64::NAN,
            y_max_m: f64::NAN,
        };
    }
    // Beyond half a turn every direction is reached.
    let a = a.min(core::f64::consts::PI);
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let mut include = |x: f64, y: f64, psi: f64| {
        let (s, c) = math::sin_cos(psi);
        let p = [c * x - s * y, s * x + c * y];
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    };
    for (x, y) in [
        (range.x_min_m, range.y_min_m),
        (range.x_max_m, range.y_min_m),
        (range.x_min_m, range.y_max_m),
        (range.x_max_m, range.y_max_m),
    ] {
        include(x, y, -a);
        include(x, y, a);
        // A rotated corner's x or y is extreme where its direction crosses an axis.
        let phi = math::atan2(y, x);
        for k in -4..=4 {
            let psi = f64::from(k) * core::f64::consts::FRAC_PI_2 - phi;
            if psi.abs() <= a {
                include(x, y, psi);
            }
        }
    }
    BevRange {
        x_min_m: lo[0] - dx - MARGIN_PAD_M,
        x_max_m: hi[0] + dx + MARGIN_PAD_M,
        y_min_m: lo[1] - dy - MARGIN_PAD_M,
        y_max_m: hi[1] + dy + MARGIN_PAD_M,
    }
}

impl LocalMap {
    /// This local map seen from another vehicle frame: every point `p` becomes
    /// `new_from_old * p` (f64, stored as f32), clipped to `range` exactly as
    /// [`CompiledMap::query`] clips a world part (same Liang–Barsky code, same flag rules), into
    /// `out` (cleared first). Elements keep their order; an element with nothing in range is
    /// left out.
    ///
    /// Each stored run is one piece: a one-point run (a pole) is kept if inside; a polygon run
    /// whose last point repeats its first (a whole ring) is clipped as a ring, walked from its
    /// first vertex outside `range` as the query does; any other run is a chain that keeps its
    /// own start / end flags where its first / last point survives the clip, and a cut end is
    /// never real.
    ///
    /// `self` must have been queried with a box that holds `range` as seen from the new frame
    /// ([`margin_range`]); what lay outside the stored box is simply missing. A truncated source
    /// gives a truncated result. Allocates nothing.
    pub fn reframe(
        &self,
        new_from_old: &Isometry2<f64>,
        range: &BevRange,
        out: &mut LocalMap,
    ) -> Result<QueryStats, QueryError> {
        out.clear();
        check_pose_and_range(new_from_old, range)?;
        let to_new = transform_fn(new_from_old);
        let mut stats = QueryStats::default();
        let LocalMap {
            elements,
            runs,
            points,
            truncated,
            ..
        } = out;
        *truncated = self.truncated;
        let mut sink = ElementSink {
            elements,
            runs,
            points,
            truncated,
            stats: &mut stats,
        };
        for e in self.elements() {
            sink.element(e.id, e.class, e.shape, e.dash, |w| {
                for run in self.runs(e) {
                    let pts = self.points(run);
                    let n = pts.len();
                    let (piece, count) = if e.shape == Shape::Point || n == 1 {
                        let piece = Piece::Points {
                            start_is_real: run.start_is_real,
                            end_is_real: run.end_is_real,
                        };
                        (piece, n)
                    } else if e.shape == Shape::Polygon && n > 3 && pts[0] == pts[n - 1] {
                        (Piece::Ring, n - 1)
                    } else {
                        let piece = Piece::Chain {
                            start_is_real: run.start_is_real,
                            end_is_real: run.end_is_real,
                        };
                        (piece, n)
                    };
                    let vertex = |m: usize| to_new([f64::from(pts[m][0]), f64::from(pts[m][1])]);
                    clip_piece(w, piece, count, vertex, range);
                }
            });
        }
        sink.finish();
        Ok(stats)
    }
}
