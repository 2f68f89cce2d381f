//! What is physically on the ground and around it, built once from an HD map.
//!
//! A [`Scene`] holds, in a local frame shifted to the map's corner (f32 keeps sub-millimetre
//! precision there):
//! - a uniform grid of ground items: painted runs at their real widths (solid lines, mapped
//!   dashes exactly on the map's parts, stop lines, crossing lines; unmapped dashes, which only
//!   hand-built maps still have since the simulated world maps them ([`crate::sim_world`]), at
//!   the 3 m / 6 m pattern and id phase of `bevloc_map::DashPattern::UNMAPPED`), painted stripe
//!   triangles, zebra regions, curb bands, road and walkway triangles (lanelet polygons: left
//!   bound + reversed right bound) and the 3 m sidewalk strip beyond each curb and road edge;
//! - upright primitives: posts with a traffic-light head or a sign plate, barrier panels
//!   (guard rails, fences, walls) of their height;
//! - procedural building blocks beyond the off-road area.
//!
//! [`Scene::ground_class`] is the ground truth at a point: what the renderer draws there with
//! [`crate::look::Look::plain`], and what the auxiliary BEV segmentation label says.

// `!(x > 0.0)` is deliberate throughout: it rejects NaN, which `x <= 0.0` would let through.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod build;
pub(crate) mod buildings;
mod grid;
pub(crate) mod ground;
pub(crate) mod vertical;

use bevloc_map::HdMap;
use nalgebra::Point2;

use self::build::{Parts, RoadLane, item_key};
use self::buildings::BuildingGrid;
use self::grid::{Grid, GridSpec};
use self::ground::{GroundItem, ItemKind, V2, ZebraFrame};
use self::vertical::Vertical;

pub(crate) use self::build::hash64;

/// What covers the ground at a point. Codes (`as u8`) are stable: they are written into class
/// images and segmentation labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum GroundClass {
    /// Neither road nor sidewalk: grass and verges.
    Offroad = 0,
    Sidewalk = 1,
    /// Asphalt (inside a road lanelet, or a crossing lanelet).
    Road = 2,
    /// The top of a curbstone.
    Curb = 3,
    /// Lane divider paint.
    LaneMarking = 4,
    StopLine = 5,
    /// Crossing paint (zebra stripes, crossing lines).
    Crossing = 6,
}

impl GroundClass {
    /// All classes, in code order.
    pub const ALL: [GroundClass; 7] = [
        GroundClass::Offroad,
        GroundClass::Sidewalk,
        GroundClass::Road,
        GroundClass::Curb,
        GroundClass::LaneMarking,
        GroundClass::StopLine,
        GroundClass::Crossing,
    ];

    /// The class of a code, if it is one.
    pub fn from_code(code: u8) -> Option<GroundClass> {
        GroundClass::ALL.get(code as usize).copied()
    }

    /// True for painted classes.
    pub fn is_paint(self) -> bool {
        matches!(
            self,
            GroundClass::LaneMarking | GroundClass::StopLine | GroundClass::Crossing
        )
    }

    /// A short name, for reports.
    pub fn key(self) -> &'static str {
        match self {
            GroundClass::Offroad => "offroad",
            GroundClass::Sidewalk => "sidewalk",
            GroundClass::Road => "road",
            GroundClass::Curb => "curb",
            GroundClass::LaneMarking => "lane_marking",
            GroundClass::StopLine => "stop_line",
            GroundClass::Crossing => "crossing",
        }
    }
}

/// What a pixel's central ray hits first: a ground class (same codes as [`GroundClass`]) or
/// something above the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum PixelClass {
    Offroad = 0,
    Sidewalk = 1,
    Road = 2,
    Curb = 3,
    LaneMarking = 4,
    StopLine = 5,
    Crossing = 6,
    /// Guard rail, fence or wall.
    Barrier = 7,
    /// Pole-like landmark (post, traffic-light head, sign plate).
    Pole = 8,
    /// Another vehicle (a sample's occluders).
    Vehicle = 9,
    Building = 10,
    Sky = 11,
}

impl PixelClass {
    /// All classes, in code order.
    pub const ALL: [PixelClass; 12] = [
        PixelClass::Offroad,
        PixelClass::Sidewalk,
        PixelClass::Road,
        PixelClass::Curb,
        PixelClass::LaneMarking,
        PixelClass::StopLine,
        PixelClass::Crossing,
        PixelClass::Barrier,
        PixelClass::Pole,
        PixelClass::Vehicle,
        PixelClass::Building,
        PixelClass::Sky,
    ];

    /// The class of a code, if it is one.
    pub fn from_code(code: u8) -> Option<PixelClass> {
        PixelClass::ALL.get(code as usize).copied()
    }

    /// The ground class, if the ray hit the ground.
    pub fn ground(self) -> Option<GroundClass> {
        GroundClass::from_code(self as u8)
    }
}

impl From<GroundClass> for PixelClass {
    fn from(c: GroundClass) -> PixelClass {
        // Ground codes are the first codes of PixelClass.
        PixelClass::ALL[c as usize]
    }
}

/// Size of the ground grid's cells: a few items per cell on busy roads.
const GROUND_CELL_M: f32 = 4.0;
/// Size of the cells indexing upright primitives (queried per render, not per pixel).
const VERTICAL_CELL_M: f32 = 32.0;

/// "No paint here", in [`GroundHit::paint_index`].
pub(crate) const NO_PAINT: u32 = u32::MAX;

/// The ground at a point, as the renderer needs it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct GroundHit {
    /// Paint if painted, else the surface.
    pub class: GroundClass,
    /// The surface under any paint.
    pub surface: GroundClass,
    /// Map element index of the paint, or [`NO_PAINT`]. Zebra stripes use the region index
    /// offset by the element count, so that wear and dropping treat each region as one item.
    pub paint_index: u32,
}

/// Counts of what a scene holds, for reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SceneStats {
    pub ground_items: usize,
    /// Ground items summed over the cells they are copied into.
    pub ground_entries: usize,
    pub zebra_regions: usize,
    pub uprights: usize,
    pub buildings: usize,
    pub road_lanes: usize,
}

/// The renderable world of one map. Build once with [`Scene::new`]; read-only afterwards.
#[derive(Debug, Clone)]
pub struct Scene {
    origin: [f64; 2],
    ground: Grid<GroundItem>,
    zebras: Vec<ZebraFrame>,
    verticals: Vec<Vertical>,
    vertical_grid: Grid<u32>,
    buildings: BuildingGrid,
    lanes: Vec<RoadLane>,
    element_ids: Vec<i64>,
    stats: SceneStats,
}

impl Scene {
    /// Builds the acceleration structures of a map. Elements with too few or non-finite
    /// points are skipped (the map loader reports those); an empty map gives a world of grass
    /// and blocks.
    pub fn new(map: &HdMap) -> Scene {
        let origin = map_corner(map);
        let Parts {
            ground: items,
            zebras,
            verticals,
            lanes,
        } = build::build(map, origin);

        let mut min = [f32::INFINITY; 2];
        let mut max = [f32::NEG_INFINITY; 2];
        let mut grow = |lo: V2, hi: V2| {
            for k in 0..2 {
                min[k] = min[k].min(lo[k]);
                max[k] = max[k].max(hi[k]);
            }
        };
        for it in &items {
            let (lo, hi) = it.bounds();
            grow(lo, hi);
        }
        for v in &verticals {
            let (lo, hi) = v.bounds();
            grow([lo[0], lo[1]], [hi[0], hi[1]]);
        }
        if !(min[0] <= max[0]) {
            (min, max) = ([0.0, 0.0], [1.0, 1.0]);
        }

        let spec = GridSpec::covering(min, max, 8.0, GROUND_CELL_M);
        let mut entries = Vec::new();
        for it in &items {
            let (lo, hi) = it.bounds();
            let Some((c0, c1)) = spec.cell_range(lo, hi) else {
                continue;
            };
            let key = item_key(it);
            for iy in c0[1]..=c1[1] {
                for ix in c0[0]..=c1[0] {
                    if it.may_touch(spec.cell_rect(ix, iy)) {
                        entries.push((iy * spec.nx + ix, key, *it));
                    }
                }
            }
        }
        let ground = Grid::from_entries(spec, entries);

        let vspec = GridSpec::covering(min, max, 8.0, VERTICAL_CELL_M);
        let mut ventries = Vec::new();
        for (i, v) in verticals.iter().enumerate() {
            let (lo, hi) = v.bounds();
            if let Some((c0, c1)) = vspec.cell_range([lo[0], lo[1]], [hi[0], hi[1]]) {
                for iy in c0[1]..=c1[1] {
                    for ix in c0[0]..=c1[0] {
                        ventries.push((iy * vspec.nx + ix, i as u32, i as u32));
                    }
                }
            }
        }
        let vertical_grid = Grid::from_entries(vspec, ventries);
        let buildings = BuildingGrid::place(&ground, &verticals, (min, max));

        let stats = SceneStats {
            ground_items: items.len(),
            ground_entries: ground.entry_count(),
            zebra_regions: zebras.len(),
            uprights: verticals.len(),
            buildings: buildings.len(),
            road_lanes: lanes.len(),
        };
        Scene {
            origin,
            ground,
            zebras,
            verticals,
            vertical_grid,
            buildings,
            lanes,
            element_ids: map.elements.iter().map(|e| e.id).collect(),
            stats,
        }
    }

    /// What covers the ground at a map-frame point.
    pub fn ground_class(&self, p: Point2<f64>) -> GroundClass {
        self.ground_at(self.to_scene(p)).class
    }

    /// The index (into the elements of the map the scene was built from) of the element whose
    /// paint covers a map-frame point, as [`Scene::ground_class`] sees it; `None` where no
    /// element's paint is on top (bare ground, or a synthetic zebra stripe).
    pub fn paint_element_at(&self, p: Point2<f64>) -> Option<usize> {
        let hit = self.ground_at(self.to_scene(p));
        let i = hit.paint_index as usize;
        (hit.paint_index != NO_PAINT && i < self.element_ids.len()).then_some(i)
    }

    /// Counts of the scene's primitives.
    pub fn stats(&self) -> SceneStats {
        self.stats
    }

    /// The map-frame point that the scene frame's origin stands for.
    pub(crate) fn origin(&self) -> [f64; 2] {
        self.origin
    }

    pub(crate) fn to_scene(&self, p: Point2<f64>) -> V2 {
        [(p.x - self.origin[0]) as f32, (p.y - self.origin[1]) as f32]
    }

    /// The ground at a scene-frame point.
    #[inline]
    pub(crate) fn ground_at(&self, p: V2) -> GroundHit {
        self.ground_near(p, 0.0).0
    }

    /// The ground at a scene-frame point, and whether a painted line's band passes within
    /// `near_m` of it without covering it (a line thinner than the pixel there may hide between
    /// pixel centres). `near_m <= 0` skips that check.
    #[inline]
    pub(crate) fn ground_near(&self, p: V2, near_m: f32) -> (GroundHit, bool) {
        let mut paint: Option<(GroundClass, u32)> = None;
        let mut surface = GroundClass::Offroad;
        let mut near = false;
        for it in self.ground.items_at(p) {
            match it.kind {
                ItemKind::PaintSegment => {
                    if paint.is_none() && it.segment_contains(p) {
                        paint = Some((it.class, it.index));
                    } else if near_m > 0.0 && !near {
                        near = it.segment_near(p, near_m);
                    }
                }
                ItemKind::PaintTriangle => {
                    if paint.is_none() && it.triangle_contains(p) {
                        paint = Some((it.class, it.index));
                    }
                }
                ItemKind::ZebraTriangle => {
                    if paint.is_none()
                        && it.triangle_contains(p)
                        && self
                            .zebras
                            .get(it.index as usize)
                            .is_some_and(|z| z.painted(p))
                    {
                        paint = Some((
                            GroundClass::Crossing,
                            self.element_ids.len() as u32 + it.index,
                        ));
                    }
                }
                ItemKind::CurbSegment | ItemKind::SidewalkSegment => {
                    if it.segment_contains(p) {
                        surface = it.class;
                        break;
                    }
                }
                ItemKind::RoadTriangle | ItemKind::WalkTriangle => {
                    if it.triangle_contains(p) {
                        surface = it.class;
                        break;
                    }
                }
            }
        }
        let hit = match paint {
            Some((class, paint_index)) => GroundHit {
                class,
                surface,
                paint_index,
            },
            None => GroundHit {
                class: surface,
                surface,
                paint_index: NO_PAINT,
            },
        };
        (hit, near)
    }

    /// The id hashed for a paint index of [`GroundHit`] (map element id, or a zebra region
    /// number offset past every id).
    pub(crate) fn paint_id(&self, paint_index: u32) -> u64 {
        match self.element_ids.get(paint_index as usize) {
            Some(&id) => id as u64,
            None => 0x2EB2_0000_0000_0000 ^ paint_index as u64,
        }
    }

    /// Upright primitives whose cells lie within `range_m` of a scene-frame point, each once,
    /// appended to `out` (indices into [`Scene::vertical`]).
    pub(crate) fn verticals_near(&self, p: V2, range_m: f32, out: &mut Vec<u32>) {
        let spec = self.vertical_grid.spec;
        let Some((c0, c1)) = spec.cell_range(
            [p[0] - range_m, p[1] - range_m],
            [p[0] + range_m, p[1] + range_m],
        ) else {
            return;
        };
        let first = out.len();
        for iy in c0[1]..=c1[1] {
            for ix in c0[0]..=c1[0] {
                out.extend_from_slice(
                    self.vertical_grid
                        .items_in(iy as usize * spec.nx as usize + ix as usize),
                );
            }
        }
        out[first..].sort_unstable();
        let mut tail = out.split_off(first);
        tail.dedup();
        out.extend(tail);
    }

    pub(crate) fn vertical(&self, i: u32) -> Option<&Vertical> {
        self.verticals.get(i as usize)
    }

    pub(crate) fn buildings(&self) -> &BuildingGrid {
        &self.buildings
    }

    pub(crate) fn lanes(&self) -> &[RoadLane] {
        &self.lanes
    }
}

/// The lower-left corner of everything in the map (its origin if the map is empty).
fn map_corner(map: &HdMap) -> [f64; 2] {
    let mut min = [f64::INFINITY; 2];
    let pts = map
        .elements
        .iter()
        .flat_map(|e| e.parts.iter().flatten())
        .chain(
            map.lanelets
                .iter()
                .flat_map(|l| l.left.iter().chain(l.right.iter())),
        );
    for p in pts {
        if p.x.is_finite() && p.y.is_finite() {
            min[0] = min[0].min(p.x);
            min[1] = min[1].min(p.y);
        }
    }
    if min[0].is_finite() {
        [min[0].floor(), min[1].floor()]
    } else {
        [0.0, 0.0]
    }
}

#[cfg(test)]
pub(crate) mod test_maps;

#[cfg(test)]
mod tests {
    use super::test_maps::*;
    use super::*;
    use bevloc_map::{BoundaryKind, DashPhase, ElementClass, LaneletKind};

    fn p(x: f64, y: f64) -> Point2<f64> {
        Point2::new(x, y)
    }

    #[test]
    fn straight_road_classes_across_the_road() {
        let scene = Scene::new(&straight_road());
        // The road spans y in [-3.5, 3.5] with a 0.15 m solid divider at y = 0 and curbs at
        // the edges; sidewalk for 3 m behind each curb.
        assert_eq!(scene.ground_class(p(20.0, 0.0)), GroundClass::LaneMarking);
        assert_eq!(scene.ground_class(p(20.0, 0.07)), GroundClass::LaneMarking);
        assert_eq!(scene.ground_class(p(20.0, 0.08)), GroundClass::Road);
        assert_eq!(scene.ground_class(p(20.0, 1.7)), GroundClass::Road);
        assert_eq!(scene.ground_class(p(20.0, -3.45)), GroundClass::Curb);
        assert_eq!(scene.ground_class(p(20.0, -3.65)), GroundClass::Sidewalk);
        assert_eq!(scene.ground_class(p(20.0, 6.4)), GroundClass::Sidewalk);
        assert_eq!(scene.ground_class(p(20.0, 6.6)), GroundClass::Offroad);
        assert_eq!(scene.ground_class(p(20.0, 60.0)), GroundClass::Offroad);
        assert_eq!(scene.ground_class(p(-5000.0, 0.0)), GroundClass::Offroad);
        assert_eq!(scene.ground_class(p(f64::NAN, 0.0)), GroundClass::Offroad);
    }

    #[test]
    fn stop_line_is_painted_at_its_width_between_its_ends() {
        let scene = Scene::new(&straight_road());
        // Stop line across the right lane at x = 50, 0.3 m wide, from y = -3.5 to y = 0.
        assert_eq!(scene.ground_class(p(50.0, -2.0)), GroundClass::StopLine);
        assert_eq!(scene.ground_class(p(50.14, -2.0)), GroundClass::StopLine);
        assert_eq!(scene.ground_class(p(50.16, -2.0)), GroundClass::Road);
        assert_eq!(
            scene.ground_class(p(50.0, 1.0)),
            GroundClass::Road,
            "stop line ends at the divider"
        );
    }

    #[test]
    fn mapped_dashes_paint_only_the_parts() {
        let mut map = straight_road();
        map.elements.push(element(
            7,
            ElementClass::Divider,
            vec![
                vec![p(0.0, 1.75), p(3.0, 1.75)],
                vec![p(12.0, 1.75), p(15.0, 1.75)],
            ],
            0.12,
            DashPhase::Mapped,
        ));
        let scene = Scene::new(&map);
        assert_eq!(scene.ground_class(p(1.5, 1.75)), GroundClass::LaneMarking);
        assert_eq!(scene.ground_class(p(2.99, 1.75)), GroundClass::LaneMarking);
        assert_eq!(
            scene.ground_class(p(3.02, 1.75)),
            GroundClass::Road,
            "flat dash end"
        );
        assert_eq!(
            scene.ground_class(p(7.0, 1.75)),
            GroundClass::Road,
            "gap between mapped dashes"
        );
        assert_eq!(scene.ground_class(p(13.0, 1.75)), GroundClass::LaneMarking);
    }

    #[test]
    fn unmapped_dashes_follow_a_three_six_pattern() {
        let mut map = straight_road();
        map.elements.push(element(
            9,
            ElementClass::Divider,
            vec![vec![p(0.0, -1.75), p(90.0, -1.75)]],
            0.12,
            DashPhase::Unmapped,
        ));
        let scene = Scene::new(&map);
        let painted = (0..900)
            .filter(|i| {
                scene.ground_class(p(*i as f64 * 0.1 + 0.05, -1.75)) == GroundClass::LaneMarking
            })
            .count();
        assert!(
            (295..=305).contains(&painted),
            "a third of 90 m painted, got {painted} decimetres"
        );
    }

    #[test]
    fn the_simulated_world_paints_unmapped_dashes_where_it_maps_them() {
        let mut map = straight_road();
        // A bent line, so that dashes run over its vertex.
        let line = vec![p(0.0, -1.75), p(40.0, -1.75), p(90.0, 2.0)];
        map.elements.push(element(
            9,
            ElementClass::Divider,
            vec![line.clone()],
            0.12,
            DashPhase::Unmapped,
        ));
        let world = crate::sim_world(&map);
        let e = world.elements.last().unwrap();
        assert_eq!(
            (e.id, e.dash, e.ends_are_real),
            (9, DashPhase::Mapped, true)
        );
        let (before, after) = (Scene::new(&map), Scene::new(&world));
        let ends: Vec<Point2<f64>> = e
            .parts
            .iter()
            .flat_map(|q| [q[0], q[q.len() - 1]])
            .collect();
        let at = |s: f64| {
            if s <= 40.0 {
                p(s, -1.75)
            } else {
                let f = (s - 40.0) / (50.0f64.hypot(3.75));
                p(40.0 + 50.0 * f, -1.75 + 3.75 * f)
            }
        };
        let length = 40.0 + 50.0f64.hypot(3.75);
        let (mut painted, mut differ) = (0, 0);
        for i in 0..(length / 0.02) as usize {
            let q = at(i as f64 * 0.02 + 0.01);
            let (b, a) = (before.ground_class(q), after.ground_class(q));
            painted += usize::from(a == GroundClass::LaneMarking);
            if a != b {
                // Only where a cut dash's round join became a flat end: at the line's ends.
                differ += 1;
                let near_line_end = [line[0], line[2]].iter().any(|c| (c - q).norm() < 0.07);
                assert!(near_line_end, "{q:?}: {b:?} before, {a:?} after");
            }
            // Away from the road's own centre line (y = 0), the paint is the dashed line's.
            if a == GroundClass::LaneMarking && q.y < -1.0 {
                assert_eq!(after.paint_element_at(q), Some(world.elements.len() - 1));
            }
        }
        assert!(differ <= 8, "{differ} samples differ");
        assert!(
            painted > 1000,
            "a third of the line is painted ({painted} samples)"
        );
        // The painted ends are the mapped ones: just inside a part end paint, just outside none.
        for end in &ends {
            let inside = e
                .parts
                .iter()
                .find(|q| q[0] == *end || q[q.len() - 1] == *end)
                .map(|q| {
                    let (from, towards) = if q[0] == *end {
                        (q[0], q[1])
                    } else {
                        (q[q.len() - 1], q[q.len() - 2])
                    };
                    let u = (towards - from).normalize();
                    (from + u * 0.03, from - u * 0.03)
                })
                .unwrap();
            let on_line_end = [line[0], line[2]].iter().any(|c| (c - end).norm() < 1e-9);
            assert_eq!(
                after.ground_class(inside.0),
                GroundClass::LaneMarking,
                "{end:?}"
            );
            if !on_line_end {
                assert_ne!(
                    after.ground_class(inside.1),
                    GroundClass::LaneMarking,
                    "{end:?}"
                );
            }
        }
        assert_eq!(after.paint_element_at(p(1.0, 5.0)), None, "bare ground");
    }

    #[test]
    fn explicit_stripes_are_painted_and_suppress_synthetic_ones() {
        let mut map = straight_road();
        // A crossing area at x in [30, 34] over the road, with one explicit stripe inside.
        let area = vec![p(30.0, -3.5), p(34.0, -3.5), p(34.0, 3.5), p(30.0, 3.5)];
        map.elements.push(polygon(20, ElementClass::Crossing, area));
        map.elements.push(polygon(
            21,
            ElementClass::Crossing,
            vec![p(31.0, -3.0), p(31.45, -3.0), p(31.45, 3.0), p(31.0, 3.0)],
        ));
        let scene = Scene::new(&map);
        assert_eq!(scene.ground_class(p(31.2, -1.0)), GroundClass::Crossing);
        assert_eq!(scene.ground_class(p(32.5, -1.0)), GroundClass::Road);
        assert_eq!(scene.stats().zebra_regions, 0);
    }

    #[test]
    fn crossing_area_without_stripes_gets_zebra_stripes_across_its_walking_direction() {
        let mut map = straight_road();
        // 7 m across the road (walking along y), 4 m wide (along x).
        map.elements.push(polygon(
            20,
            ElementClass::Crossing,
            vec![p(30.0, -3.5), p(34.0, -3.5), p(34.0, 3.5), p(30.0, 3.5)],
        ));
        let scene = Scene::new(&map);
        assert_eq!(scene.stats().zebra_regions, 1);
        // Stripes are bands of constant y: along a line of constant y the class is constant.
        let row: Vec<GroundClass> = (0..8)
            .map(|i| scene.ground_class(p(30.25 + i as f64 * 0.5, -1.1)))
            .collect();
        assert!(row.iter().all(|c| *c == row[0]), "{row:?}");
        let col: Vec<GroundClass> = (0..28)
            .map(|i| scene.ground_class(p(32.0, -3.375 + i as f64 * 0.25)))
            .collect();
        let painted = col.iter().filter(|c| **c == GroundClass::Crossing).count();
        assert!(
            (12..=16).contains(&painted),
            "about half of the walk painted: {col:?}"
        );
        assert_eq!(scene.ground_class(p(29.9, -1.0)), GroundClass::Road);
    }

    #[test]
    fn crosswalk_lanelet_sets_the_walking_direction_of_its_crossing() {
        let mut map = straight_road();
        // A square crossing area (no long axis to go by) with a crosswalk lanelet over it,
        // walked along -y: the stripes must be bands of constant y.
        map.elements.push(polygon(
            30,
            ElementClass::Crossing,
            vec![p(40.0, -3.5), p(47.0, -3.5), p(47.0, 3.5), p(40.0, 3.5)],
        ));
        map.lanelets.push(lanelet(
            32,
            LaneletKind::Crosswalk,
            vec![p(47.0, 3.5), p(47.0, -3.5)],
            vec![p(40.0, 3.5), p(40.0, -3.5)],
        ));
        let scene = Scene::new(&map);
        assert_eq!(scene.stats().zebra_regions, 1);
        for y in [-3.1, -1.1, 0.9, 2.9] {
            let row: Vec<GroundClass> = (0..13)
                .map(|i| scene.ground_class(p(40.3 + i as f64 * 0.5, y)))
                .collect();
            assert!(row.iter().all(|c| *c == row[0]), "y {y}: {row:?}");
        }
        let along: Vec<GroundClass> = (0..14)
            .map(|i| scene.ground_class(p(43.6, 3.25 - i as f64 * 0.5)))
            .collect();
        assert!(
            along.contains(&GroundClass::Crossing) && along.contains(&GroundClass::Road),
            "{along:?}"
        );
    }

    #[test]
    fn road_under_a_square_crossing_sets_stripes_parallel_to_it() {
        let mut map = straight_road();
        map.elements.push(polygon(
            30,
            ElementClass::Crossing,
            vec![p(40.0, -3.0), p(46.0, -3.0), p(46.0, 3.0), p(40.0, 3.0)],
        ));
        let scene = Scene::new(&map);
        // The road runs along x: stripes run along x too, i.e. bands of constant y.
        for y in [-2.6, -0.6, 1.4] {
            let row: Vec<GroundClass> = (0..11)
                .map(|i| scene.ground_class(p(40.3 + i as f64 * 0.5, y)))
                .collect();
            assert!(row.iter().all(|c| *c == row[0]), "y {y}: {row:?}");
        }
    }

    #[test]
    fn walkways_are_sidewalk_and_sidewalk_lines_the_road() {
        let mut map = straight_road();
        // A road without curbs: 3 m of sidewalk along it, then grass.
        map.lanelets.push(lanelet(
            42,
            LaneletKind::Road,
            vec![p(0.0, 103.5), p(30.0, 103.5)],
            vec![p(0.0, 100.0), p(30.0, 100.0)],
        ));
        map.lanelets.push(lanelet(
            40,
            LaneletKind::Walkway,
            vec![p(0.0, 20.0), p(10.0, 20.0)],
            vec![p(0.0, 18.0), p(10.0, 18.0)],
        ));
        let mut border = element(
            41,
            ElementClass::Boundary,
            vec![vec![p(0.0, -30.0), p(10.0, -30.0)]],
            0.0,
            DashPhase::Solid,
        );
        border.boundary = Some(BoundaryKind::RoadBorder);
        map.elements.push(border);
        let scene = Scene::new(&map);
        assert_eq!(scene.ground_class(p(5.0, 19.0)), GroundClass::Sidewalk);
        assert_eq!(scene.ground_class(p(5.0, -30.0)), GroundClass::Offroad);
        assert_eq!(scene.ground_class(p(5.0, 102.0)), GroundClass::Road);
        assert_eq!(scene.ground_class(p(5.0, 106.4)), GroundClass::Sidewalk);
        assert_eq!(scene.ground_class(p(5.0, 106.6)), GroundClass::Offroad);
    }

    #[test]
    fn stats_count_what_was_built() {
        let s = Scene::new(&straight_road()).stats();
        assert!(s.ground_items > 0 && s.ground_entries >= s.ground_items);
        assert_eq!(s.road_lanes, 2);
        // One pole (post + head) and a wall cut into 4 m panels.
        assert!(s.uprights >= 2 + 5, "{s:?}");
        assert!(s.buildings > 0);
    }

    #[test]
    fn empty_map_is_all_offroad() {
        let scene = Scene::new(&empty_map());
        assert_eq!(scene.ground_class(p(0.0, 0.0)), GroundClass::Offroad);
        assert_eq!(scene.stats().ground_items, 0);
    }

    #[test]
    fn class_codes_are_stable() {
        for c in GroundClass::ALL {
            assert_eq!(GroundClass::from_code(c as u8), Some(c));
            assert_eq!(PixelClass::from(c) as u8, c as u8);
            assert_eq!(PixelClass::from(c).ground(), Some(c));
        }
        assert_eq!(PixelClass::Sky as u8, 11);
        assert_eq!(PixelClass::Sky.ground(), None);
        assert_eq!(PixelClass::from_code(12), None);
    }
}
