//! Turns the typed map into scene primitives: what is painted where, which areas are paved,
//! and what stands upright.
//!
//! Crossings, as the map loader keeps them (one element per painted crossing):
//! - a crossing polygon narrower than 1 m is one explicit stripe (Tokyo `pedestrian_marking`
//!   areas outside any outline), painted as given;
//! - a wider crossing polygon (Tokyo `crosswalk_polygon` outlines, Karlsruhe zebra lanelets'
//!   rings) gets synthetic zebra stripes, 0.5 m paint and 0.5 m gap, across the walking
//!   direction, so they run parallel to the road; the walking direction comes from the
//!   crosswalk lanelet over it, else from the road lanelet under it, else from its shape;
//! - crossing polylines (Karlsruhe's signalised-crossing edge lines) are painted lines.
//!
//! Crosswalk lanelets are paved like roads; walkways are sidewalk.

use bevloc_map::dash_fill::clean_polyline;
use bevloc_map::{
    BoundaryKind, DashPattern, DashPhase, ElementClass, HdMap, LaneletKind, MapElement,
    Shape as MapShape,
};
use nalgebra::Point2;

use super::GroundClass;
use super::PixelClass;
use super::ground::{
    GroundItem, ItemKind, JOIN_END, JOIN_START, V2, ZEBRA_PERIOD_M, ZEBRA_STRIPE_M, ZebraFrame,
};
use super::vertical::{Material, Shape, Vertical};

/// Sidewalk reaches this far beyond a curb or the road's edge; beyond it is off-road (grass).
pub(crate) const SIDEWALK_WIDTH_M: f32 = 3.0;
/// Barrier panels are cut to this length so their screen bounds stay tight.
const MAX_PANEL_M: f32 = 4.0;
/// Post radius of pole-like landmarks.
pub(crate) const POLE_RADIUS_M: f32 = 0.1;
/// Poles at least this wide (the loader gives lights 0.2 m, signs 0.1 m) carry a traffic-light
/// housing; thinner ones a sign plate.
const LIGHT_POLE_MIN_WIDTH_M: f64 = 0.15;
/// A crossing polygon narrower than this (area over half perimeter) is one painted stripe.
const STRIPE_MAX_WIDTH_M: f64 = 1.0;

/// Road lanelet centre lines, for placing other vehicles.
#[derive(Debug, Clone)]
pub(crate) struct RoadLane {
    pub points: Vec<V2>,
    pub min: V2,
    pub max: V2,
}

/// Everything the scene is made of, before indexing.
pub(crate) struct Parts {
    pub ground: Vec<GroundItem>,
    pub zebras: Vec<ZebraFrame>,
    pub verticals: Vec<Vertical>,
    pub lanes: Vec<RoadLane>,
}

/// Sort key of an item inside a cell: paint first (stop line over crossing over divider),
/// then the surfaces from the most specific to the most general.
pub(crate) fn item_key(item: &GroundItem) -> u32 {
    let class_rank = match item.class {
        GroundClass::StopLine => 0,
        GroundClass::Crossing => 1,
        _ => 2,
    };
    let group = match item.kind {
        ItemKind::PaintSegment | ItemKind::PaintTriangle | ItemKind::ZebraTriangle => 0,
        ItemKind::CurbSegment => 1,
        ItemKind::RoadTriangle => 2,
        ItemKind::WalkTriangle => 3,
        ItemKind::SidewalkSegment => 4,
    };
    group * 16 + class_rank
}

/// Builds the primitives of `map` in the frame shifted by `origin`.
pub(crate) fn build(map: &HdMap, origin: [f64; 2]) -> Parts {
    let to = |p: &Point2<f64>| -> V2 { [(p.x - origin[0]) as f32, (p.y - origin[1]) as f32] };
    let mut parts = Parts {
        ground: Vec::new(),
        zebras: Vec::new(),
        verticals: Vec::new(),
        lanes: Vec::new(),
    };

    let stripe_centroids: Vec<Point2<f64>> = map
        .elements
        .iter()
        .filter(|e| e.class == ElementClass::Crossing && e.shape == MapShape::Polygon)
        .filter_map(|e| e.parts.first().map(|r| clean_ring(r)))
        .filter(|r| r.len() >= 3 && is_stripe(r))
        .map(|r| centroid(&r))
        .collect();

    // Lanelets: surfaces, and what tells a crossing area its walking direction.
    let mut walks: Vec<LaneletShape> = Vec::new();
    let mut roads: Vec<LaneletShape> = Vec::new();
    for lanelet in &map.lanelets {
        let left = clean_polyline(&lanelet.left);
        let right = clean_polyline(&lanelet.right);
        if left.len() < 2 || right.len() < 2 {
            continue;
        }
        let mut ring = left.clone();
        ring.extend(right.iter().rev().copied());
        let ring = clean_ring(&ring);
        // Crosswalks cross the road: paved like it.
        let (kind, class) = match lanelet.kind {
            LaneletKind::Road | LaneletKind::Crosswalk => {
                (ItemKind::RoadTriangle, GroundClass::Road)
            }
            LaneletKind::Walkway => (ItemKind::WalkTriangle, GroundClass::Sidewalk),
        };
        for t in triangulate(&ring) {
            parts
                .ground
                .extend(GroundItem::triangle(kind, class, 0, t.map(|p| to(&p))));
        }
        let centre = centre_points(&left, &right);
        if ring.len() >= 3 {
            let shape = LaneletShape {
                centroid: centroid(&ring),
                ring,
                centre,
            };
            match lanelet.kind {
                LaneletKind::Road => roads.push(shape),
                LaneletKind::Crosswalk => walks.push(shape),
                LaneletKind::Walkway => {}
            }
        }
        if lanelet.kind == LaneletKind::Road {
            parts.lanes.extend(centre_line(&left, &right, &to));
            // Sidewalk next to the road wherever it is not road itself (inner bounds are
            // covered by the road's triangles, which are tested first).
            for bound in [&left, &right] {
                add_run(
                    &mut parts.ground,
                    ItemKind::SidewalkSegment,
                    GroundClass::Sidewalk,
                    0,
                    bound,
                    SIDEWALK_WIDTH_M,
                    false,
                    &to,
                    None,
                );
            }
        }
    }

    for (index, e) in map.elements.iter().enumerate() {
        let index = index as u32;
        match e.class {
            ElementClass::Divider => add_divider(&mut parts, e, index, &to),
            ElementClass::StopLine => {
                let hw = width_or(e.width_m, 0.1, 1.0, 0.3) * 0.5;
                for p in &e.parts {
                    add_run(
                        &mut parts.ground,
                        ItemKind::PaintSegment,
                        GroundClass::StopLine,
                        index,
                        &clean_polyline(p),
                        hw,
                        e.ends_are_real,
                        &to,
                        None,
                    );
                }
            }
            ElementClass::Crossing => match e.shape {
                MapShape::Polygon => {
                    let Some(ring) = e.parts.first().map(|r| clean_ring(r)) else {
                        continue;
                    };
                    if ring.len() < 3 {
                        continue;
                    }
                    if is_stripe(&ring) {
                        for t in triangulate(&ring) {
                            parts.ground.extend(GroundItem::triangle(
                                ItemKind::PaintTriangle,
                                GroundClass::Crossing,
                                index,
                                t.map(|p| to(&p)),
                            ));
                        }
                    } else {
                        let walk = walking_direction(&ring, &walks, &roads);
                        add_zebra(&mut parts, &ring, walk, &stripe_centroids, &to);
                    }
                }
                _ => {
                    let hw = width_or(e.width_m, 0.05, 1.0, 0.15) * 0.5;
                    for p in &e.parts {
                        add_run(
                            &mut parts.ground,
                            ItemKind::PaintSegment,
                            GroundClass::Crossing,
                            index,
                            &clean_polyline(p),
                            hw,
                            e.ends_are_real,
                            &to,
                            None,
                        );
                    }
                }
            },
            ElementClass::Boundary => add_boundary(&mut parts, e, index, &to),
            ElementClass::Pole => add_pole(&mut parts, e, index, &to),
        }
    }
    parts
}

fn add_divider(parts: &mut Parts, e: &MapElement, index: u32, to: &impl Fn(&Point2<f64>) -> V2) {
    let hw = width_or(e.width_m, 0.05, 1.0, 0.12) * 0.5;
    // Unmapped dashes (hand-built maps; the simulated world maps them, `crate::sim_world`):
    // the pattern and phase that `bevloc_map::dash_fill` places mapped dashes at, so a map
    // and its training-world variant paint the same dashes.
    let dashes = (e.dash == DashPhase::Unmapped).then(|| {
        let pattern = DashPattern::UNMAPPED;
        (
            pattern.period_m() as f32,
            pattern.dash_m() as f32,
            pattern.phase_m(e.id) as f32,
        )
    });
    // Mapped dashes: each part is one dash, painted exactly between its real ends.
    let real_ends = e.ends_are_real || e.dash == DashPhase::Mapped;
    for p in &e.parts {
        add_run(
            &mut parts.ground,
            ItemKind::PaintSegment,
            GroundClass::LaneMarking,
            index,
            &clean_polyline(p),
            hw,
            real_ends,
            to,
            dashes,
        );
    }
}

fn add_boundary(parts: &mut Parts, e: &MapElement, index: u32, to: &impl Fn(&Point2<f64>) -> V2) {
    let Some(kind) = e.boundary else { return };
    match kind {
        BoundaryKind::CurbLow | BoundaryKind::CurbHigh => {
            let hw = width_or(e.width_m, 0.1, 1.0, 0.2) * 0.5;
            for p in &e.parts {
                let pts = clean_polyline(p);
                add_run(
                    &mut parts.ground,
                    ItemKind::CurbSegment,
                    GroundClass::Curb,
                    index,
                    &pts,
                    hw,
                    false,
                    to,
                    None,
                );
                add_run(
                    &mut parts.ground,
                    ItemKind::SidewalkSegment,
                    GroundClass::Sidewalk,
                    index,
                    &pts,
                    SIDEWALK_WIDTH_M,
                    false,
                    to,
                    None,
                );
            }
        }
        BoundaryKind::RoadBorder => {}
        BoundaryKind::GuardRail | BoundaryKind::Fence | BoundaryKind::Wall => {
            let (material, default_h) = match kind {
                BoundaryKind::GuardRail => (Material::GuardRail, 0.75),
                BoundaryKind::Fence => (Material::Fence, 1.5),
                _ => (Material::Wall, 2.0),
            };
            let h = width_or(e.height_m, 0.3, 6.0, default_h);
            for p in &e.parts {
                let pts: Vec<V2> = clean_polyline(p).iter().map(to).collect();
                for w in pts.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                    let n = (len / MAX_PANEL_M).ceil().max(1.0) as usize;
                    for k in 0..n {
                        let (f0, f1) = (k as f32 / n as f32, (k + 1) as f32 / n as f32);
                        let pa = [a[0] + (b[0] - a[0]) * f0, a[1] + (b[1] - a[1]) * f0];
                        let pb = [a[0] + (b[0] - a[0]) * f1, a[1] + (b[1] - a[1]) * f1];
                        parts.verticals.push(Vertical {
                            shape: Shape::Panel {
                                a: pa,
                                b: pb,
                                z0: 0.0,
                                z1: h,
                            },
                            class: PixelClass::Barrier,
                            material,
                            index,
                        });
                    }
                }
            }
        }
    }
}

fn add_pole(parts: &mut Parts, e: &MapElement, index: u32, to: &impl Fn(&Point2<f64>) -> V2) {
    let pts: Vec<Point2<f64>> = e.parts.iter().flat_map(|p| clean_polyline(p)).collect();
    if pts.is_empty() {
        return;
    }
    let c = to(&centroid_of_points(&pts));
    let h = width_or(e.height_m, 1.0, 15.0, 3.5);
    let light = e.width_m.is_finite() && e.width_m >= LIGHT_POLE_MIN_WIDTH_M;
    let r = if light {
        POLE_RADIUS_M
    } else {
        0.6 * POLE_RADIUS_M
    };
    parts.verticals.push(Vertical {
        shape: Shape::Cylinder {
            c,
            r,
            z0: 0.0,
            z1: h,
        },
        class: PixelClass::Pole,
        material: Material::PoleMetal,
        index,
    });
    let angle = (hash64(e.id as u64 ^ 0x51) % 6283) as f32 / 1000.0;
    let u = [angle.cos(), angle.sin()];
    // The housing or plate hangs from the top: the loader's height is the landmark's top.
    // Light housing: 0.4 m square, 0.9 m tall; sign plate: 0.08 x 0.7 m, 0.6 m tall.
    let (half, drop_m, material) = if light {
        ([0.2, 0.2], 0.9, Material::LightHead)
    } else {
        ([0.04, 0.35], 0.6, Material::SignPlate)
    };
    let head = Vertical {
        shape: Shape::Box {
            c,
            u,
            half,
            z0: (h - drop_m).max(0.0),
            z1: h,
        },
        class: PixelClass::Pole,
        material,
        index,
    };
    parts.verticals.push(head);
}

/// Adds one zebra region: its triangles, and its stripe frame unless the map already holds
/// explicit stripes inside it (then the region only marks where stripes are not synthesised).
fn add_zebra(
    parts: &mut Parts,
    ring: &[Point2<f64>],
    walk: nalgebra::Vector2<f64>,
    stripes: &[Point2<f64>],
    to: &impl Fn(&Point2<f64>) -> V2,
) {
    if ring.len() < 3 || !(walk.norm() > 1e-6) || stripes.iter().any(|c| ring_contains(ring, c)) {
        return;
    }
    let w = walk.normalize();
    let origin = ring[0];
    let (mut s_min, mut s_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in ring {
        let s = (p - origin).dot(&w);
        s_min = s_min.min(s);
        s_max = s_max.max(s);
    }
    let length = s_max - s_min;
    let (period, stripe) = (ZEBRA_PERIOD_M as f64, ZEBRA_STRIPE_M as f64);
    if length < stripe {
        return;
    }
    let count = ((length - stripe) / period).floor() + 1.0;
    let span = (count - 1.0) * period + stripe;
    let s_start = s_min + (length - span) * 0.5;
    let zebra = ZebraFrame {
        origin: to(&origin),
        walk_dir: [w.x as f32, w.y as f32],
        s_start: s_start as f32,
        s_end: (s_start + span) as f32,
    };
    let zi = parts.zebras.len() as u32;
    parts.zebras.push(zebra);
    for t in triangulate(ring) {
        parts.ground.extend(GroundItem::triangle(
            ItemKind::ZebraTriangle,
            GroundClass::Crossing,
            zi,
            t.map(|p| to(&p)),
        ));
    }
}

/// Adds the items of one polyline run. `real_ends`: flat caps at the run's two ends (paint
/// ends there); otherwise the ends get round joins, as the line continues in another way.
#[allow(clippy::too_many_arguments)]
fn add_run(
    out: &mut Vec<GroundItem>,
    kind: ItemKind,
    class: GroundClass,
    index: u32,
    pts: &[Point2<f64>],
    half_width: f32,
    real_ends: bool,
    to: &impl Fn(&Point2<f64>) -> V2,
    dashes: Option<(f32, f32, f32)>,
) {
    let n = pts.len();
    let mut s0 = 0.0f32;
    for i in 0..n.saturating_sub(1) {
        let (a, b) = (to(&pts[i]), to(&pts[i + 1]));
        let mut flags = 0;
        if i > 0 || !real_ends {
            flags |= JOIN_START;
        }
        if i + 2 < n || !real_ends {
            flags |= JOIN_END;
        }
        if let Some(item) = GroundItem::segment(kind, class, index, a, b, half_width, s0, flags) {
            out.push(match dashes {
                Some((period, dash, phase)) => item.with_dashes(period, dash, phase),
                None => item,
            });
        }
        s0 += (pts[i + 1] - pts[i]).norm() as f32;
    }
}

/// The centre line of a lanelet, sampled every 2 m by matching relative arc length.
fn centre_points(left: &[Point2<f64>], right: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let (ll, lr) = (polyline_length(left), polyline_length(right));
    let n = ((ll.max(lr) / 2.0).ceil() as usize).clamp(1, 10_000);
    (0..=n)
        .map(|k| {
            let f = k as f64 / n as f64;
            mid(point_at(left, f * ll), point_at(right, f * lr))
        })
        .collect()
}

/// [`centre_points`] in the scene frame, with bounds; `None` for stubs shorter than 0.5 m.
fn centre_line(
    left: &[Point2<f64>],
    right: &[Point2<f64>],
    to: &impl Fn(&Point2<f64>) -> V2,
) -> Option<RoadLane> {
    let ll = polyline_length(left);
    let points: Vec<V2> = centre_points(left, right).iter().map(to).collect();
    let mut min = [f32::INFINITY; 2];
    let mut max = [f32::NEG_INFINITY; 2];
    for p in &points {
        for k in 0..2 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
        }
    }
    (points.len() >= 2 && ll > 0.5).then_some(RoadLane { points, min, max })
}

/// A lanelet's outline and centre line, for orienting crossings.
struct LaneletShape {
    ring: Vec<Point2<f64>>,
    centroid: Point2<f64>,
    centre: Vec<Point2<f64>>,
}

/// The direction people walk over a crossing area: along the crosswalk lanelet that overlaps
/// it; else across the road lanelet under its centre; else along its longest extent.
fn walking_direction(
    ring: &[Point2<f64>],
    walks: &[LaneletShape],
    roads: &[LaneletShape],
) -> nalgebra::Vector2<f64> {
    let c = centroid(ring);
    let direction = |l: &LaneletShape, at: &Point2<f64>| {
        let seg = l
            .centre
            .windows(2)
            .min_by(|a, b| {
                distance_to_segment(at, a[0], a[1]).total_cmp(&distance_to_segment(at, b[0], b[1]))
            })
            .map(|w| w[1] - w[0]);
        seg.filter(|d| d.norm() > 1e-6)
    };
    let walk = walks
        .iter()
        .find(|l| ring_contains(&l.ring, &c) || ring_contains(ring, &l.centroid));
    if let Some(d) = walk.and_then(|l| direction(l, &c)) {
        return d;
    }
    if let Some(d) = roads
        .iter()
        .find(|l| ring_contains(&l.ring, &c))
        .and_then(|l| direction(l, &c))
    {
        return nalgebra::Vector2::new(-d.y, d.x);
    }
    long_axis(ring)
}

fn distance_to_segment(p: &Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> f64 {
    let ab = b - a;
    let t = if ab.norm_squared() > 0.0 {
        ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

/// Triangles covering a simple polygon (ear clipping). Empty if it cannot be triangulated.
pub(crate) fn triangulate(ring: &[Point2<f64>]) -> Vec<[Point2<f64>; 3]> {
    if ring.len() < 3 {
        return Vec::new();
    }
    let flat: Vec<f64> = ring.iter().flat_map(|p| [p.x, p.y]).collect();
    let Ok(idx) = earcutr::earcut(&flat, &[], 2) else {
        return Vec::new();
    };
    idx.chunks_exact(3)
        .filter_map(|t| Some([*ring.get(t[0])?, *ring.get(t[1])?, *ring.get(t[2])?]))
        .collect()
}

/// [`clean`], and the closing point dropped if repeated.
fn clean_ring(points: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let mut r = clean_polyline(points);
    while r.len() > 1 && (r[0] - r[r.len() - 1]).norm() < 1e-4 {
        r.pop();
    }
    r
}

fn is_stripe(ring: &[Point2<f64>]) -> bool {
    let n = ring.len();
    let (mut area2, mut perimeter) = (0.0, 0.0);
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        area2 += a.x * b.y - b.x * a.y;
        perimeter += (b - a).norm();
    }
    perimeter > 0.0 && (area2.abs() * 0.5) / (perimeter * 0.5) <= STRIPE_MAX_WIDTH_M
}

/// The direction of largest extent of a ring (principal axis of its vertices).
fn long_axis(ring: &[Point2<f64>]) -> nalgebra::Vector2<f64> {
    let c = centroid_of_points(ring);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in ring {
        let d = p - c;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    nalgebra::Vector2::new(angle.cos(), angle.sin())
}

/// Area centroid of a ring (vertex mean if degenerate).
fn centroid(ring: &[Point2<f64>]) -> Point2<f64> {
    let n = ring.len();
    let o = ring[0];
    let (mut a2, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p, q) = (ring[i] - o, ring[(i + 1) % n] - o);
        let w = p.x * q.y - q.x * p.y;
        a2 += w;
        cx += (p.x + q.x) * w;
        cy += (p.y + q.y) * w;
    }
    if a2.abs() < 1e-9 {
        return centroid_of_points(ring);
    }
    Point2::new(o.x + cx / (3.0 * a2), o.y + cy / (3.0 * a2))
}

fn centroid_of_points(points: &[Point2<f64>]) -> Point2<f64> {
    let n = points.len().max(1) as f64;
    let s = points
        .iter()
        .fold(nalgebra::Vector2::zeros(), |acc, p| acc + p.coords);
    Point2::from(s / n)
}

/// Even-odd point-in-polygon test.
pub(crate) fn ring_contains(ring: &[Point2<f64>], p: &Point2<f64>) -> bool {
    let n = ring.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

fn mid(a: Point2<f64>, b: Point2<f64>) -> Point2<f64> {
    Point2::from((a.coords + b.coords) * 0.5)
}

fn polyline_length(p: &[Point2<f64>]) -> f64 {
    p.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// The point at arc length `s` along a polyline (clamped to its ends).
fn point_at(p: &[Point2<f64>], s: f64) -> Point2<f64> {
    let mut rest = s.max(0.0);
    for w in p.windows(2) {
        let l = (w[1] - w[0]).norm();
        if rest <= l && l > 0.0 {
            return w[0] + (w[1] - w[0]) * (rest / l);
        }
        rest -= l;
    }
    p[p.len() - 1]
}

/// `value` if finite and inside `[lo, hi]`, else `default` (maps leave widths unset or odd).
fn width_or(value: f64, lo: f64, hi: f64, default: f64) -> f32 {
    if value.is_finite() && value >= lo && value <= hi {
        value as f32
    } else {
        default as f32
    }
}

/// SplitMix64 finaliser, for per-element choices: the one that also draws the dash phase.
pub(crate) use bevloc_map::dash_fill::hash64;

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> Point2<f64> {
        Point2::new(x, y)
    }

    #[test]
    fn triangulation_covers_a_concave_ring() {
        let ring = vec![
            p(0.0, 0.0),
            p(4.0, 0.0),
            p(4.0, 4.0),
            p(2.0, 1.0),
            p(0.0, 4.0),
        ];
        let tris = triangulate(&ring);
        let area: f64 = tris
            .iter()
            .map(|t| 0.5 * ((t[1] - t[0]).perp(&(t[2] - t[0]))).abs())
            .sum();
        // Shoelace area of the ring: 16 - 6 = 10.
        assert!((area - 10.0).abs() < 1e-9, "area {area}");
        assert!(triangulate(&ring[..2]).is_empty());
    }

    #[test]
    fn stripes_are_told_from_crossing_areas() {
        let stripe = vec![p(0.0, 0.0), p(5.9, 0.0), p(5.9, 0.45), p(0.0, 0.45)];
        let area = vec![p(0.0, 0.0), p(10.0, 0.0), p(10.0, 6.0), p(0.0, 6.0)];
        assert!(is_stripe(&stripe));
        assert!(!is_stripe(&area));
        assert!(ring_contains(&area, &centroid(&stripe)));
        let axis = long_axis(&area);
        assert!(axis.x.abs() > 0.99, "{axis:?}");
    }

    #[test]
    fn clean_drops_duplicates_and_non_finite_points() {
        let pts = vec![
            p(0.0, 0.0),
            p(0.0, 0.0),
            p(f64::NAN, 1.0),
            p(1.0, 0.0),
            p(0.0, 0.0),
        ];
        assert_eq!(clean_polyline(&pts).len(), 3);
        assert_eq!(clean_ring(&pts).len(), 2);
    }

    #[test]
    fn widths_fall_back_when_unset_or_absurd() {
        assert_eq!(width_or(0.15, 0.05, 1.0, 0.12), 0.15);
        assert_eq!(width_or(0.0, 0.05, 1.0, 0.12), 0.12);
        assert_eq!(width_or(f64::NAN, 0.05, 1.0, 0.12), 0.12);
        assert_eq!(width_or(30.0, 0.05, 1.0, 0.12), 0.12);
    }
}
