//! The road network: junction points on a sheared, rotated, jittered grid, roads between grid
//! neighbours (some removed: T junctions), stubs that leave the town (dead ends at the map's
//! edge), and each road's centreline (straight, or one bend rounded with a radius of 15 to
//! 800 m). Junction mouths are pulled back from the junction point far enough that no two
//! roads overlap.

use nalgebra::{Point2, Vector2};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::design::{RoadDesign, TownStyle};
use super::path::{Path, direction, filleted, left_normal, max_fillet_radius, wrap};

/// Where a road ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum End {
    Junction(usize),
    /// The map ends here (the lanes stop).
    Dead(Point2<f64>),
}

/// One road, from junction `a` to `b`.
#[derive(Debug, Clone)]
pub struct RoadPlan {
    pub a: usize,
    pub b: End,
    /// Lateral offset of the bend point from the chord's middle, as a fraction of the chord.
    bend: f64,
    /// The radius drawn for the bend (log-uniform 15..800 m), before it is fitted.
    radius_draw: f64,
    pub design: RoadDesign,
    pub path: Path,
    /// Stations of the junction mouths: the road proper is `u0..u1`.
    pub u0: f64,
    pub u1: f64,
}

/// The junctions and roads of a town.
#[derive(Debug, Clone)]
pub struct Network {
    pub junctions: Vec<Point2<f64>>,
    pub roads: Vec<RoadPlan>,
}

/// Smallest angle between two roads at a junction.
const MIN_MOUTH_GAP_RAD: f64 = 40.0 * std::f64::consts::PI / 180.0;
/// Room kept straight beyond a junction mouth: the apron (crossing, stop line) and a little.
pub const APRON_ROOM_M: f64 = 12.0;
/// Shortest road between mouths.
const MIN_ROAD_M: f64 = 30.0;
const MIN_RADIUS_M: f64 = 15.0;
const MAX_RADIUS_M: f64 = 800.0;

/// Draws the network. `size_m` is the town's rough side length.
pub fn layout(rng: &mut ChaCha8Rng, style: &TownStyle, size_m: f64) -> Result<Network, String> {
    let nx = rng.random_range(2..=3usize);
    let ny = rng.random_range(2..=3usize);
    let sx = rng.random_range(0.8..=1.2) * size_m / nx as f64;
    let sy = rng.random_range(0.8..=1.2) * size_m / ny as f64;
    let rot = rng.random_range(0.0..std::f64::consts::TAU);
    let shear = rng.random_range(65f64..=115.0).to_radians();
    let e1 = direction(rot);
    let e2 = direction(rot + shear);
    let jitter = 0.08 * sx.min(sy);
    let mut points = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let p = Point2::origin()
                + e1 * (i as f64 * sx)
                + e2 * (j as f64 * sy)
                + Vector2::new(
                    rng.random_range(-jitter..=jitter),
                    rng.random_range(-jitter..=jitter),
                );
            points.push(p);
        }
    }
    let idx = |i: usize, j: usize| j * nx + i;
    let mut ends: Vec<(usize, End)> = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            if i + 1 < nx && rng.random_bool(0.8) {
                ends.push((idx(i, j), End::Junction(idx(i + 1, j))));
            }
            if j + 1 < ny && rng.random_bool(0.8) {
                ends.push((idx(i, j), End::Junction(idx(i, j + 1))));
            }
        }
    }
    // Stubs out of the town from the grid's border.
    for j in 0..ny {
        for i in 0..nx {
            let mut outward = Vec::new();
            if i == 0 {
                outward.push(-e1);
            }
            if i + 1 == nx {
                outward.push(e1);
            }
            if j == 0 {
                outward.push(-e2);
            }
            if j + 1 == ny {
                outward.push(e2);
            }
            for out in outward {
                if rng.random_bool(0.35) {
                    let turn = rng.random_range(-0.25..=0.25f64);
                    let d = nalgebra::Rotation2::new(turn) * out;
                    let len = rng.random_range(50.0..=90.0);
                    ends.push((idx(i, j), End::Dead(points[idx(i, j)] + d * len)));
                }
            }
        }
    }
    let mut roads: Vec<RoadPlan> = ends
        .into_iter()
        .map(|(a, b)| {
            let bend = if rng.random_bool(0.55) {
                rng.random_range(-0.25..=0.25)
            } else {
                0.0
            };
            let radius_draw = rng
                .random_range(MIN_RADIUS_M.ln()..=MAX_RADIUS_M.ln())
                .exp();
            RoadPlan {
                a,
                b,
                bend,
                radius_draw,
                design: RoadDesign::sample(rng, style, 4),
                path: Path {
                    start: Point2::origin(),
                    heading0: 0.0,
                    pieces: Vec::new(),
                },
                u0: 0.0,
                u1: 0.0,
            }
        })
        .collect();

    for _round in 0..24 {
        keep_largest_component(&mut roads, points.len());
        dead_end_lonely_junctions(&mut roads, &points);
        if roads.is_empty() {
            return Err("no road left after fitting the network".into());
        }
        if !fit(&mut roads, &points) {
            continue;
        }
        // Renumber the junctions that are still used.
        let mut map = vec![usize::MAX; points.len()];
        let mut junctions = Vec::new();
        for r in &roads {
            for j in [Some(r.a), junction_of(r.b)].into_iter().flatten() {
                if map[j] == usize::MAX {
                    map[j] = junctions.len();
                    junctions.push(points[j]);
                }
            }
        }
        for r in &mut roads {
            r.a = map[r.a];
            if let End::Junction(b) = r.b {
                r.b = End::Junction(map[b]);
            }
        }
        return Ok(Network { junctions, roads });
    }
    Err("the network did not settle in 24 rounds of fitting".into())
}

fn junction_of(e: End) -> Option<usize> {
    match e {
        End::Junction(j) => Some(j),
        End::Dead(_) => None,
    }
}

fn end_point(e: End, points: &[Point2<f64>]) -> Point2<f64> {
    match e {
        End::Junction(j) => points[j],
        End::Dead(p) => p,
    }
}

/// Keeps the roads of the largest connected set of junctions.
fn keep_largest_component(roads: &mut Vec<RoadPlan>, n: usize) {
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for r in roads.iter() {
        if let End::Junction(b) = r.b {
            let (x, y) = (find(&mut parent, r.a), find(&mut parent, b));
            parent[x] = y;
        }
    }
    let mut size = vec![0usize; n];
    for r in roads.iter() {
        let root = find(&mut parent, r.a);
        size[root] += 1;
    }
    let Some(best) = (0..n).max_by_key(|&i| (size[i], std::cmp::Reverse(i))) else {
        return;
    };
    roads.retain(|r| find(&mut parent, r.a) == best);
}

/// A junction with a single road is no junction: that road ends there.
fn dead_end_lonely_junctions(roads: &mut [RoadPlan], points: &[Point2<f64>]) {
    let mut degree = vec![0usize; points.len()];
    for r in roads.iter() {
        degree[r.a] += 1;
        if let End::Junction(b) = r.b {
            degree[b] += 1;
        }
    }
    for r in roads.iter_mut() {
        if let End::Junction(b) = r.b
            && degree[b] == 1
        {
            r.b = End::Dead(points[b]);
        } else if degree[r.a] == 1
            && let End::Junction(b) = r.b
        {
            // Turn the road around so that its start is the junction.
            let a = r.a;
            r.a = b;
            r.b = End::Dead(points[a]);
            r.bend = -r.bend;
        }
    }
}

/// The bend point of a road.
fn via(r: &RoadPlan, points: &[Point2<f64>]) -> Point2<f64> {
    let a = points[r.a];
    let b = end_point(r.b, points);
    let chord = b - a;
    let mid = a + chord * 0.5;
    let h = chord.y.atan2(chord.x);
    mid + left_normal(h) * (r.bend * chord.norm())
}

/// One round of fitting: mouth gaps, mouth distances, fillets, lengths. Returns `true` when
/// nothing had to change (the network is final), `false` after a change (fit again).
fn fit(roads: &mut Vec<RoadPlan>, points: &[Point2<f64>]) -> bool {
    // Mouths per junction: (road, at_start, heading away from the junction).
    let mut mouths: Vec<Vec<(usize, bool, f64)>> = vec![Vec::new(); points.len()];
    for (ri, r) in roads.iter().enumerate() {
        let c = via(r, points);
        let da = c - points[r.a];
        mouths[r.a].push((ri, true, da.y.atan2(da.x)));
        if let End::Junction(b) = r.b {
            let db = c - points[b];
            mouths[b].push((ri, false, db.y.atan2(db.x)));
        }
    }
    // Roads meeting at too small an angle: straighten a bent one, else drop one.
    for m in &mut mouths {
        m.sort_by(|x, y| x.2.total_cmp(&y.2));
        let n = m.len();
        if n < 2 {
            continue;
        }
        for k in 0..n {
            let (r1, _, h1) = m[k];
            let (r2, _, h2) = m[(k + 1) % n];
            let gap = wrap(h2 - h1).rem_euclid(std::f64::consts::TAU);
            if gap < MIN_MOUTH_GAP_RAD {
                let bent = [r1, r2]
                    .into_iter()
                    .filter(|&r| roads[r].bend != 0.0)
                    .max_by(|&x, &y| roads[x].bend.abs().total_cmp(&roads[y].bend.abs()));
                match bent {
                    Some(r) => roads[r].bend = 0.0,
                    None => {
                        roads.remove(r1.max(r2));
                    }
                }
                return false;
            }
        }
    }
    // Mouth distance: where road i's strip leaves every neighbour's strip.
    let mut dist = vec![[0.0f64; 2]; roads.len()];
    for m in &mouths {
        for &(ri, at_start, hi) in m {
            let wi = roads[ri].design.half_width();
            let mut d: f64 = 4.0;
            for &(rj, _, hj) in m {
                if rj == ri && m.iter().filter(|x| x.0 == ri).count() == 1 {
                    continue;
                }
                let theta = wrap(hj - hi).abs();
                if theta < 1e-6 || theta > 160f64.to_radians() {
                    continue;
                }
                let wj = roads[rj].design.half_width();
                d = d.max((wj + wi * theta.cos().abs()) / theta.sin() + 2.0);
            }
            dist[ri][if at_start { 0 } else { 1 }] = d;
        }
    }
    let mut changed = false;
    for (ri, r) in roads.iter_mut().enumerate() {
        let a = points[r.a];
        let b = end_point(r.b, points);
        let dead_b = matches!(r.b, End::Dead(_));
        let keep_a = dist[ri][0] + APRON_ROOM_M;
        let keep_b = if dead_b {
            2.0
        } else {
            dist[ri][1] + APRON_ROOM_M
        };
        let c = via(r, points);
        let r_min = (r.design.half_width() + 6.0).max(MIN_RADIUS_M);
        let r_max = max_fillet_radius(a, c, b, keep_a, keep_b).min(MAX_RADIUS_M);
        let radius = r.radius_draw.clamp(r_min, r_max.max(r_min));
        let path = if r.bend == 0.0 {
            filleted(a, c, b, 1.0, 0.0, 0.0)
        } else if r_max < r_min {
            None
        } else {
            filleted(a, c, b, radius, keep_a, keep_b)
        };
        let Some(path) = path else {
            r.bend = 0.0;
            changed = true;
            continue;
        };
        let len = path.length();
        let (u0, u1) = (dist[ri][0], if dead_b { len } else { len - dist[ri][1] });
        if u1 - u0 < MIN_ROAD_M {
            if r.design.lanes_fwd + r.design.lanes_bwd > 2 || r.design.median_w > 0.0 {
                r.design = r.design.narrowed();
            } else {
                // Mark for removal: a zero-length road is dropped below.
                r.u0 = f64::NAN;
            }
            changed = true;
            continue;
        }
        r.path = path;
        r.u0 = u0;
        r.u1 = u1;
    }
    let before = roads.len();
    roads.retain(|r| !r.u0.is_nan());
    !changed && roads.len() == before
}
