//! A road's centreline: straight and circular pieces joined with a continuous heading, and the
//! lines offset from it (lane edges, dividers, curbs).
//!
//! Stations `u` are arc length along the centreline from its start. A line at lateral offset
//! `t` (positive to the left of the centreline's direction) is the exact offset curve: the
//! offset of an arc is an arc, so node positions are exact, and the line's own length grows by
//! `1 - t * kappa` per metre of centreline.

use nalgebra::{Point2, Vector2};

/// One piece of a centreline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Piece {
    pub length_m: f64,
    /// Signed curvature, 1/m: positive bends left (counter-clockwise), 0 is straight.
    pub curvature: f64,
}

/// A centreline from `start` at heading `heading0` (radians, CCW from x).
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    pub start: Point2<f64>,
    pub heading0: f64,
    pub pieces: Vec<Piece>,
}

/// Largest sagitta allowed between a curved line and its chords, metres.
const MAX_SAGITTA_M: f64 = 0.01;
/// Longest chord written for a curved line, metres.
const MAX_CURVED_STEP_M: f64 = 8.0;

impl Path {
    pub fn length(&self) -> f64 {
        self.pieces.iter().map(|p| p.length_m).sum()
    }

    /// Position and heading of the centreline at station `u` (clamped to the path).
    pub fn pose(&self, u: f64) -> (Point2<f64>, f64) {
        let mut p = self.start;
        let mut h = self.heading0;
        let mut left = u.max(0.0);
        for (i, piece) in self.pieces.iter().enumerate() {
            let last = i + 1 == self.pieces.len();
            let s = if last { left } else { left.min(piece.length_m) };
            let (q, hq) = advance(p, h, piece.curvature, s);
            if s < piece.length_m || last {
                return (q, hq);
            }
            p = q;
            h = hq;
            left -= piece.length_m;
        }
        (p, h)
    }

    /// Point of the line at lateral offset `t` (left positive) at station `u`.
    pub fn point(&self, u: f64, t: f64) -> Point2<f64> {
        let (p, h) = self.pose(u);
        p + left_normal(h) * t
    }

    /// Length, along the line at offset `t`, from station `a` to station `b` (`a <= b`).
    pub fn line_length(&self, t: f64, a: f64, b: f64) -> f64 {
        let mut total = 0.0;
        let mut s0 = 0.0;
        for piece in &self.pieces {
            let s1 = s0 + piece.length_m;
            let lo = a.max(s0);
            let hi = b.min(s1);
            if hi > lo {
                total += (hi - lo) * (1.0 - t * piece.curvature);
            }
            s0 = s1;
        }
        total
    }

    /// The station at which the line at offset `t`, measured from station `a`, has run
    /// `along` metres (the inverse of [`Path::line_length`]); clamped to the path's end.
    pub fn station_after(&self, t: f64, a: f64, along: f64) -> f64 {
        let mut left = along.max(0.0);
        let mut s0 = 0.0;
        for piece in &self.pieces {
            let s1 = s0 + piece.length_m;
            if s1 > a {
                let lo = a.max(s0);
                let scale = (1.0 - t * piece.curvature).max(1e-6);
                let avail = (s1 - lo) * scale;
                if left <= avail {
                    return lo + left / scale;
                }
                left -= avail;
            }
            s0 = s1;
        }
        self.length()
    }

    /// Stations in `[a, b]` at which a line at offset `t` needs a node so that its chords
    /// stay within [`MAX_SAGITTA_M`] of the curve: the piece joins, and points on arcs.
    /// Includes `a` and `b`, sorted.
    pub fn shape_stations(&self, t: f64, a: f64, b: f64) -> Vec<f64> {
        let mut out = vec![a];
        let mut s0 = 0.0;
        for piece in &self.pieces {
            let s1 = s0 + piece.length_m;
            let lo = a.max(s0);
            let hi = b.min(s1);
            if hi > lo && piece.curvature != 0.0 {
                let radius = (1.0 / piece.curvature - t).abs().max(0.5);
                let chord = (8.0 * radius * MAX_SAGITTA_M).sqrt().min(MAX_CURVED_STEP_M);
                // Chord length on the line -> station step on the centreline.
                let scale = (1.0 - t * piece.curvature).abs().max(1e-6);
                let step = chord / scale;
                let n = ((hi - lo) / step).ceil().max(1.0) as usize;
                for k in 1..n {
                    out.push(lo + (hi - lo) * k as f64 / n as f64);
                }
            }
            if s1 > a && s1 < b {
                out.push(s1);
            }
            s0 = s1;
        }
        out.push(b);
        out.sort_by(f64::total_cmp);
        out.dedup_by(|x, y| (*x - *y).abs() < 1e-6);
        out
    }

    /// Smallest radius of the centreline's arcs, metres (`None` for a straight path).
    pub fn min_radius(&self) -> Option<f64> {
        self.pieces
            .iter()
            .filter(|p| p.curvature != 0.0)
            .map(|p| 1.0 / p.curvature.abs())
            .min_by(f64::total_cmp)
    }

    /// Largest `|curvature|` between stations `a` and `b`.
    pub fn max_curvature(&self, a: f64, b: f64) -> f64 {
        let mut s0 = 0.0;
        let mut k: f64 = 0.0;
        for piece in &self.pieces {
            let s1 = s0 + piece.length_m;
            if s1 > a && s0 < b {
                k = k.max(piece.curvature.abs());
            }
            s0 = s1;
        }
        k
    }
}

/// The unit vector to the left of heading `h`.
pub fn left_normal(h: f64) -> Vector2<f64> {
    Vector2::new(-h.sin(), h.cos())
}

/// The unit vector along heading `h`.
pub fn direction(h: f64) -> Vector2<f64> {
    Vector2::new(h.cos(), h.sin())
}

/// Position and heading after `s` metres at constant curvature `k` from `(p, h)`.
fn advance(p: Point2<f64>, h: f64, k: f64, s: f64) -> (Point2<f64>, f64) {
    if k.abs() < 1e-12 {
        return (p + direction(h) * s, h);
    }
    let h1 = h + k * s;
    let r = 1.0 / k;
    let q = Point2::new(
        p.x + r * (h1.sin() - h.sin()),
        p.y - r * (h1.cos() - h.cos()),
    );
    (q, h1)
}

/// Angle wrapped to (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    } else if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    }
    a
}

/// A polyline from `a` to `c` with its corner at `b` rounded by an arc of `radius`: straight,
/// arc, straight. `None` if the radius does not fit inside both legs (leaving `keep_a` and
/// `keep_c` metres of straight at the ends) or the corner is too sharp.
pub fn filleted(
    a: Point2<f64>,
    b: Point2<f64>,
    c: Point2<f64>,
    radius: f64,
    keep_a: f64,
    keep_c: f64,
) -> Option<Path> {
    let ab = b - a;
    let bc = c - b;
    let (la, lc) = (ab.norm(), bc.norm());
    if la < 1e-6 || lc < 1e-6 {
        return None;
    }
    let h0 = ab.y.atan2(ab.x);
    let h1 = bc.y.atan2(bc.x);
    let turn = wrap(h1 - h0);
    if turn.abs() < 1e-4 {
        return Some(Path {
            start: a,
            heading0: h0,
            pieces: vec![Piece {
                length_m: la + lc,
                curvature: 0.0,
            }],
        });
    }
    if turn.abs() > 2.0 {
        return None;
    }
    let tangent = radius * (turn.abs() / 2.0).tan();
    if la - tangent < keep_a || lc - tangent < keep_c {
        return None;
    }
    Some(Path {
        start: a,
        heading0: h0,
        pieces: vec![
            Piece {
                length_m: la - tangent,
                curvature: 0.0,
            },
            Piece {
                length_m: radius * turn.abs(),
                curvature: turn.signum() / radius,
            },
            Piece {
                length_m: lc - tangent,
                curvature: 0.0,
            },
        ],
    })
}

/// The largest fillet radius that leaves `keep_a` / `keep_c` of straight at the ends.
pub fn max_fillet_radius(
    a: Point2<f64>,
    b: Point2<f64>,
    c: Point2<f64>,
    keep_a: f64,
    keep_c: f64,
) -> f64 {
    let ab = b - a;
    let bc = c - b;
    let turn = wrap(bc.y.atan2(bc.x) - ab.y.atan2(ab.x)).abs();
    if turn < 1e-4 {
        return f64::INFINITY;
    }
    let room = (ab.norm() - keep_a).min(bc.norm() - keep_c);
    if room <= 0.0 {
        return 0.0;
    }
    room / (turn / 2.0).tan()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fillet_ends_where_the_legs_do() {
        let a = Point2::new(0.0, 0.0);
        let b = Point2::new(100.0, 0.0);
        let c = Point2::new(100.0, 100.0);
        let path = filleted(a, b, c, 30.0, 10.0, 10.0).unwrap();
        let (end, h) = path.pose(path.length());
        assert!((end - c).norm() < 1e-9, "{end}");
        assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // The arc's middle lies 30 m from the corner's centre (70, 30).
        let mid = path.point(70.0 + 30.0 * std::f64::consts::FRAC_PI_4, 0.0);
        assert!(((mid - Point2::new(70.0, 30.0)).norm() - 30.0).abs() < 1e-9);
        // A line 5 m to the left (inside the bend) is shorter by 5 * pi/2 on the arc.
        let l = path.line_length(5.0, 0.0, path.length());
        assert!((l - (path.length() - 5.0 * std::f64::consts::FRAC_PI_2)).abs() < 1e-9);
        let u = path.station_after(5.0, 0.0, l);
        assert!((u - path.length()).abs() < 1e-9);
        assert!(filleted(a, b, c, 95.0, 10.0, 10.0).is_none());
        assert!((max_fillet_radius(a, b, c, 10.0, 10.0) - 90.0).abs() < 1e-9);
    }

    #[test]
    fn arc_stations_keep_chords_close() {
        let path = Path {
            start: Point2::origin(),
            heading0: 0.0,
            pieces: vec![Piece {
                length_m: 40.0,
                curvature: 1.0 / 20.0,
            }],
        };
        let st = path.shape_stations(-3.0, 0.0, 40.0);
        for w in st.windows(2) {
            let mid = path.point(0.5 * (w[0] + w[1]), -3.0);
            let chord_mid =
                Point2::from((path.point(w[0], -3.0).coords + path.point(w[1], -3.0).coords) * 0.5);
            assert!((mid - chord_mid).norm() <= MAX_SAGITTA_M + 1e-9);
        }
    }
}
