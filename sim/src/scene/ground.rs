//! Ground primitives (painted runs, area triangles, bands) and their exact point tests.
//!
//! All coordinates are in the scene frame: the map frame shifted to the scene origin, in f32,
//! which keeps millimetre precision over a map tens of kilometres across.

use super::GroundClass;

/// How far a triangle's vertices, recovered from its edge lines in f32, may move from the given
/// ones before the triangle counts as a degenerate sliver, metres. Long thin road triangles of a
/// large map move by millimetres; a sliver's vertices fly off by metres or to infinity.
const SLIVER_TOLERANCE_M: f32 = 0.25;

/// A 2-D point or vector in the scene frame.
pub(crate) type V2 = [f32; 2];

/// What an item is; also its evaluation group, in the order a cell's items are tested.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub(crate) enum ItemKind {
    /// A painted run along a polyline segment (dividers, stop lines, crossing lines).
    PaintSegment = 0,
    /// A painted triangle (explicit crossing stripes).
    PaintTriangle = 1,
    /// A triangle of a zebra region; painted where the stripe pattern says so.
    ZebraTriangle = 2,
    /// The top of a curbstone along its boundary.
    CurbSegment = 3,
    /// Asphalt.
    RoadTriangle = 4,
    /// A walkway area.
    WalkTriangle = 5,
    /// The sidewalk strip behind a curb.
    SidewalkSegment = 6,
}

/// Segment flag: the run continues before `a` (round join).
pub(crate) const JOIN_START: u8 = 1;
/// Segment flag: the run continues after `b` (round join).
pub(crate) const JOIN_END: u8 = 2;
/// Segment flag: paint follows the synthetic dash pattern in `g[7..10]`.
pub(crate) const DASHED: u8 = 4;

/// One ground item. `g` holds the geometry:
/// - segments: `[ax, ay, ux, uy, len, half_width, s0, period, dash, phase]`, `u` the unit
///   direction, `s0` the arc length of `a` along its run;
/// - triangles: three inward edge half-planes `n . p >= d` as `[n0x, n0y, d0, n1x, ..., d2, 0]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GroundItem {
    pub kind: ItemKind,
    /// Paint class for paint items, the surface class otherwise.
    pub class: GroundClass,
    pub flags: u8,
    /// Paint: index of the map element (for wear and dropping); zebra: index of the region.
    pub index: u32,
    pub g: [f32; 10],
}

impl GroundItem {
    /// A segment item from `a` to `b`; `None` if degenerate.
    #[allow(clippy::too_many_arguments)]
    pub fn segment(
        kind: ItemKind,
        class: GroundClass,
        index: u32,
        a: V2,
        b: V2,
        half_width: f32,
        s0: f32,
        flags: u8,
    ) -> Option<GroundItem> {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = (dx * dx + dy * dy).sqrt();
        if !(len > 1e-4) || !(half_width > 0.0) {
            return None;
        }
        Some(GroundItem {
            kind,
            class,
            flags,
            index,
            g: [
                a[0],
                a[1],
                dx / len,
                dy / len,
                len,
                half_width,
                s0,
                0.0,
                0.0,
                0.0,
            ],
        })
    }

    /// Makes a segment follow a dash pattern (`dash` metres of paint every `period`, offset
    /// by `phase` along the run).
    pub fn with_dashes(mut self, period: f32, dash: f32, phase: f32) -> GroundItem {
        self.flags |= DASHED;
        self.g[7] = period;
        self.g[8] = dash;
        self.g[9] = phase;
        self
    }

    /// A triangle item; `None` if degenerate. Orientation is normalised here.
    pub fn triangle(
        kind: ItemKind,
        class: GroundClass,
        index: u32,
        t: [V2; 3],
    ) -> Option<GroundItem> {
        let area2 = cross(sub(t[1], t[0]), sub(t[2], t[0]));
        if !(area2.abs() > 1e-6) {
            return None;
        }
        let t = if area2 > 0.0 { t } else { [t[0], t[2], t[1]] };
        let mut g = [0.0f32; 10];
        for i in 0..3 {
            let (a, b) = (t[i], t[(i + 1) % 3]);
            // Inward normal of a counter-clockwise edge: the left perpendicular.
            let n = [-(b[1] - a[1]), b[0] - a[0]];
            g[3 * i] = n[0];
            g[3 * i + 1] = n[1];
            g[3 * i + 2] = n[0] * a[0] + n[1] * a[1];
        }
        let item = GroundItem {
            kind,
            class,
            flags: 0,
            index,
            g,
        };
        // A sliver (two nearly parallel edges) passes the area test, yet its vertices,
        // recovered from the edge lines in f32, can land far away or at infinity, and its
        // bounds would then span the whole grid. It covers no pixel: drop it.
        let recovered = item.triangle_vertices();
        let faithful = recovered.iter().zip(&t).all(|(r, v)| {
            r.iter().all(|c| c.is_finite())
                && (r[0] - v[0]).abs() <= SLIVER_TOLERANCE_M
                && (r[1] - v[1]).abs() <= SLIVER_TOLERANCE_M
        });
        faithful.then_some(item)
    }

    /// Axis-aligned bounds `[min, max]` of what the item covers.
    pub fn bounds(&self) -> (V2, V2) {
        if self.is_segment() {
            let g = &self.g;
            let (a, b) = ([g[0], g[1]], [g[0] + g[2] * g[4], g[1] + g[3] * g[4]]);
            let r = g[5];
            (
                [a[0].min(b[0]) - r, a[1].min(b[1]) - r],
                [a[0].max(b[0]) + r, a[1].max(b[1]) + r],
            )
        } else {
            let v = self.triangle_vertices();
            let min = [
                v[0][0].min(v[1][0]).min(v[2][0]),
                v[0][1].min(v[1][1]).min(v[2][1]),
            ];
            let max = [
                v[0][0].max(v[1][0]).max(v[2][0]),
                v[0][1].max(v[1][1]).max(v[2][1]),
            ];
            (min, max)
        }
    }

    pub fn is_segment(&self) -> bool {
        matches!(
            self.kind,
            ItemKind::PaintSegment | ItemKind::CurbSegment | ItemKind::SidewalkSegment
        )
    }

    /// Recovers the vertices of a triangle item from its half-planes (build time only).
    fn triangle_vertices(&self) -> [V2; 3] {
        let g = &self.g;
        let line = |i: usize| (g[3 * i], g[3 * i + 1], g[3 * i + 2]);
        // Vertex i is where edge i-1 meets edge i.
        let meet = |l1: (f32, f32, f32), l2: (f32, f32, f32)| {
            let det = l1.0 * l2.1 - l1.1 * l2.0;
            [
                (l1.2 * l2.1 - l1.1 * l2.2) / det,
                (l1.0 * l2.2 - l1.2 * l2.0) / det,
            ]
        };
        [
            meet(line(2), line(0)),
            meet(line(0), line(1)),
            meet(line(1), line(2)),
        ]
    }

    /// True if the item may touch the cell rectangle `[x0, y0, x1, y1]` (conservative).
    pub fn may_touch(&self, r: [f32; 4]) -> bool {
        let (min, max) = self.bounds();
        if max[0] < r[0] || max[1] < r[1] || min[0] > r[2] || min[1] > r[3] {
            return false;
        }
        let corners = [[r[0], r[1]], [r[2], r[1]], [r[2], r[3]], [r[0], r[3]]];
        if self.is_segment() {
            let c = [(r[0] + r[2]) * 0.5, (r[1] + r[3]) * 0.5];
            let half_diag = 0.5 * ((r[2] - r[0]).powi(2) + (r[3] - r[1]).powi(2)).sqrt();
            self.segment_distance(c) <= self.g[5] + half_diag + 1e-3
        } else {
            // Separated if all four corners lie outside one edge.
            for i in 0..3 {
                let (nx, ny, d) = (self.g[3 * i], self.g[3 * i + 1], self.g[3 * i + 2]);
                if corners.iter().all(|p| nx * p[0] + ny * p[1] < d - 1e-4) {
                    return false;
                }
            }
            true
        }
    }

    /// Distance from `p` to the segment's centre line (build time only).
    fn segment_distance(&self, p: V2) -> f32 {
        let g = &self.g;
        let v = [p[0] - g[0], p[1] - g[1]];
        let s = (v[0] * g[2] + v[1] * g[3]).clamp(0.0, g[4]);
        let q = [g[0] + g[2] * s - p[0], g[1] + g[3] * s - p[1]];
        (q[0] * q[0] + q[1] * q[1]).sqrt()
    }

    /// Exact point test for triangles: inside or on the boundary.
    #[inline(always)]
    pub fn triangle_contains(&self, p: V2) -> bool {
        let g = &self.g;
        g[0] * p[0] + g[1] * p[1] >= g[2]
            && g[3] * p[0] + g[4] * p[1] >= g[5]
            && g[6] * p[0] + g[7] * p[1] >= g[8]
    }

    /// Exact point test for segments: inside the band of half-width `g[5]` between the ends
    /// (flat ends), or within the round join at a continued end; then the dash pattern.
    #[inline(always)]
    pub fn segment_contains(&self, p: V2) -> bool {
        let g = &self.g;
        let (vx, vy) = (p[0] - g[0], p[1] - g[1]);
        let s = vx * g[2] + vy * g[3];
        let perp = vx * g[3] - vy * g[2];
        let hw = g[5];
        if perp.abs() > hw {
            return false;
        }
        let s_in = if s < 0.0 {
            if self.flags & JOIN_START == 0 || vx * vx + vy * vy > hw * hw {
                return false;
            }
            0.0
        } else if s > g[4] {
            if self.flags & JOIN_END == 0 {
                return false;
            }
            let (ex, ey) = (s - g[4], perp);
            if ex * ex + ey * ey > hw * hw {
                return false;
            }
            g[4]
        } else {
            s
        };
        if self.flags & DASHED != 0 {
            let along = g[6] + s_in + g[9];
            let m = along - floor_fast(along / g[7]) * g[7];
            return m < g[8];
        }
        true
    }
}

impl GroundItem {
    /// True if `p` lies within `r` of the segment's band (its dashes ignored).
    #[inline(always)]
    pub fn segment_near(&self, p: V2, r: f32) -> bool {
        let g = &self.g;
        let (vx, vy) = (p[0] - g[0], p[1] - g[1]);
        let s = vx * g[2] + vy * g[3];
        let perp = vx * g[3] - vy * g[2];
        perp.abs() < g[5] + r && s > -r && s < g[4] + r
    }
}

/// A zebra region's stripe frame: paint where the coordinate along the walking direction
/// falls on a stripe.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ZebraFrame {
    /// A point of the region.
    pub origin: V2,
    /// Unit walking direction; stripes run across it (parallel to the road).
    pub walk_dir: V2,
    /// First stripe start and last stripe end, along `walk_dir` from `origin`.
    pub s_start: f32,
    pub s_end: f32,
}

/// Stripe period and painted width of synthetic zebra crossings (0.5 m paint, 0.5 m gap).
pub(crate) const ZEBRA_PERIOD_M: f32 = 1.0;
pub(crate) const ZEBRA_STRIPE_M: f32 = 0.5;

impl ZebraFrame {
    #[inline(always)]
    pub fn painted(&self, p: V2) -> bool {
        let s =
            (p[0] - self.origin[0]) * self.walk_dir[0] + (p[1] - self.origin[1]) * self.walk_dir[1];
        if !(s >= self.s_start && s <= self.s_end) {
            return false;
        }
        let u = s - self.s_start;
        u - floor_fast(u / ZEBRA_PERIOD_M) * ZEBRA_PERIOD_M < ZEBRA_STRIPE_M
    }
}

/// `x.floor()` without a library call (baseline x86-64 has no rounding instruction); exact for
/// every f32 (beyond 2^23 every f32 is an integer already; NaN stays NaN).
#[inline(always)]
pub(crate) fn floor_fast(x: f32) -> f32 {
    if !(x.abs() < 8_388_608.0) {
        return x;
    }
    let t = x as i32 as f32;
    if t > x { t - 1.0 } else { t }
}

pub(crate) fn sub(a: V2, b: V2) -> V2 {
    [a[0] - b[0], a[1] - b[1]]
}

pub(crate) fn cross(a: V2, b: V2) -> f32 {
    a[0] * b[1] - a[1] * b[0]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sliver_triangle_is_dropped_and_a_thin_one_kept() {
        // Found on a procedural town: a lanelet polygon's ear with two nearly parallel edges
        // passed the area test, and its recovered vertices sized the scene grid from infinity.
        let sliver = [[100.0, 100.0], [400.0, 100.0001], [700.0, 100.0003]];
        assert!(
            GroundItem::triangle(ItemKind::RoadTriangle, GroundClass::Road, 0, sliver).is_none()
        );
        // A 100 m x 3.5 m road triangle far from the origin survives, its bounds exact.
        let thin = [[3000.0, 2000.0], [3100.0, 2000.0], [3100.0, 2003.5]];
        let t = GroundItem::triangle(ItemKind::RoadTriangle, GroundClass::Road, 0, thin).unwrap();
        let (lo, hi) = t.bounds();
        assert!((lo[0] - 3000.0).abs() < 0.01 && (hi[1] - 2003.5).abs() < 0.01);
    }

    fn seg(flags: u8) -> GroundItem {
        GroundItem::segment(
            ItemKind::PaintSegment,
            GroundClass::LaneMarking,
            0,
            [0.0, 0.0],
            [10.0, 0.0],
            0.1,
            0.0,
            flags,
        )
        .unwrap()
    }

    #[test]
    fn segment_has_flat_real_ends_and_round_joins() {
        let s = seg(0);
        assert!(s.segment_contains([5.0, 0.09]));
        assert!(!s.segment_contains([5.0, 0.11]));
        assert!(!s.segment_contains([-0.01, 0.0]));
        assert!(!s.segment_contains([10.01, 0.0]));
        let j = seg(JOIN_START | JOIN_END);
        assert!(j.segment_contains([-0.05, 0.05]));
        assert!(!j.segment_contains([-0.08, 0.08]));
        assert!(j.segment_contains([10.05, -0.05]));
    }

    #[test]
    fn near_band_reaches_a_radius_beyond_the_paint() {
        let s = seg(0);
        assert!(s.segment_near([5.0, 0.25], 0.2));
        assert!(!s.segment_near([5.0, 0.35], 0.2));
        assert!(s.segment_near([-0.15, 0.0], 0.2));
        assert!(!s.segment_near([10.3, 0.0], 0.2));
    }

    #[test]
    fn dashes_follow_arc_length_and_phase() {
        let s = seg(0).with_dashes(9.0, 3.0, 0.0);
        assert!(s.segment_contains([1.0, 0.0]));
        assert!(!s.segment_contains([4.0, 0.0]));
        let shifted = seg(0).with_dashes(9.0, 3.0, 4.0);
        assert!(!shifted.segment_contains([1.0, 0.0]));
        assert!(shifted.segment_contains([6.0, 0.0]));
    }

    #[test]
    fn triangle_contains_either_winding_and_rejects_outside() {
        for t in [
            [[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]],
            [[0.0, 0.0], [0.0, 4.0], [4.0, 0.0]],
        ] {
            let tri =
                GroundItem::triangle(ItemKind::RoadTriangle, GroundClass::Road, 0, t).unwrap();
            assert!(tri.triangle_contains([1.0, 1.0]));
            assert!(!tri.triangle_contains([3.0, 3.0]));
            assert!(!tri.triangle_contains([-0.1, 1.0]));
            let (min, max) = tri.bounds();
            assert!((min[0] - 0.0).abs() < 1e-5 && (max[1] - 4.0).abs() < 1e-5);
            assert!(tri.may_touch([1.0, 1.0, 2.0, 2.0]));
            assert!(!tri.may_touch([3.0, 3.0, 4.0, 4.0]));
        }
        assert!(
            GroundItem::triangle(
                ItemKind::RoadTriangle,
                GroundClass::Road,
                0,
                [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]
            )
            .is_none()
        );
    }

    #[test]
    fn floor_fast_matches_floor() {
        for x in [
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.999,
            -2.999,
            1e7,
            -1e7,
            3e9,
            -3e9,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
        ] {
            assert_eq!(floor_fast(x), x.floor(), "{x}");
        }
        assert!(floor_fast(f32::NAN).is_nan());
        for i in 0..10_000 {
            let x = (i as f32 - 5000.0) * 0.0137;
            assert_eq!(floor_fast(x), x.floor(), "{x}");
        }
    }

    #[test]
    fn zebra_stripes_are_half_a_metre() {
        let z = ZebraFrame {
            origin: [0.0, 0.0],
            walk_dir: [0.0, 1.0],
            s_start: 0.0,
            s_end: 5.5,
        };
        assert!(z.painted([3.0, 0.25]));
        assert!(!z.painted([3.0, 0.75]));
        assert!(z.painted([3.0, 5.25]));
        assert!(!z.painted([3.0, 5.75]));
        assert!(!z.painted([3.0, -0.25]));
    }
}
