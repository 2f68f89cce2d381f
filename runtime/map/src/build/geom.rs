//! Planar geometry on map-frame polylines and rings, for the loading rules.

use nalgebra::{Point2, Vector2};

/// Length of an open polyline in metres.
pub fn polyline_length(pts: &[Point2<f64>]) -> f64 {
    pts.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// The point halfway along a polyline (its only point if it has one).
pub fn point_at_half_length(pts: &[Point2<f64>]) -> Option<Point2<f64>> {
    let first = *pts.first()?;
    let mut left = polyline_length(pts) * 0.5;
    for w in pts.windows(2) {
        let d = (w[1] - w[0]).norm();
        if d > 0.0 && left <= d {
            return Some(w[0] + (w[1] - w[0]) * (left / d));
        }
        left -= d;
    }
    Some(pts.last().copied().unwrap_or(first))
}

/// Signed area of a ring (counter-clockwise positive); the ring is implicitly closed.
pub fn signed_area(ring: &[Point2<f64>]) -> f64 {
    let n = ring.len();
    let mut twice = 0.0;
    for i in 0..n {
        let a = ring[i];
        let b = ring[(i + 1) % n];
        twice += a.x * b.y - b.x * a.y;
    }
    twice * 0.5
}

/// Area centroid of a ring; the vertex mean where the ring has (almost) no area.
pub fn centroid(ring: &[Point2<f64>]) -> Option<Point2<f64>> {
    if ring.is_empty() {
        return None;
    }
    let n = ring.len();
    let a = signed_area(ring);
    if a.abs() > 1e-9 {
        let (mut cx, mut cy) = (0.0, 0.0);
        for i in 0..n {
            let p = ring[i];
            let q = ring[(i + 1) % n];
            let cross = p.x * q.y - q.x * p.y;
            cx += (p.x + q.x) * cross;
            cy += (p.y + q.y) * cross;
        }
        return Some(Point2::new(cx / (6.0 * a), cy / (6.0 * a)));
    }
    let sum = ring.iter().fold(Vector2::zeros(), |acc, p| acc + p.coords);
    Some(Point2::from(sum / n as f64))
}

/// Even-odd point-in-polygon test (the ring is implicitly closed).
pub fn point_in_polygon(p: Point2<f64>, ring: &[Point2<f64>]) -> bool {
    let n = ring.len();
    let mut inside = false;
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if p.x < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Which side of a directed polyline `p` lies on: positive left, negative right, with the
/// distance as magnitude. Uses the nearest segment; where the nearest point is a vertex, the
/// sum of the two segments' left normals decides, so a point near a bend is not misjudged
/// (the same question Lanelet2's `signedDistance` answers).
pub fn signed_side(line: &[Point2<f64>], p: Point2<f64>) -> f64 {
    let mut best = f64::INFINITY;
    let mut side = 0.0;
    for (i, w) in line.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let d = b - a;
        let len2 = d.norm_squared();
        if len2 == 0.0 {
            continue;
        }
        let t = ((p - a).dot(&d) / len2).clamp(0.0, 1.0);
        let q = a + d * t;
        let dist = (p - q).norm();
        if dist < best - 1e-12 {
            best = dist;
            let left_normal = Vector2::new(-d.y, d.x);
            let mut normal = left_normal;
            if t >= 1.0 {
                if let Some(&c) = line.get(i + 2) {
                    let e = c - b;
                    normal = left_normal.normalize()
                        + Vector2::new(-e.y, e.x)
                            .try_normalize(0.0)
                            .unwrap_or_else(Vector2::zeros);
                }
            } else if t <= 0.0 && i > 0 {
                let z = line[i - 1];
                let e = a - z;
                normal = left_normal.normalize()
                    + Vector2::new(-e.y, e.x)
                        .try_normalize(0.0)
                        .unwrap_or_else(Vector2::zeros);
            }
            let s = (p - q).dot(&normal);
            side = s;
        }
    }
    if best.is_finite() {
        best * side.signum()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> Point2<f64> {
        Point2::new(x, y)
    }

    #[test]
    fn lengths_and_midpoints() {
        let l = [p(0.0, 0.0), p(3.0, 4.0), p(3.0, 10.0)];
        assert_eq!(polyline_length(&l), 11.0);
        assert_eq!(point_at_half_length(&l), Some(p(3.0, 4.5)));
        assert_eq!(point_at_half_length(&[p(1.0, 2.0)]), Some(p(1.0, 2.0)));
        assert_eq!(point_at_half_length(&[]), None);
    }

    #[test]
    fn ring_area_centroid_inside() {
        let sq = [p(0.0, 0.0), p(2.0, 0.0), p(2.0, 2.0), p(0.0, 2.0)];
        assert_eq!(signed_area(&sq), 4.0);
        let rev: Vec<_> = sq.iter().rev().copied().collect();
        assert_eq!(signed_area(&rev), -4.0);
        assert_eq!(centroid(&sq), Some(p(1.0, 1.0)));
        assert!(point_in_polygon(p(1.0, 1.5), &sq));
        assert!(!point_in_polygon(p(2.5, 1.0), &sq));
    }

    #[test]
    fn side_of_polyline_including_bends() {
        let l = [p(0.0, 0.0), p(10.0, 0.0), p(10.0, 10.0)];
        assert!(signed_side(&l, p(5.0, 1.0)) > 0.0);
        assert!(signed_side(&l, p(5.0, -1.0)) < 0.0);
        // Outside the bend (beyond the corner): right of both segments.
        assert!(signed_side(&l, p(11.0, -1.0)) < 0.0);
        // Inside the bend: left.
        assert!(signed_side(&l, p(9.0, 1.0)) > 0.0);
        assert!((signed_side(&l, p(5.0, 2.0)) - 2.0).abs() < 1e-12);
    }
}
