//! What the cameras see, the map says: every dash end painted in view of a simulated sample is
//! a real part end of the map the network is given ([`bevloc_sim::sim_world`]).
//!
//! For poses drawn by the [`TrajectorySampler`] on each bundled map, the test walks along every
//! dashed divider of the loaded map in 5 cm steps inside the 60 m x 30 m BEV range and reads the
//! scene's ground truth at the line's centre. A step from a dashed divider's paint to bare ground
//! (road, sidewalk, curb, grass) is a painted dash end; it must lie within [`TOLERANCE_M`] of a
//! real run end (`start_is_real` / `end_is_real`) of a divider in `CompiledMap::query` at that
//! pose. Steps into other paint (a stop line, a crossing, a solid line) are no visible end.
//!
//! The same walk on the loaded map itself (scene and network map both built from it, as before
//! the training world existed) shows what the test catches: `--nocapture` prints, per map, the
//! share of poses with a painted dash end the map does not hold, before and after.

use std::path::{Path, PathBuf};

use bevloc_map::{
    BevRange, CompiledMap, DashPhase, ElementClass, HdMap, LoadOptions, LocalMap, load_map,
};
use bevloc_sim::{GroundClass, Scene, TrajectoryConfig, TrajectorySampler, sim_world};
use nalgebra::{Isometry2, Point2, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Walking step along a line.
const STEP_M: f64 = 0.05;
/// A painted dash end must lie this close to a real end of the map.
const TOLERANCE_M: f64 = 0.1;
/// Walked points stay this far inside the BEV range, so that no dash end sits on its edge.
const EDGE_MARGIN_M: f64 = 0.2;
/// Mapped dashes are walked this far beyond their ends, to see where their paint stops.
const OVERRUN_M: f64 = 0.5;
/// Poses per map.
const POSES: usize = 200;

fn bundled(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../runtime/map/maps")
        .join(rel)
}

/// The polylines walked for one dashed divider of the loaded map: an unmapped line as it is,
/// each mapped dash extended by [`OVERRUN_M`] at both ends.
fn walks(map: &HdMap) -> Vec<Vec<Point2<f64>>> {
    let mut out = Vec::new();
    for e in &map.elements {
        if e.class != ElementClass::Divider || e.dash == DashPhase::Solid {
            continue;
        }
        for part in &e.parts {
            let mut line = part.clone();
            if line.len() < 2 {
                continue;
            }
            let n = line.len();
            let (d0, d1) = (line[0] - line[1], line[n - 1] - line[n - 2]);
            if d0.norm() > 0.0 && d1.norm() > 0.0 {
                line.insert(0, line[0] + d0.normalize() * OVERRUN_M);
                line.push(line[n] + d1.normalize() * OVERRUN_M);
            }
            out.push(line);
        }
    }
    out
}

/// Points every [`STEP_M`] along a polyline, with the unit direction there.
fn samples(line: &[Point2<f64>]) -> Vec<(Point2<f64>, Vector2<f64>)> {
    let mut out = Vec::new();
    let mut carry = 0.0;
    for w in line.windows(2) {
        let d = w[1] - w[0];
        let len = d.norm();
        if !(len > 0.0) {
            continue;
        }
        let u = d / len;
        let mut s = carry;
        while s < len {
            out.push((w[0] + u * s, u));
            s += STEP_M;
        }
        carry = s - len;
    }
    out
}

/// What the walk sees at a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Seen {
    /// Paint of a dashed divider running along the walk.
    Dash,
    /// Unpainted ground.
    Bare,
    /// Any other paint (stop line, crossing, solid line, a line across the walk).
    Other,
}

/// A point and the unit direction of the element's segment nearest to `q`.
fn segment_near(
    map: &HdMap,
    element: usize,
    q: &Point2<f64>,
) -> Option<(Point2<f64>, Vector2<f64>)> {
    let e = map.elements.get(element)?;
    let mut best: Option<(f64, Point2<f64>, Vector2<f64>)> = None;
    for w in e.parts.iter().flat_map(|p| p.windows(2)) {
        let ab = w[1] - w[0];
        if !(ab.norm() > 0.0) {
            continue;
        }
        let t = ((q - w[0]).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        let d = (w[0] + ab * t - q).norm();
        if best.is_none_or(|(bd, _, _)| d < bd) {
            best = Some((d, w[0], ab.normalize()));
        }
    }
    best.map(|(_, a, u)| (a, u))
}

fn direction_near(map: &HdMap, element: usize, q: &Point2<f64>) -> Option<Vector2<f64>> {
    segment_near(map, element, q).map(|(_, u)| u)
}

/// True if the walk left element `element`'s paint at `painted` towards `bare` through the
/// paint's end rather than its side: `bare` is still inside the band of the segment's line
/// (where a walk along a bending or merging line slips off sideways, it is not).
fn left_through_end(
    map: &HdMap,
    element: usize,
    painted: &Point2<f64>,
    bare: &Point2<f64>,
) -> bool {
    let Some((a, u)) = segment_near(map, element, painted) else {
        return false;
    };
    let half_width = map.elements[element].width_m * 0.5;
    let offset = (bare - a).perp(&u).abs();
    offset < half_width - 1e-3
}

fn seen(scene: &Scene, map: &HdMap, q: Point2<f64>, along: Vector2<f64>) -> Seen {
    let class = scene.ground_class(q);
    if !class.is_paint() {
        return Seen::Bare;
    }
    let Some(i) = scene.paint_element_at(q) else {
        return Seen::Other;
    };
    let e = &map.elements[i];
    let dashed = e.class == ElementClass::Divider && e.dash != DashPhase::Solid;
    let parallel = direction_near(map, i, &q).is_some_and(|u| u.dot(&along).abs() > 0.95);
    if class == GroundClass::LaneMarking && dashed && parallel {
        Seen::Dash
    } else {
        Seen::Other
    }
}

/// One world: the scene the cameras see and the map the network is given.
struct World<'a> {
    scene: &'a Scene,
    map: &'a HdMap,
    compiled: &'a CompiledMap,
}

/// Per pose: painted dash ends in view, those without a real map end near them, and the
/// real dash ends of mapped dividers the network's map holds in view.
#[derive(Debug, Default, Clone, Copy)]
struct PoseCount {
    painted_ends: usize,
    unmapped_ends: usize,
    mapped_ends: usize,
}

fn count_at(
    world: &World,
    lines: &[Vec<(Point2<f64>, Vector2<f64>)>],
    pose: &Isometry2<f64>,
    local: &mut LocalMap,
    worst: &mut Vec<(f64, Point2<f64>)>,
) -> PoseCount {
    let range = BevRange::PAPER;
    world.compiled.query(pose, &range, local).unwrap();
    let mut real_ends: Vec<[f32; 2]> = Vec::new();
    let mut count = PoseCount::default();
    for el in local.elements() {
        if el.class != ElementClass::Divider {
            continue;
        }
        for run in local.runs(el) {
            let pts = local.points(run);
            let (Some(first), Some(last)) = (pts.first(), pts.last()) else {
                continue;
            };
            for (real, p) in [(run.start_is_real, first), (run.end_is_real, last)] {
                if real {
                    real_ends.push(*p);
                    count.mapped_ends += usize::from(el.dash == DashPhase::Mapped);
                }
            }
        }
    }
    let inv = pose.inverse();
    let inside = |q: &Point2<f64>| {
        let v = inv * q;
        v.x > range.x_min_m + EDGE_MARGIN_M
            && v.x < range.x_max_m - EDGE_MARGIN_M
            && v.y > range.y_min_m + EDGE_MARGIN_M
            && v.y < range.y_max_m - EDGE_MARGIN_M
    };
    let centre = pose.translation.vector;
    for line in lines {
        let mut previous: Option<(Point2<f64>, Seen)> = None;
        for &(q, u) in line {
            // Cheap reject before the exact box test: the range's half-diagonal is 33.5 m.
            if (q.coords - centre).norm() > 34.0 || !inside(&q) {
                previous = None;
                continue;
            }
            let now = seen(world.scene, world.map, q, u);
            if let Some((p, before)) = previous {
                let (painted, bare) = match (before, now) {
                    (Seen::Dash, Seen::Bare) => (Some(p), q),
                    (Seen::Bare, Seen::Dash) => (Some(q), p),
                    _ => (None, q),
                };
                let is_end = painted.is_some_and(|painted| {
                    world
                        .scene
                        .paint_element_at(painted)
                        .is_some_and(|i| left_through_end(world.map, i, &painted, &bare))
                });
                if is_end {
                    count.painted_ends += 1;
                    let at = Point2::from((p.coords + q.coords) * 0.5);
                    let v = inv * at;
                    let nearest = real_ends
                        .iter()
                        .map(|e| ((e[0] as f64 - v.x).powi(2) + (e[1] as f64 - v.y).powi(2)).sqrt())
                        .fold(f64::INFINITY, f64::min);
                    if nearest > TOLERANCE_M {
                        count.unmapped_ends += 1;
                        worst.push((nearest, at));
                    }
                }
            }
            previous = Some((q, now));
        }
    }
    count
}

struct Totals {
    poses_with_unmapped_end: usize,
    painted_ends: usize,
    unmapped_ends: usize,
    mapped_ends: usize,
}

fn run(
    world: &World,
    lines: &[Vec<(Point2<f64>, Vector2<f64>)>],
    poses: &[Isometry2<f64>],
) -> (Totals, Vec<(f64, Point2<f64>)>) {
    let mut local = LocalMap::new_boxed();
    let mut worst = Vec::new();
    let mut t = Totals {
        poses_with_unmapped_end: 0,
        painted_ends: 0,
        unmapped_ends: 0,
        mapped_ends: 0,
    };
    for pose in poses {
        let c = count_at(world, lines, pose, &mut local, &mut worst);
        t.poses_with_unmapped_end += usize::from(c.unmapped_ends > 0);
        t.painted_ends += c.painted_ends;
        t.unmapped_ends += c.unmapped_ends;
        t.mapped_ends += c.mapped_ends;
    }
    (t, worst)
}

fn check_map(rel: &str, min_share_before: f64) {
    let raw = load_map(&bundled(rel), &LoadOptions::default()).unwrap();
    let world_map = sim_world(&raw);
    assert_eq!(
        world_map
            .elements
            .iter()
            .filter(|e| e.dash == DashPhase::Unmapped)
            .count(),
        0,
        "{rel}: the simulated world has no unmapped dashes"
    );
    let sampler = TrajectorySampler::new(&world_map, TrajectoryConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let poses: Vec<Isometry2<f64>> = (0..POSES)
        .map(|_| sampler.sample(&mut rng).world_from_vehicle_true)
        .collect();
    let lines: Vec<Vec<(Point2<f64>, Vector2<f64>)>> =
        walks(&raw).iter().map(|l| samples(l)).collect();

    let (scene_raw, scene_world) = (Scene::new(&raw), Scene::new(&world_map));
    let (compiled_raw, compiled_world) = (
        CompiledMap::from_map(&raw).unwrap(),
        CompiledMap::from_map(&world_map).unwrap(),
    );
    let before = World {
        scene: &scene_raw,
        map: &raw,
        compiled: &compiled_raw,
    };
    let after = World {
        scene: &scene_world,
        map: &world_map,
        compiled: &compiled_world,
    };
    let (b, _) = run(&before, &lines, &poses);
    let (a, worst) = run(&after, &lines, &poses);
    let share = |t: &Totals| t.poses_with_unmapped_end as f64 / poses.len() as f64;
    println!(
        "{rel}: {} poses; painted dash ends in view {} before / {} after; without a real map end \
         {} / {}; poses with one {:.1}% / {:.1}%; real dash ends of mapped dividers in the \
         network's map {} / {}",
        poses.len(),
        b.painted_ends,
        a.painted_ends,
        b.unmapped_ends,
        a.unmapped_ends,
        100.0 * share(&b),
        100.0 * share(&a),
        b.mapped_ends,
        a.mapped_ends
    );
    assert!(
        a.painted_ends > 10 * poses.len() / 10,
        "{rel}: the walk finds painted dash ends ({})",
        a.painted_ends
    );
    assert_eq!(
        a.unmapped_ends,
        0,
        "{rel}: painted dash ends with no real map end within {TOLERANCE_M} m (distance, map \
         point): {:?}",
        &worst[..worst.len().min(10)]
    );
    assert!(
        share(&b) >= min_share_before,
        "{rel}: the loaded map misses painted dash ends in {:.1}% of poses",
        100.0 * share(&b)
    );
    assert!(
        a.mapped_ends > b.mapped_ends,
        "{rel}: mapped dash ends in view {} -> {}",
        b.mapped_ends,
        a.mapped_ends
    );
    // The paint did not move: both scenes see the same number of dash ends, give or take the
    // cut ends that had a round join (0.06 m) and now a flat one.
    let diff = a.painted_ends.abs_diff(b.painted_ends);
    assert!(
        diff * 50 <= b.painted_ends,
        "{rel}: {} painted dash ends before, {} after",
        b.painted_ends,
        a.painted_ends
    );
}

#[test]
fn karlsruhe_dash_ends_in_view_are_in_the_map() {
    check_map("karlsruhe_fzi/mapping_example.osm", 0.5);
}

#[test]
fn tokyo_dash_ends_in_view_are_in_the_map() {
    check_map("tokyo_tier4/lanelet2_map.osm", 0.05);
}
