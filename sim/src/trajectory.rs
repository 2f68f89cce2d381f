//! Vehicle poses along the lanelets of an HD map, and the training perturbation.
//!
//! # Where poses come from
//! Every [`LaneletKind::Road`] lanelet becomes one directed *lane*: its centreline is the
//! midpoint of the left and right bounds, both resampled by normalised arc length, and a pose's
//! yaw is the centreline's tangent. A lanelet with `one_way == false` also becomes a second lane
//! with the centreline reversed, so both directions of travel are sampled.
//!
//! Traffic handedness ([`HdMap::left_hand_traffic`]) decides nothing here, on purpose: Lanelet2
//! lanelets carry their direction of travel (left and right bounds are given as seen by a
//! driver moving along the lanelet), so a map of a left-hand-traffic country already has its
//! lanelets pointing the way cars drive there. Sampling in the lanelet direction therefore
//! respects the handedness of the map without looking at the flag; flipping directions by the
//! flag would put cars on the wrong side of the road.
//!
//! [`TrajectorySampler::sample`] draws independent poses, uniform per metre of lane, with a
//! small lateral offset within the lane (uniform in ±[`TrajectoryConfig::lateral_offset_m`],
//! 0.3 m by default) so that poses are not all on the exact centre. [`TrajectorySampler::route`]
//! walks one continuous route on the centreline across connected lanes, for the demo.
//!
//! # Splits
//! Lanelets are split into train and validation sets by a fixed hash of the lanelet id
//! ([`split_of`], 85 / 15), so that held-out poses come from lanelets the network never saw.
//! Both directions of a two-way lanelet fall in the same split.
//!
//! # The training perturbation
//! With `delta_init` drawn by [`Perturbation::sample`] as `(dx, dy, dyaw)`, uniform in
//! ±longitudinal, ±lateral, ±yaw in the *true vehicle frame* (ISO 8855: x longitudinal, y
//! lateral):
//!
//! ```text
//! world_from_init = world_from_true * delta_init
//! init_from_true  = delta_init.inverse()   // the network's target, as (x, y, yaw)
//! ```
//!
//! so `world_from_init * init_from_true == world_from_true`: the refined pose is the initial
//! pose composed with the predicted offset. See [`PerturbedPose`].

use std::f64::consts::PI;

use bevloc_map::{HdMap, LaneletKind};
use nalgebra::{Isometry2, Point2, Vector2};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Share of lanelets (by id hash) that go to the training split; the rest is validation.
pub const TRAIN_FRACTION: f64 = 0.85;

/// What went wrong while setting up or walking trajectories.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// The map has no usable road lanelet in the requested split.
    #[error("map {map}: no road lanelet with a usable centreline in split {split}")]
    NoLanes { map: String, split: Split },
    /// A configuration value is out of range (named by `field`).
    #[error("trajectory config: {field} = {value} is out of range ({expected})")]
    BadConfig {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// No continuous route of the requested length exists from any tried start.
    #[error(
        "map {map}: no continuous route of {wanted_m:.1} m found in {attempts} attempts \
         (longest {longest_m:.1} m); ask for fewer poses or a smaller spacing"
    )]
    RouteTooShort {
        map: String,
        wanted_m: f64,
        longest_m: f64,
        attempts: usize,
    },
}

/// Which lanelets a sampler draws from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// The [`TRAIN_FRACTION`] of lanelets whose id hash falls below the cut.
    Train,
    /// The remaining lanelets.
    Val,
    /// Every lanelet.
    #[default]
    All,
}

impl Split {
    /// The name used on the command line and in dataset indexes.
    pub fn key(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::All => "all",
        }
    }

    /// True if a lanelet with this id belongs to this split.
    pub fn contains(self, lanelet_id: i64) -> bool {
        match self {
            Split::All => true,
            s => split_of(lanelet_id) == s,
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

impl std::str::FromStr for Split {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "train" => Ok(Split::Train),
            "val" => Ok(Split::Val),
            "all" => Ok(Split::All),
            other => Err(format!(
                "unknown split {other:?} (expected train, val or all)"
            )),
        }
    }
}

/// The split (train or val) of a lanelet id. A fixed mixer (SplitMix64's finaliser) is used
/// instead of `std`'s hasher, whose output may change between Rust releases.
pub fn split_of(lanelet_id: i64) -> Split {
    let mut z = (lanelet_id as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    let unit = (z >> 11) as f64 / (1u64 << 53) as f64;
    if unit < TRAIN_FRACTION {
        Split::Train
    } else {
        Split::Val
    }
}

/// The half-widths of the uniform training perturbation, in the true vehicle frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Perturbation {
    /// Half-width along vehicle x (forward), metres.
    pub longitudinal_m: f64,
    /// Half-width along vehicle y (left), metres.
    pub lateral_m: f64,
    /// Half-width of the yaw offset, radians.
    pub yaw_rad: f64,
}

impl Perturbation {
    /// The paper's recipe: ±2 m longitudinal, ±1 m lateral, ±2° yaw.
    pub const PAPER: Perturbation = Perturbation {
        longitudinal_m: 2.0,
        lateral_m: 1.0,
        yaw_rad: 2.0 * PI / 180.0,
    };

    /// Draws `delta_init` = (dx, dy, dyaw), each uniform in its closed interval, as the
    /// isometry `true_from_init` (translation (dx, dy), rotation dyaw).
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> Isometry2<f64> {
        let dx = symmetric(rng, self.longitudinal_m);
        let dy = symmetric(rng, self.lateral_m);
        let dyaw = symmetric(rng, self.yaw_rad);
        Isometry2::new(Vector2::new(dx, dy), dyaw)
    }

    /// Bounds `(|x|, |y|, |yaw|)` of the target `init_from_true = delta_init.inverse()`.
    /// The inverse rotates the translation by up to `yaw_rad`, so the translation bounds are a
    /// little wider than the half-widths: `|x| <= lon cos + lat sin`, `|y| <= lat cos + lon sin`.
    pub fn target_bounds(&self) -> [f64; 3] {
        let (s, c) = self.yaw_rad.min(PI / 2.0).sin_cos();
        [
            self.longitudinal_m * c + self.lateral_m * s,
            self.lateral_m * c + self.longitudinal_m * s,
            self.yaw_rad,
        ]
    }
}

impl Default for Perturbation {
    fn default() -> Self {
        Perturbation::PAPER
    }
}

fn symmetric(rng: &mut ChaCha8Rng, half_width: f64) -> f64 {
    if half_width > 0.0 {
        rng.random_range(-half_width..=half_width)
    } else {
        0.0
    }
}

/// One training example's poses: the truth, the perturbed initial guess and the target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerturbedPose {
    /// Where the vehicle really is.
    pub world_from_true: Isometry2<f64>,
    /// The initial pose given to the network: `world_from_true * delta_init`.
    pub world_from_init: Isometry2<f64>,
    /// What the network predicts: the true vehicle pose in the initial frame,
    /// `delta_init.inverse()`.
    pub init_from_true: Isometry2<f64>,
}

impl PerturbedPose {
    /// Applies `delta_init` (as drawn by [`Perturbation::sample`]) to a true pose.
    pub fn new(world_from_true: Isometry2<f64>, delta_init: Isometry2<f64>) -> Self {
        PerturbedPose {
            world_from_true,
            world_from_init: world_from_true * delta_init,
            init_from_true: delta_init.inverse(),
        }
    }

    /// The target as (x m, y m, yaw rad), yaw in (-pi, pi].
    pub fn target(&self) -> [f64; 3] {
        pose_xyyaw(&self.init_from_true)
    }
}

/// An isometry as (x, y, yaw rad), yaw in (-pi, pi].
pub fn pose_xyyaw(pose: &Isometry2<f64>) -> [f64; 3] {
    [
        pose.translation.x,
        pose.translation.y,
        pose.rotation.angle(),
    ]
}

/// (x, y, yaw rad) as an isometry.
pub fn pose_from_xyyaw(p: [f64; 3]) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(p[0], p[1]), p[2])
}

/// One sampled vehicle pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplePose {
    /// The true vehicle pose in the map frame.
    pub world_from_vehicle_true: Isometry2<f64>,
    /// The lanelet it lies on.
    pub lanelet_id: i64,
}

/// Knobs of a [`TrajectorySampler`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryConfig {
    /// Which lanelets to draw from.
    pub split: Split,
    /// Half-width of the uniform lateral offset from the centreline, metres (0.3 by default:
    /// well inside a 3 m lane, enough that poses are not all on the exact centre).
    pub lateral_offset_m: f64,
    /// Arc-length step of the resampled centreline, metres.
    pub resample_step_m: f64,
    /// Lanes shorter than this are skipped (slivers at lanelet splits), metres.
    pub min_lane_length_m: f64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        TrajectoryConfig {
            split: Split::All,
            lateral_offset_m: 0.3,
            resample_step_m: 0.5,
            min_lane_length_m: 1.0,
        }
    }
}

/// How to walk a route: how many poses, how far apart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteSpec {
    /// Number of poses.
    pub count: usize,
    /// Arc length between consecutive poses, metres.
    pub spacing_m: f64,
}

/// A directed lane: one direction of travel over one lanelet.
#[derive(Debug, Clone)]
struct Lane {
    lanelet_id: i64,
    points: Vec<Point2<f64>>,
    /// Cumulative arc length at each point; `s[0] == 0`.
    s: Vec<f64>,
    successors: Vec<usize>,
}

impl Lane {
    fn length_m(&self) -> f64 {
        self.s.last().copied().unwrap_or(0.0)
    }

    /// Position and unit tangent at arc length `s` (clamped to the lane).
    fn at(&self, s: f64) -> (Point2<f64>, Vector2<f64>) {
        let s = s.clamp(0.0, self.length_m());
        // First segment whose end lies at or beyond s.
        let i = self
            .s
            .partition_point(|&si| si < s)
            .clamp(1, self.points.len() - 1);
        let (a, b) = (self.points[i - 1], self.points[i]);
        let seg = self.s[i] - self.s[i - 1];
        let t = if seg > 0.0 {
            (s - self.s[i - 1]) / seg
        } else {
            0.0
        };
        let d = b - a;
        let tangent = if d.norm() > 0.0 {
            d / d.norm()
        } else {
            Vector2::x()
        };
        (a + d * t, tangent)
    }

    fn pose(&self, s: f64, lateral_m: f64) -> Isometry2<f64> {
        let (p, t) = self.at(s);
        let normal = Vector2::new(-t.y, t.x);
        let p = p + normal * lateral_m;
        Isometry2::new(p.coords, t.y.atan2(t.x))
    }
}

/// Draws vehicle poses along the road lanelets of a map (see the module docs).
#[derive(Debug, Clone)]
pub struct TrajectorySampler {
    map_name: String,
    config: TrajectoryConfig,
    lanes: Vec<Lane>,
    /// Cumulative lane length, for length-weighted lane choice.
    cum_length_m: Vec<f64>,
}

/// Greatest distance from a lane's end to the next lane's start that still counts as connected.
const CONNECT_DISTANCE_M: f64 = 1.0;
/// Greatest heading change at a connection.
const CONNECT_ANGLE_RAD: f64 = PI / 4.0;

impl TrajectorySampler {
    /// Builds the directed lanes of `map` in `config.split`.
    pub fn new(map: &HdMap, config: TrajectoryConfig) -> Result<Self, TrajectoryError> {
        check_positive("lateral_offset_m", config.lateral_offset_m, true)?;
        check_positive("resample_step_m", config.resample_step_m, false)?;
        check_positive("min_lane_length_m", config.min_lane_length_m, true)?;
        let mut lanes = Vec::new();
        for lanelet in &map.lanelets {
            if lanelet.kind != LaneletKind::Road || !config.split.contains(lanelet.id) {
                continue;
            }
            let Some(points) = centreline(&lanelet.left, &lanelet.right, config.resample_step_m)
            else {
                log::debug!("lanelet {}: degenerate bounds, skipped", lanelet.id);
                continue;
            };
            let forward = Lane {
                lanelet_id: lanelet.id,
                s: arc_lengths(&points),
                points,
                successors: vec![],
            };
            if forward.length_m() < config.min_lane_length_m {
                continue;
            }
            if !lanelet.one_way {
                let mut points = forward.points.clone();
                points.reverse();
                lanes.push(Lane {
                    lanelet_id: lanelet.id,
                    s: arc_lengths(&points),
                    points,
                    successors: vec![],
                });
            }
            lanes.push(forward);
        }
        if lanes.is_empty() {
            return Err(TrajectoryError::NoLanes {
                map: map.name.clone(),
                split: config.split,
            });
        }
        link_successors(&mut lanes);
        let mut total = 0.0;
        let cum_length_m = lanes
            .iter()
            .map(|l| {
                total += l.length_m();
                total
            })
            .collect();
        Ok(TrajectorySampler {
            map_name: map.name.clone(),
            config,
            lanes,
            cum_length_m,
        })
    }

    /// The configuration it was built with.
    pub fn config(&self) -> &TrajectoryConfig {
        &self.config
    }

    /// Number of directed lanes (two per two-way lanelet).
    pub fn lane_count(&self) -> usize {
        self.lanes.len()
    }

    /// Total directed lane length, metres.
    pub fn total_length_m(&self) -> f64 {
        self.cum_length_m.last().copied().unwrap_or(0.0)
    }

    /// Draws one pose, uniform per metre of directed lane, with a uniform lateral offset.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> SamplePose {
        let (i, s) = self.sample_lane(rng);
        let lane = &self.lanes[i];
        let lateral = symmetric(rng, self.config.lateral_offset_m);
        SamplePose {
            world_from_vehicle_true: lane.pose(s, lateral),
            lanelet_id: lane.lanelet_id,
        }
    }

    /// A lane index (length-weighted) and an arc length on it (uniform).
    fn sample_lane(&self, rng: &mut ChaCha8Rng) -> (usize, f64) {
        let u = rng.random_range(0.0..self.total_length_m());
        let i = self
            .cum_length_m
            .partition_point(|&c| c <= u)
            .min(self.lanes.len() - 1);
        (i, rng.random_range(0.0..=self.lanes[i].length_m()))
    }

    /// Walks one continuous route of `spec.count` centreline poses `spec.spacing_m` apart,
    /// following connected lanes (end within 1 m of the next start, heading change under 45°)
    /// and choosing among successors at random. Dead ends are retried from new random starts.
    pub fn route(
        &self,
        rng: &mut ChaCha8Rng,
        spec: RouteSpec,
    ) -> Result<Vec<SamplePose>, TrajectoryError> {
        check_positive("spacing_m", spec.spacing_m, false)?;
        const ATTEMPTS: usize = 64;
        let wanted_m = spec.spacing_m * spec.count.saturating_sub(1) as f64;
        let mut longest_m: f64 = 0.0;
        for _ in 0..ATTEMPTS {
            let (mut lane_i, mut s) = self.sample_lane(rng);
            let mut poses = Vec::with_capacity(spec.count);
            let mut walked_m = 0.0;
            while poses.len() < spec.count {
                let lane = &self.lanes[lane_i];
                if s <= lane.length_m() {
                    poses.push(SamplePose {
                        world_from_vehicle_true: lane.pose(s, 0.0),
                        lanelet_id: lane.lanelet_id,
                    });
                    s += spec.spacing_m;
                    walked_m += spec.spacing_m;
                    continue;
                }
                if lane.successors.is_empty() {
                    break;
                }
                s -= lane.length_m();
                lane_i = lane.successors[rng.random_range(0..lane.successors.len())];
            }
            if poses.len() == spec.count {
                return Ok(poses);
            }
            longest_m = longest_m.max(walked_m - spec.spacing_m);
        }
        Err(TrajectoryError::RouteTooShort {
            map: self.map_name.clone(),
            wanted_m,
            longest_m,
            attempts: ATTEMPTS,
        })
    }
}

fn check_positive(field: &'static str, value: f64, zero_ok: bool) -> Result<(), TrajectoryError> {
    let ok = value.is_finite() && (value > 0.0 || (zero_ok && value == 0.0));
    if ok {
        Ok(())
    } else {
        let expected = if zero_ok {
            "finite, >= 0"
        } else {
            "finite, > 0"
        };
        Err(TrajectoryError::BadConfig {
            field,
            value,
            expected,
        })
    }
}

/// Cumulative arc length along a polyline, starting at 0.
fn arc_lengths(points: &[Point2<f64>]) -> Vec<f64> {
    let mut s = Vec::with_capacity(points.len());
    let mut total = 0.0;
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            total += (p - points[i - 1]).norm();
        }
        s.push(total);
    }
    s
}

/// The point at normalised arc length `u` in [0, 1] of a polyline with arc lengths `s`.
fn at_fraction(points: &[Point2<f64>], s: &[f64], u: f64) -> Point2<f64> {
    let total = s.last().copied().unwrap_or(0.0);
    let target = u.clamp(0.0, 1.0) * total;
    let i = s
        .partition_point(|&si| si < target)
        .clamp(1, points.len() - 1);
    let seg = s[i] - s[i - 1];
    let t = if seg > 0.0 {
        (target - s[i - 1]) / seg
    } else {
        0.0
    };
    points[i - 1] + (points[i] - points[i - 1]) * t
}

/// The centreline: midpoints of the left and right bounds, each resampled at the same
/// normalised arc lengths, with about `step_m` between samples. `None` if a bound has fewer
/// than two points, zero length or a non-finite coordinate.
fn centreline(
    left: &[Point2<f64>],
    right: &[Point2<f64>],
    step_m: f64,
) -> Option<Vec<Point2<f64>>> {
    if left.len() < 2 || right.len() < 2 {
        return None;
    }
    if left
        .iter()
        .chain(right)
        .any(|p| !p.x.is_finite() || !p.y.is_finite())
    {
        return None;
    }
    let (sl, sr) = (arc_lengths(left), arc_lengths(right));
    let (ll, lr) = (*sl.last()?, *sr.last()?);
    if !(ll > 0.0 && lr > 0.0) {
        return None;
    }
    let n = ((ll.max(lr) / step_m).ceil() as usize).max(1) + 1;
    let points = (0..n)
        .map(|k| {
            let u = k as f64 / (n - 1) as f64;
            let (a, b) = (at_fraction(left, &sl, u), at_fraction(right, &sr, u));
            Point2::from((a.coords + b.coords) * 0.5)
        })
        .collect();
    Some(points)
}

fn link_successors(lanes: &mut [Lane]) {
    let ends: Vec<(Point2<f64>, Vector2<f64>)> = lanes.iter().map(|l| l.at(l.length_m())).collect();
    let starts: Vec<(Point2<f64>, Vector2<f64>)> = lanes.iter().map(|l| l.at(0.0)).collect();
    for (i, lane) in lanes.iter_mut().enumerate() {
        let (end_p, end_t) = ends[i];
        lane.successors = (0..starts.len())
            .filter(|&j| {
                let (start_p, start_t) = starts[j];
                j != i
                    && (start_p - end_p).norm() <= CONNECT_DISTANCE_M
                    && end_t.dot(&start_t) >= CONNECT_ANGLE_RAD.cos()
            })
            .collect();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevloc_map::Lanelet;
    use rand::SeedableRng;

    fn lanelet(id: i64, x0: f64, x1: f64, one_way: bool) -> Lanelet {
        // A straight eastbound lane, 3.5 m wide, centred on y = 0; left bound is north.
        Lanelet {
            id,
            kind: LaneletKind::Road,
            left: vec![Point2::new(x0, 1.75), Point2::new(x1, 1.75)],
            right: vec![
                Point2::new(x0, -1.75),
                Point2::new((x0 + x1) / 2.0, -1.75),
                Point2::new(x1, -1.75),
            ],
            one_way,
        }
    }

    fn map(lanelets: Vec<Lanelet>) -> HdMap {
        HdMap::in_local_frame("test", vec![], lanelets)
    }

    #[test]
    fn composing_initial_with_target_gives_the_true_pose() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..1000 {
            let world_from_true = Isometry2::new(
                Vector2::new(
                    rng.random_range(-500.0..500.0),
                    rng.random_range(-500.0..500.0),
                ),
                rng.random_range(-PI..PI),
            );
            let p = PerturbedPose::new(world_from_true, Perturbation::PAPER.sample(&mut rng));
            let back = p.world_from_init * pose_from_xyyaw(p.target());
            let (a, b) = (pose_xyyaw(&back), pose_xyyaw(&world_from_true));
            assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
            let dyaw = (a[2] - b[2] + PI).rem_euclid(2.0 * PI) - PI;
            assert!(dyaw.abs() < 1e-9, "yaw {} vs {}", a[2], b[2]);
        }
    }

    #[test]
    fn perturbation_is_in_the_vehicle_frame_and_within_bounds() {
        // Vehicle facing north: a pure longitudinal offset moves the initial pose north.
        let world_from_true = Isometry2::new(Vector2::new(10.0, 20.0), PI / 2.0);
        let delta = Isometry2::new(Vector2::new(2.0, 0.0), 0.0);
        let p = PerturbedPose::new(world_from_true, delta);
        assert!((p.world_from_init.translation.x - 10.0).abs() < 1e-12);
        assert!((p.world_from_init.translation.y - 22.0).abs() < 1e-12);
        // Target: the true vehicle sits 2 m behind the initial frame.
        assert!((p.target()[0] + 2.0).abs() < 1e-12);

        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let bounds = Perturbation::PAPER.target_bounds();
        let mut max = [0.0f64; 3];
        for _ in 0..5000 {
            let d = pose_xyyaw(&Perturbation::PAPER.sample(&mut rng));
            assert!(
                d[0].abs() <= 2.0 && d[1].abs() <= 1.0 && d[2].abs() <= 2f64.to_radians() + 1e-15
            );
            let t = PerturbedPose::new(Isometry2::identity(), pose_from_xyyaw(d)).target();
            for k in 0..3 {
                assert!(t[k].abs() <= bounds[k] + 1e-12);
                max[k] = max[k].max(t[k].abs());
            }
        }
        // The draws reach close to the edges (uniform, not clipped to a narrower range).
        assert!(max[0] > 1.95 && max[1] > 0.95 && max[2] > 0.034);
    }

    #[test]
    fn split_is_deterministic_and_roughly_85_15() {
        assert_eq!(split_of(12345), split_of(12345));
        let train = (0..10_000)
            .filter(|&id| split_of(id) == Split::Train)
            .count();
        assert!((8300..8700).contains(&train), "train share {train}");
        assert!(Split::All.contains(3) && Split::Train.contains(3) != Split::Val.contains(3));
        assert_eq!("val".parse::<Split>(), Ok(Split::Val));
        assert!("test".parse::<Split>().unwrap_err().contains("test"));
    }

    #[test]
    fn centreline_is_the_midpoint_and_yaw_follows_travel() {
        let m = map(vec![lanelet(1, 0.0, 100.0, true)]);
        let cfg = TrajectoryConfig {
            lateral_offset_m: 0.0,
            ..Default::default()
        };
        let sampler = TrajectorySampler::new(&m, cfg).unwrap();
        assert_eq!(sampler.lane_count(), 1);
        assert!((sampler.total_length_m() - 100.0).abs() < 1e-9);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..100 {
            let p = sampler.sample(&mut rng);
            assert_eq!(p.lanelet_id, 1);
            let [x, y, yaw] = pose_xyyaw(&p.world_from_vehicle_true);
            assert!((0.0..=100.0).contains(&x) && y.abs() < 1e-9 && yaw.abs() < 1e-9);
        }
    }

    #[test]
    fn two_way_lanelets_are_sampled_in_both_directions_with_bounded_offset() {
        let m = map(vec![lanelet(1, 0.0, 100.0, false)]);
        let sampler = TrajectorySampler::new(&m, TrajectoryConfig::default()).unwrap();
        assert_eq!(sampler.lane_count(), 2);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (mut east, mut west) = (0, 0);
        for _ in 0..400 {
            let [_, y, yaw] = pose_xyyaw(&sampler.sample(&mut rng).world_from_vehicle_true);
            assert!(y.abs() <= 0.3 + 1e-12);
            if yaw.abs() < 1e-9 {
                east += 1;
            } else {
                assert!((yaw.abs() - PI).abs() < 1e-9);
                west += 1;
            }
        }
        assert!(east > 150 && west > 150, "east {east}, west {west}");
    }

    #[test]
    fn empty_split_and_bad_config_are_errors() {
        let mut m = map(vec![lanelet(1, 0.0, 100.0, true)]);
        m.lanelets[0].kind = LaneletKind::Walkway;
        let err = TrajectorySampler::new(&m, TrajectoryConfig::default()).unwrap_err();
        assert!(matches!(err, TrajectoryError::NoLanes { .. }));
        assert!(err.to_string().contains("test"));
        let m = map(vec![lanelet(1, 0.0, 100.0, true)]);
        let cfg = TrajectoryConfig {
            resample_step_m: f64::NAN,
            ..Default::default()
        };
        let err = TrajectorySampler::new(&m, cfg).unwrap_err();
        assert!(err.to_string().contains("resample_step_m"));
    }

    #[test]
    fn route_is_continuous_across_connected_lanelets() {
        let m = map(vec![
            lanelet(1, 0.0, 50.0, true),
            lanelet(2, 50.0, 100.0, true),
        ]);
        let sampler = TrajectorySampler::new(&m, TrajectoryConfig::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let route = sampler
            .route(
                &mut rng,
                RouteSpec {
                    count: 60,
                    spacing_m: 1.0,
                },
            )
            .unwrap();
        assert_eq!(route.len(), 60);
        for w in route.windows(2) {
            let d = (w[1].world_from_vehicle_true.translation.vector
                - w[0].world_from_vehicle_true.translation.vector)
                .norm();
            assert!((d - 1.0).abs() < 1e-6, "step {d}");
        }
        assert!(route.iter().any(|p| p.lanelet_id == 1) && route.iter().any(|p| p.lanelet_id == 2));
        let err = sampler
            .route(
                &mut rng,
                RouteSpec {
                    count: 500,
                    spacing_m: 1.0,
                },
            )
            .unwrap_err();
        assert!(matches!(err, TrajectoryError::RouteTooShort { .. }));
    }

    fn bundled(rel: &str) -> HdMap {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../runtime/map/maps")
            .join(rel);
        bevloc_map::load_map(&path, &bevloc_map::LoadOptions::default()).unwrap()
    }

    fn inside(poly: &[Point2<f64>], p: &Point2<f64>) -> bool {
        let mut inside = false;
        for i in 0..poly.len() {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
                inside = !inside;
            }
        }
        inside
    }

    #[test]
    fn poses_on_the_bundled_maps_lie_inside_their_lanelets() {
        for rel in [
            "karlsruhe_fzi/mapping_example.osm",
            "tokyo_tier4/lanelet2_map.osm",
        ] {
            let m = bundled(rel);
            let all = TrajectorySampler::new(&m, TrajectoryConfig::default()).unwrap();
            let train = TrajectorySampler::new(
                &m,
                TrajectoryConfig {
                    split: Split::Train,
                    ..Default::default()
                },
            );
            let val = TrajectorySampler::new(
                &m,
                TrajectoryConfig {
                    split: Split::Val,
                    ..Default::default()
                },
            );
            let (train, val) = (train.unwrap(), val.unwrap());
            assert_eq!(
                train.lane_count() + val.lane_count(),
                all.lane_count(),
                "{rel}"
            );
            assert!(
                val.lane_count() > 0 && train.lane_count() > val.lane_count(),
                "{rel}"
            );
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let mut outside = 0;
            for _ in 0..500 {
                let p = val.sample(&mut rng);
                assert_eq!(split_of(p.lanelet_id), Split::Val);
                let l = m.lanelets.iter().find(|l| l.id == p.lanelet_id).unwrap();
                let poly: Vec<_> = l.left.iter().chain(l.right.iter().rev()).copied().collect();
                if !inside(
                    &poly,
                    &Point2::from(p.world_from_vehicle_true.translation.vector),
                ) {
                    outside += 1;
                }
            }
            // Only poses at the very ends of a lanelet may fall a hair outside its polygon.
            assert!(
                outside <= 5,
                "{rel}: {outside} of 500 poses outside their lanelet"
            );
            let route = all.route(
                &mut rng,
                RouteSpec {
                    count: 100,
                    spacing_m: 1.0,
                },
            );
            assert_eq!(route.unwrap().len(), 100, "{rel}");
        }
    }

    #[test]
    fn same_seed_same_poses() {
        let m = map(vec![
            lanelet(1, 0.0, 50.0, false),
            lanelet(2, 50.0, 100.0, true),
        ]);
        let sampler = TrajectorySampler::new(&m, TrajectoryConfig::default()).unwrap();
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..20)
                .map(|_| sampler.sample(&mut rng))
                .collect::<Vec<_>>()
        };
        assert_eq!(draw(9), draw(9));
        assert_ne!(draw(9), draw(10));
    }
}

impl TrajectoryError {
    /// The kind of failure: a map without usable lanes, a configuration out of range or a
    /// route that cannot be found are all the caller's input (the map or the settings).
    pub fn kind(&self) -> bevloc_core::ErrorKind {
        match self {
            TrajectoryError::NoLanes { .. }
            | TrajectoryError::BadConfig { .. }
            | TrajectoryError::RouteTooShort { .. } => bevloc_core::ErrorKind::Input,
        }
    }
}
