//! The map around a pose, in the vehicle frame, with fixed capacity and no heap allocation.
//!
//! [`CompiledMap::query`] takes the grid cells under the range box (the box is placed in the
//! *queried* frame, so a training query at a perturbed pose crops around the perturbed pose),
//! transforms each candidate part into the vehicle frame and clips it to the box with
//! Liang–Barsky, segment by segment. The box is treated as closed for clipping.
//!
//! - A polyline part gives one run per stretch inside the box. A run's first or last point is a
//!   *real end* only if it is the part's own first or last point and the element's ends are real
//!   (dash ends, stop-line ends); a point created by clipping is never a real end.
//! - A polygon is clipped as the polyline of its closed ring (closing edge included). The ring
//!   is walked from a vertex outside the box, so a stretch that passes the first vertex is one
//!   run, not two; a ring entirely inside is one run whose last point repeats the first. A ring
//!   has no ends, so polygon runs never have real ends.
//! - A point (pole) is kept if it lies inside the box; it is a one-point run whose start and end
//!   are both real (a point fixes its position along and across the road).
//!
//! Consecutive equal points (after the cast to `f32`) are merged, and a polyline run reduced to
//! one point (a corner touched by a segment) is dropped.
//!
//! The result lives in a [`LocalMap`] of fixed capacity (the `MAX_QUERY_*` constants below);
//! an element that does not fit is left out whole and counted in [`QueryStats`], never a panic.

use alloc::boxed::Box;

use crate::math;
use bevloc_core::ErrorKind;
use heapless::Vec as HVec;
use nalgebra::Isometry2;
use serde::{Deserialize, Serialize};

use crate::compiled::CompiledMap;
use crate::element::{DashPhase, ElementClass, Shape};

// ---- Capacities -----------------------------------------------------------------------------
//
// Sized from the bundled maps (`tests/bundled_maps.rs`, every road-lanelet pose of Karlsruhe
// and Tokyo plus a perturbed copy): the peak is 92 elements, 109 runs, 353 points and 202
// candidate parts in the 60 m x 30 m box. The limits leave 3x to 20x of margin for denser maps
// and larger ranges; that test fails if the margin ever drops below 2x.

/// Elements one query can return. An element is one map way (all its dashes together).
pub const MAX_QUERY_ELEMENTS: usize = 256;
/// Runs (clipped stretches, dashes) over all elements of one query.
pub const MAX_QUERY_RUNS: usize = 1024;
/// Points over all runs of one query.
pub const MAX_QUERY_POINTS: usize = 8192;
/// Distinct parts the grid may offer as candidates for one query. When the scratch fills up it
/// is deduplicated; if it is still full the rest are skipped and the stats say so.
pub const MAX_CANDIDATE_PARTS: usize = 4096;

/// A pose farther than this outside the map's extent is [`QueryError::OffMap`]: at 50 m the
/// range box (30 m half-length) cannot reach any element, so the pose is surely wrong.
pub const OFF_MAP_MARGIN_M: f64 = 50.0;

/// The BEV box in the vehicle frame, in metres: x forward in `[x_min_m, x_max_m)`, y left in
/// `[y_min_m, y_max_m)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BevRange {
    pub x_min_m: f64,
    pub x_max_m: f64,
    pub y_min_m: f64,
    pub y_max_m: f64,
}

impl BevRange {
    /// The BEV-Locator range: 60 m x 30 m centred on the vehicle origin.
    pub const PAPER: BevRange = BevRange {
        x_min_m: -30.0,
        x_max_m: 30.0,
        y_min_m: -15.0,
        y_max_m: 15.0,
    };

    /// True if all bounds are finite and each minimum is below its maximum.
    pub fn is_valid(&self) -> bool {
        [self.x_min_m, self.x_max_m, self.y_min_m, self.y_max_m]
            .iter()
            .all(|v| v.is_finite())
            && self.x_min_m < self.x_max_m
            && self.y_min_m < self.y_max_m
    }

    /// Centre of the box, `[x, y]` in metres.
    pub fn center_m(&self) -> [f64; 2] {
        [
            (self.x_min_m + self.x_max_m) * 0.5,
            (self.y_min_m + self.y_max_m) * 0.5,
        ]
    }

    /// Half the box's length and width, `[x, y]` in metres (30, 15 for [`BevRange::PAPER`]).
    pub fn half_size_m(&self) -> [f64; 2] {
        [
            (self.x_max_m - self.x_min_m) * 0.5,
            (self.y_max_m - self.y_min_m) * 0.5,
        ]
    }

    /// True if `(x, y)` is inside the closed box (the clipping test).
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        x_m >= self.x_min_m && x_m <= self.x_max_m && y_m >= self.y_min_m && y_m <= self.y_max_m
    }
}

/// Why a query could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QueryError {
    /// The pose has a NaN or infinite component.
    #[error("query pose is not finite: x={x} m, y={y} m, yaw={yaw_rad} rad")]
    NonFinitePose { x: f64, y: f64, yaw_rad: f64 },
    /// The pose is more than [`OFF_MAP_MARGIN_M`] outside the map's extent.
    #[error(
        "query pose ({x:.1}, {y:.1}) m is more than {OFF_MAP_MARGIN_M} m outside the map extent"
    )]
    OffMap { x: f64, y: f64 },
    /// The range box is empty or not finite.
    #[error("BEV range x [{x_min_m}, {x_max_m}) y [{y_min_m}, {y_max_m}) m is empty or not finite")]
    InvalidRange {
        x_min_m: f64,
        x_max_m: f64,
        y_min_m: f64,
        y_max_m: f64,
    },
    /// A hand-built [`LocalMap`] ran out of room (see [`LocalMap::push_element`]).
    #[error("local map is full: no room for more {what}")]
    LocalMapFull { what: &'static str },
}

/// What a query found and what it had to leave out.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QueryStats {
    /// Distinct parts the grid offered.
    pub candidate_parts: u32,
    /// Elements with at least one point inside the range, including dropped ones.
    pub elements_in_range: u32,
    /// Elements written to the [`LocalMap`].
    pub elements: u32,
    /// Runs and points written.
    pub runs: u32,
    pub points: u32,
    /// Elements in range left out because the local map was full.
    pub elements_dropped: u32,
    /// True if the candidate scratch overflowed (parts may be missing).
    pub candidates_truncated: bool,
    /// True if anything was left out (dropped elements or missing candidates).
    pub truncated: bool,
}

/// One element in the vehicle frame. Its runs are reached through [`LocalMap::runs`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalElement {
    /// Id of the source OSM way or relation.
    pub id: i64,
    pub class: ElementClass,
    pub shape: Shape,
    pub dash: DashPhase,
    first_run: u32,
    run_count: u32,
}

/// One clipped stretch of an element (a dash, a piece of a line, a pole point). Its points are
/// reached through [`LocalMap::points`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LocalRun {
    first_point: u32,
    point_count: u32,
    /// The first point is a physical end (dash start, stop-line end), not a clipping point.
    pub start_is_real: bool,
    /// The last point is a physical end.
    pub end_is_real: bool,
}

/// A run to add to a hand-built [`LocalMap`].
#[derive(Debug, Clone, Copy)]
pub struct RunSpec<'a> {
    /// Vehicle-frame points `[x, y]` in metres.
    pub points: &'a [[f32; 2]],
    pub start_is_real: bool,
    pub end_is_real: bool,
}

/// The elements around a pose, in the vehicle frame (`[x, y]` metres, `f32`), in fixed-size
/// pools: all elements, then all runs, then all points, each element and run naming its slice.
/// One pool per kind rather than a fixed array per run lets a long boundary use many points
/// and a dashed line many runs within ~100 KiB. Allocate it once ([`LocalMap::new_boxed`]) and
/// reuse it for every query.
#[derive(Debug, Clone)]
pub struct LocalMap {
    elements: HVec<LocalElement, MAX_QUERY_ELEMENTS>,
    runs: HVec<LocalRun, MAX_QUERY_RUNS>,
    points: HVec<[f32; 2], MAX_QUERY_POINTS>,
    truncated: bool,
    /// Query scratch: candidate part indices. Kept here so a query needs no allocation.
    candidates: HVec<u32, MAX_CANDIDATE_PARTS>,
}

impl Default for LocalMap {
    fn default() -> Self {
        Self::new()
    }
}

impl PartialEq for LocalMap {
    /// Compares the contents, not the query scratch.
    fn eq(&self, other: &Self) -> bool {
        self.elements == other.elements
            && self.runs == other.runs
            && self.points == other.points
            && self.truncated == other.truncated
    }
}

impl LocalMap {
    /// An empty local map (about 100 KiB; see [`LocalMap::new_boxed`]).
    pub const fn new() -> Self {
        Self {
            elements: HVec::new(),
            runs: HVec::new(),
            points: HVec::new(),
            truncated: false,
            candidates: HVec::new(),
        }
    }

    /// An empty local map on the heap: the one allocation, made once at start-up.
    pub fn new_boxed() -> Box<Self> {
        Box::new(Self::new())
    }

    /// Empties the map (keeps nothing from the last query).
    pub fn clear(&mut self) {
        self.elements.clear();
        self.runs.clear();
        self.points.clear();
        self.truncated = false;
        self.candidates.clear();
    }

    /// The elements, in map order.
    pub fn elements(&self) -> &[LocalElement] {
        &self.elements
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.elements.len()
    }

    /// True if no element is in range (the runtime then reports `unconstrained`).
    pub fn is_empty(&self) -> bool {
        self.elements.is_empty()
    }

    /// The runs of `element` (empty for an element of another local map).
    pub fn runs(&self, element: &LocalElement) -> &[LocalRun] {
        let s = element.first_run as usize;
        self.runs
            .get(s..s + element.run_count as usize)
            .unwrap_or(&[])
    }

    /// The points of `run`, vehicle frame, metres.
    pub fn points(&self, run: &LocalRun) -> &[[f32; 2]] {
        let s = run.first_point as usize;
        self.points
            .get(s..s + run.point_count as usize)
            .unwrap_or(&[])
    }

    /// True if something was left out for lack of capacity.
    pub fn truncated(&self) -> bool {
        self.truncated
    }

    /// True if the map in range fixes the position along the road: a stop line, crossing or
    /// pole, or any real run end (a mapped dash end, a stop-line end) inside the range.
    pub fn has_longitudinal_cue(&self) -> bool {
        self.elements.iter().any(|e| e.class.is_longitudinal_cue())
            || self.runs.iter().any(|r| r.start_is_real || r.end_is_real)
    }

    /// Appends a hand-built element (tests, replay). On overflow nothing is added, the map is
    /// marked truncated and the error names the full pool.
    pub fn push_element(
        &mut self,
        id: i64,
        class: ElementClass,
        shape: Shape,
        dash: DashPhase,
        runs: &[RunSpec<'_>],
    ) -> Result<(), QueryError> {
        let (saved_runs, saved_points) = (self.runs.len(), self.points.len());
        let result = (|| {
            if self.elements.is_full() {
                return Err("elements");
            }
            for r in runs {
                let first_point = self.points.len() as u32;
                self.points
                    .extend_from_slice(r.points)
                    .map_err(|_| "points")?;
                self.runs
                    .push(LocalRun {
                        first_point,
                        point_count: r.points.len() as u32,
                        start_is_real: r.start_is_real,
                        end_is_real: r.end_is_real,
                    })
                    .map_err(|_| "runs")?;
            }
            let element = LocalElement {
                id,
                class,
                shape,
                dash,
                first_run: saved_runs as u32,
                run_count: (self.runs.len() - saved_runs) as u32,
            };
            self.elements.push(element).map_err(|_| "elements")
        })();
        result.map_err(|what| {
            self.runs.truncate(saved_runs);
            self.points.truncate(saved_points);
            self.truncated = true;
            QueryError::LocalMapFull { what }
        })
    }
}

/// Writes runs into the pools of a [`LocalMap`], remembering an overflow instead of failing.
struct RunWriter<'a> {
    runs: &'a mut HVec<LocalRun, MAX_QUERY_RUNS>,
    points: &'a mut HVec<[f32; 2], MAX_QUERY_POINTS>,
    /// First point and start flag of the run being written.
    open: Option<(usize, bool)>,
    overflow: bool,
}

impl RunWriter<'_> {
    fn begin(&mut self, p: [f64; 2], start_is_real: bool) {
        self.open = Some((self.points.len(), start_is_real));
        self.push(p);
    }

    fn push(&mut self, p: [f64; 2]) {
        let q = [p[0] as f32, p[1] as f32];
        let Some((first, _)) = self.open else { return };
        if self.points.len() > first && self.points.last() == Some(&q) {
            return;
        }
        if self.points.push(q).is_err() {
            self.overflow = true;
        }
    }

    /// Closes the open run; a run with fewer than `min_points` points is discarded.
    fn end(&mut self, end_is_real: bool, min_points: usize) {
        let Some((first, start_is_real)) = self.open.take() else {
            return;
        };
        let count = self.points.len() - first;
        if count < min_points {
            self.points.truncate(first);
            return;
        }
        let run = LocalRun {
            first_point: first as u32,
            point_count: count as u32,
            start_is_real,
            end_is_real,
        };
        if self.runs.push(run).is_err() {
            self.overflow = true;
        }
    }
}

/// Liang–Barsky: the parameter interval of segment `a -> b` inside the closed box, or `None`.
/// A segment that only touches the box in one point is `None` unless it has zero length.
fn clip_segment(a: [f64; 2], b: [f64; 2], r: &BevRange) -> Option<(f64, f64)> {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let edges = [
        (-d[0], a[0] - r.x_min_m),
        (d[0], r.x_max_m - a[0]),
        (-d[1], a[1] - r.y_min_m),
        (d[1], r.y_max_m - a[1]),
    ];
    for (p, q) in edges {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
            if t0 > t1 {
                return None;
            }
        }
    }
    let zero_length = d[0] == 0.0 && d[1] == 0.0;
    (t0 < t1 || zero_length).then_some((t0, t1))
}

/// Clips the chain of vertices `vertex(0) .. vertex(n - 1)` (segments between consecutive
/// ones). `start_is_real` / `end_is_real` say whether vertex 0 / vertex `n - 1` are physical
/// ends (a world part has both or neither; a re-framed run keeps each of its own flags).
fn clip_chain(
    w: &mut RunWriter<'_>,
    n: usize,
    vertex: impl Fn(usize) -> [f64; 2],
    start_is_real: bool,
    end_is_real: bool,
    r: &BevRange,
) {
    if n == 0 {
        return;
    }
    let mut a = vertex(0);
    let mut open = false;
    for i in 0..n - 1 {
        let b = vertex(i + 1);
        match clip_segment(a, b, r) {
            None => {
                if open {
                    w.end(false, 2);
                    open = false;
                }
            }
            Some((t0, t1)) => {
                let at = |t: f64| [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
                if !open || t0 > 0.0 {
                    if open {
                        w.end(false, 2);
                    }
                    let start = if t0 == 0.0 { a } else { at(t0) };
                    w.begin(start, start_is_real && i == 0 && t0 == 0.0);
                }
                w.push(if t1 == 1.0 { b } else { at(t1) });
                open = t1 == 1.0;
                if !open {
                    w.end(false, 2);
                }
            }
        }
        a = b;
    }
    if open {
        w.end(end_is_real, 2);
    }
}

/// How one piece of an element (a world part, or a run of a local map being re-framed) is
/// clipped. The one rule set of [`CompiledMap::query`] and [`LocalMap::reframe`].
#[derive(Debug, Clone, Copy)]
enum Piece {
    /// Each vertex is a one-point run if it lies inside the box (a pole, or a degenerate part).
    Points {
        start_is_real: bool,
        end_is_real: bool,
    },
    /// A closed ring of `n > 2` vertices (the last not repeated), walked from its first vertex
    /// outside the box; its runs have no real ends.
    Ring,
    /// An open chain with these end flags.
    Chain {
        start_is_real: bool,
        end_is_real: bool,
    },
}

/// Clips the `n` vertices of one piece (`vertex(i)`, vehicle frame, f64) into `w`.
fn clip_piece(
    w: &mut RunWriter<'_>,
    piece: Piece,
    n: usize,
    vertex: impl Fn(usize) -> [f64; 2],
    r: &BevRange,
) {
    match piece {
        Piece::Points {
            start_is_real,
            end_is_real,
        } => {
            for i in 0..n {
                let v = vertex(i);
                if r.contains(v[0], v[1]) {
                    w.begin(v, start_is_real);
                    w.end(end_is_real, 1);
                }
            }
        }
        Piece::Ring => {
            let k = (0..n)
                .find(|&k| {
                    let v = vertex(k);
                    !r.contains(v[0], v[1])
                })
                .unwrap_or(0);
            clip_chain(w, n + 1, |m| vertex((k + m) % n), false, false, r);
        }
        Piece::Chain {
            start_is_real,
            end_is_real,
        } => clip_chain(w, n, vertex, start_is_real, end_is_real, r),
    }
}

/// The rigid transform `p -> rot * p + t` of `iso`, in f64, written out so that the query, the
/// re-frame and the Python mirror (`model/bevloc_model/map_encode.py`) do the same arithmetic.
fn transform_fn(iso: &Isometry2<f64>) -> impl Fn([f64; 2]) -> [f64; 2] + Copy + use<> {
    let (c, s) = (iso.rotation.re, iso.rotation.im);
    let t = iso.translation.vector;
    let (tx, ty) = (t.x, t.y);
    move |p: [f64; 2]| [c * p[0] - s * p[1] + tx, s * p[0] + c * p[1] + ty]
}

/// What a query does with a polygon that reaches into the range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Polygons {
    /// Clipped to the box like any line ([`CompiledMap::query`]).
    Clipped,
    /// Stored whole as one closed run ([`CompiledMap::query_margin`]).
    Whole,
}

/// Pose checks shared by the query and the re-frame.
fn check_pose_and_range(iso: &Isometry2<f64>, range: &BevRange) -> Result<(), QueryError> {
    let t = iso.translation.vector;
    let rot = iso.rotation;
    if !(t.x.is_finite() && t.y.is_finite() && rot.re.is_finite() && rot.im.is_finite()) {
        return Err(QueryError::NonFinitePose {
            x: t.x,
            y: t.y,
            yaw_rad: math::atan2(rot.im, rot.re),
        });
    }
    if !range.is_valid() {
        return Err(QueryError::InvalidRange {
            x_min_m: range.x_min_m,
            x_max_m: range.x_max_m,
            y_min_m: range.y_min_m,
            y_max_m: range.y_max_m,
        });
    }
    Ok(())
}

/// The output pools of a clip: elements are appended whole or not at all.
struct ElementSink<'a> {
    elements: &'a mut HVec<LocalElement, MAX_QUERY_ELEMENTS>,
    runs: &'a mut HVec<LocalRun, MAX_QUERY_RUNS>,
    points: &'a mut HVec<[f32; 2], MAX_QUERY_POINTS>,
    truncated: &'a mut bool,
    stats: &'a mut QueryStats,
}

impl ElementSink<'_> {
    /// Clips one element: `pieces` calls [`clip_piece`] for each of its pieces, in order. An
    /// element with no run in range is skipped; one that does not fit is dropped whole.
    fn element(
        &mut self,
        id: i64,
        class: ElementClass,
        shape: Shape,
        dash: DashPhase,
        pieces: impl FnOnce(&mut RunWriter<'_>),
    ) {
        let (saved_runs, saved_points) = (self.runs.len(), self.points.len());
        let mut w = RunWriter {
            runs: &mut *self.runs,
            points: &mut *self.points,
            open: None,
            overflow: false,
        };
        pieces(&mut w);
        let overflow = w.overflow;
        let run_count = self.runs.len() - saved_runs;
        if run_count == 0 && !overflow {
            return;
        }
        self.stats.elements_in_range += 1;
        let element = LocalElement {
            id,
            class,
            shape,
            dash,
            first_run: saved_runs as u32,
            run_count: run_count as u32,
        };
        if overflow || self.elements.push(element).is_err() {
            self.runs.truncate(saved_runs);
            self.points.truncate(saved_points);
            self.stats.elements_dropped += 1;
            *self.truncated = true;
        }
    }

    /// Final counts into the stats.
    fn finish(self) {
        *self.truncated |= self.stats.candidates_truncated;
        self.stats.elements = self.elements.len() as u32;
        self.stats.runs = self.runs.len() as u32;
        self.stats.points = self.points.len() as u32;
        self.stats.truncated = *self.truncated;
    }
}

impl CompiledMap {
    /// The elements within `range` of the vehicle at `world_from_vehicle`, written into `out`
    /// (cleared first) in the vehicle frame. An empty result on the map is `Ok` with
    /// `elements_in_range == 0`. Allocates nothing.
    pub fn query(
        &self,
        world_from_vehicle: &Isometry2<f64>,
        range: &BevRange,
        out: &mut LocalMap,
    ) -> Result<QueryStats, QueryError> {
        self.query_with(world_from_vehicle, range, out, Polygons::Clipped)
    }

    /// A training sample's margin map: [`CompiledMap::query`] at the true pose with a margin
    /// range ([`margin_range`]), except that a polygon with anything in range is stored whole,
    /// as one closed run (last point = first), instead of clipped. [`LocalMap::reframe`] then
    /// walks each ring from its first vertex outside the re-framed box exactly as the query at
    /// that pose would; from clipped pieces it could not tell where the ring starts, and the
    /// runs of a polygon crossing both boxes' edges would come out in another (rotated) order.
    /// The result is for re-framing, not for [`crate::encode`]: its rings reach outside `range`.
    pub fn query_margin(
        &self,
        world_from_true: &Isometry2<f64>,
        range: &BevRange,
        out: &mut LocalMap,
    ) -> Result<QueryStats, QueryError> {
        self.query_with(world_from_true, range, out, Polygons::Whole)
    }

    fn query_with(
        &self,
        world_from_vehicle: &Isometry2<f64>,
        range: &BevRange,
        out: &mut LocalMap,
        polygons: Polygons,
    ) -> Result<QueryStats, QueryError> {
        out.clear();
        check_pose_and_range(world_from_vehicle, range)?;
        let t = world_from_vehicle.translation.vector;
        if self.extent.distance_outside_m(t.x, t.y) > OFF_MAP_MARGIN_M {
            return Err(QueryError::OffMap { x: t.x, y: t.y });
        }
        let mut stats = QueryStats::default();
        self.collect_candidates(world_from_vehicle, range, &mut out.candidates, &mut stats);
        self.clip_candidates(world_from_vehicle, range, out, &mut stats, polygons);
        Ok(stats)
    }

    /// Fills `cands` with the sorted, distinct parts of the cells under the range box.
    fn collect_candidates(
        &self,
        world_from_vehicle: &Isometry2<f64>,
        range: &BevRange,
        cands: &mut HVec<u32, MAX_CANDIDATE_PARTS>,
        stats: &mut QueryStats,
    ) {
        cands.clear();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for (x, y) in [
            (range.x_min_m, range.y_min_m),
            (range.x_max_m, range.y_min_m),
            (range.x_min_m, range.y_max_m),
            (range.x_max_m, range.y_max_m),
        ] {
            let p = world_from_vehicle.transform_point(&nalgebra::Point2::new(x, y));
            lo = [lo[0].min(p.x), lo[1].min(p.y)];
            hi = [hi[0].max(p.x), hi[1].max(p.y)];
        }
        let Some((x0, y0, x1, y1)) = self.grid.cell_range(lo[0], lo[1], hi[0], hi[1]) else {
            return;
        };
        'cells: for cy in y0..=y1 {
            for cx in x0..=x1 {
                for &part in self.grid.cell(cx, cy) {
                    if cands.push(part).is_err() {
                        sort_dedup(cands);
                        if cands.push(part).is_err() {
                            stats.candidates_truncated = true;
                            break 'cells;
                        }
                    }
                }
            }
        }
        sort_dedup(cands);
        stats.candidate_parts = cands.len() as u32;
    }

    /// Clips the candidate parts (sorted, so each element's parts are adjacent) into `out`.
    fn clip_candidates(
        &self,
        world_from_vehicle: &Isometry2<f64>,
        range: &BevRange,
        out: &mut LocalMap,
        stats: &mut QueryStats,
        polygons: Polygons,
    ) {
        let to_vehicle = transform_fn(&world_from_vehicle.inverse());
        let LocalMap {
            elements,
            runs,
            points,
            truncated,
            candidates,
        } = out;
        let owner = |part: u32| {
            self.parts
                .get(part as usize)
                .map_or(u32::MAX, |p| p.element)
        };
        let mut sink = ElementSink {
            elements,
            runs,
            points,
            truncated,
            stats,
        };

        let mut i = 0;
        while i < candidates.len() {
            let element_index = owner(candidates[i]);
            let mut j = i + 1;
            while j < candidates.len() && owner(candidates[j]) == element_index {
                j += 1;
            }
            let group = &candidates[i..j];
            i = j;
            let Some(el) = self.elements.get(element_index as usize) else {
                continue;
            };
            sink.element(el.id, el.class, el.shape, el.dash, |w| {
                for &part_index in group {
                    let Some(part) = self.parts.get(part_index as usize) else {
                        continue;
                    };
                    let pts = self.part_points(part);
                    let n = pts.len();
                    let piece = if el.shape == Shape::Point || n == 1 {
                        let real = el.shape == Shape::Point || el.ends_are_real;
                        Piece::Points {
                            start_is_real: real,
                            end_is_real: real,
                        }
                    } else if el.shape == Shape::Polygon && n > 2 {
                        Piece::Ring
                    } else {
                        Piece::Chain {
                            start_is_real: el.ends_are_real,
                            end_is_real: el.ends_are_real,
                        }
                    };
                    let vertex = |m: usize| to_vehicle(pts[m]);
                    let saved = (w.runs.len(), w.points.len());
                    clip_piece(w, piece, n, vertex, range);
                    if matches!(piece, Piece::Ring)
                        && polygons == Polygons::Whole
                        && w.runs.len() > saved.0
                    {
                        w.runs.truncate(saved.0);
                        w.points.truncate(saved.1);
                        w.begin(vertex(0), false);
                        (1..=n).for_each(|m| w.push(vertex(m % n)));
                        w.end(false, 2);
                    }
                }
            });
        }
        sink.finish();
    }
}

/// Sorts and removes duplicates in place (heapless has no `dedup`).
fn sort_dedup<const N: usize>(v: &mut HVec<u32, N>) {
    v.sort_unstable();
    let mut kept = 0;
    for r in 0..v.len() {
        if kept == 0 || v[r] != v[kept - 1] {
            v[kept] = v[r];
            kept += 1;
        }
    }
    v.truncate(kept);
}

mod ragged;
mod reframe;
pub use ragged::{RaggedError, RaggedLocalMap};
pub use reframe::{MARGIN_PAD_M, margin_range};

#[cfg(test)]
mod tests;

impl QueryError {
    /// The kind of failure: a pose that is not finite or off the map, or a range from the
    /// model's manifest that is empty, is input; a hand-built local map that overflows is the
    /// caller's code at fault (internal).
    pub fn kind(&self) -> ErrorKind {
        match self {
            QueryError::NonFinitePose { .. }
            | QueryError::OffMap { .. }
            | QueryError::InvalidRange { .. } => ErrorKind::Input,
            QueryError::LocalMapFull { .. } => ErrorKind::Internal,
        }
    }
}
