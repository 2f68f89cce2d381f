//! The oracle and the cue statistics over many poses of one map, and their tally.

use std::collections::BTreeMap;

use bevloc_map::{BevRange, CompiledMap, HdMap, LocalMap};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use super::cues::{CuesInView, cues_in_view};
use super::{Oracle, OracleResult, OracleTolerance};
use crate::dataset::{DatasetError, sample_rng};
use crate::scene::Scene;
use crate::trajectory::{Split, TrajectoryConfig, TrajectorySampler};

/// One surveyed pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseRecord {
    /// The true pose (x m, y m, yaw rad) in the map frame.
    pub pose: [f64; 3],
    pub cues: CuesInView,
    pub result: OracleResult,
}

/// Lane length and pose records of one map.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MapSurvey {
    pub map: String,
    /// Directed lane length the poses are drawn from, km.
    pub lanes_km: f64,
    pub records: Vec<PoseRecord>,
}

/// Surveys `count` poses of `map` (uniform per metre of directed lane of `split`), pose `i`
/// from [`sample_rng`]`(seed, i)`: the same poses on any thread count.
pub fn survey_map(
    map: &HdMap,
    oracle: &Oracle,
    split: Split,
    count: usize,
    seed: u64,
) -> Result<MapSurvey, DatasetError> {
    let sampler = TrajectorySampler::new(
        map,
        TrajectoryConfig {
            split,
            ..TrajectoryConfig::default()
        },
    )?;
    let compiled = CompiledMap::from_map(map)?;
    let scene = Scene::new(map);
    let records = (0..count)
        .into_par_iter()
        .map(|i| {
            let mut rng: ChaCha8Rng = sample_rng(seed, i as u64);
            let pose = sampler.sample(&mut rng).world_from_vehicle_true;
            let mut local = LocalMap::new_boxed();
            compiled
                .query(&pose, &BevRange::PAPER, &mut local)
                .map_err(|source| DatasetError::Query {
                    index: i as u64,
                    source,
                })?;
            Ok(PoseRecord {
                pose: crate::trajectory::pose_xyyaw(&pose),
                cues: cues_in_view(oracle, &local),
                result: oracle.at(&scene, &pose),
            })
        })
        .collect::<Result<Vec<_>, DatasetError>>()?;
    Ok(MapSurvey {
        map: map.name.clone(),
        lanes_km: sampler.total_length_m() / 1000.0,
        records,
    })
}

/// Shares of poses whose every best hypothesis is within tolerance, per axis.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct WithinShares {
    pub poses: usize,
    pub lateral: f64,
    pub longitudinal: f64,
    pub yaw: f64,
    /// All three axes at once.
    pub all: f64,
}

impl WithinShares {
    fn of<'a>(records: impl Iterator<Item = &'a PoseRecord>, tol: &OracleTolerance) -> Self {
        let mut n = 0usize;
        let mut k = [0usize; 4];
        for r in records {
            n += 1;
            let w = r.result.within(tol);
            for (a, ok) in w.iter().enumerate() {
                k[a] += usize::from(*ok);
            }
            k[3] += usize::from(w.iter().all(|v| *v));
        }
        let share = |c: usize| if n == 0 { 0.0 } else { c as f64 / n as f64 };
        WithinShares {
            poses: n,
            lateral: share(k[0]),
            longitudinal: share(k[1]),
            yaw: share(k[2]),
            all: share(k[3]),
        }
    }
}

/// What a split's README row says: its size, its cues, and the oracle's ceiling.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitReport {
    pub split: String,
    /// Maps (towns or real maps) surveyed.
    pub places: usize,
    pub lanes_km: f64,
    pub poses: usize,
    /// Share of poses with each cue kind in view (and with any).
    pub cue_share: BTreeMap<String, f64>,
    pub tolerance: OracleTolerance,
    /// The oracle over all poses.
    pub oracle: WithinShares,
    /// The oracle over the poses with each cue kind in view, and with none (`none`).
    pub oracle_by_cue: BTreeMap<String, WithinShares>,
}

impl SplitReport {
    /// Tallies the surveys of one split.
    pub fn tally(split: &str, surveys: &[MapSurvey], tol: OracleTolerance) -> SplitReport {
        let all: Vec<&PoseRecord> = surveys.iter().flat_map(|s| &s.records).collect();
        let n = all.len().max(1) as f64;
        let mut cue_share = BTreeMap::new();
        let mut oracle_by_cue = BTreeMap::new();
        for (i, name) in ["stop_line", "crossing", "pole", "dash_end"]
            .iter()
            .enumerate()
        {
            let has = |r: &&PoseRecord| r.cues.named()[i].1;
            cue_share.insert(
                name.to_string(),
                all.iter().filter(|r| has(r)).count() as f64 / n,
            );
            oracle_by_cue.insert(
                name.to_string(),
                WithinShares::of(all.iter().copied().filter(|r| has(&r)), &tol),
            );
        }
        cue_share.insert(
            "any".into(),
            all.iter().filter(|r| r.cues.any()).count() as f64 / n,
        );
        oracle_by_cue.insert(
            "none".into(),
            WithinShares::of(all.iter().copied().filter(|r| !r.cues.any()), &tol),
        );
        SplitReport {
            split: split.to_string(),
            places: surveys.len(),
            lanes_km: surveys.iter().map(|s| s.lanes_km).sum(),
            poses: all.len(),
            cue_share,
            tolerance: tol,
            oracle: WithinShares::of(all.iter().copied(), &tol),
            oracle_by_cue,
        }
    }
}
