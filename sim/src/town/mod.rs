//! Procedural towns as real Lanelet2 maps.
//!
//! [`generate_town`] draws, from one seed, a small town (about 300 m x 300 m): junctions on a
//! sheared, rotated, jittered grid (T, X and skewed junctions, corners, dead ends where roads
//! leave the map), straight and curved roads (one bend per road, radius 15 to 800 m), 1 to 4
//! lanes per direction at 2.7 to 3.9 m, medians (painted or raised), shoulders and curbs,
//! left- or right-hand traffic, dashed dividers whose every dash is mapped (`type=start` /
//! `type=end` nodes; dash and gap 0.7 to 9 m, random phase), solid, double and yellow lines,
//! stop lines, zebra and plain crossings, traffic lights and signs; and places with little or
//! no paint (worn stretches, sparse towns, plain roads with only solid lines and no cue along
//! them). The result is Lanelet2 OSM text that `bevloc_map::load_map` reads unchanged and that
//! Lanelet2 itself loads and routes on (`model/scripts/check_lanelet2.py`).
//!
//! Module map: [`design`] draws a road's cross-section and styles, [`layout`] the network and
//! centrelines ([`path`]), [`road`] writes a road, [`junction`] a junction's lanelets and
//! corners, [`osm_out`] the XML, [`validate`] checks the text through the project's loader.
//!
//! **Determinism.** Everything comes from one `ChaCha8Rng` seeded from the seed; the text of a
//! seed is the same on every run and platform (`f64` formatting and arithmetic are
//! deterministic, no hash-map iteration order is used).
//!
//! **Retries.** A draw can fail its own checks (a junction whose connections cannot all be
//! shaped, a network that does not settle). Then the generator draws again from the sub-seed
//! `splitmix64(seed ^ attempt)`, attempt 1, 2, ... up to [`MAX_ATTEMPTS`]; the summary's
//! `attempts` says how many draws the town took. If every attempt fails the error names the
//! seed and the last failure.

pub mod design;
pub mod junction;
pub mod layout;
pub mod osm_out;
pub mod path;
pub mod road;
pub mod validate;

use std::path::{Path, PathBuf};
use std::time::Instant;

use bevloc_map::HdMap;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use self::design::TownStyle;
use self::osm_out::{ANCHORS, OsmDoc};
use self::road::{LaneletRec, Mouth};

/// How many draws a seed gets before [`TownError::Invalid`].
pub const MAX_ATTEMPTS: u32 = 8;

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TownOptions {
    /// Rough side of the town's junction grid, metres (100..=1000; default 300).
    pub size_m: f64,
    /// Force left-hand (`true`) or right-hand (`false`) traffic; `None`: from the seed (half).
    pub left_hand: Option<bool>,
    /// How the junction cues are mapped (default [`CueMapping::Towns`], the datasets' towns).
    pub cues: CueMapping,
}

impl Default for TownOptions {
    fn default() -> TownOptions {
        TownOptions {
            size_m: 300.0,
            left_hand: None,
            cues: CueMapping::Towns,
        }
    }
}

/// How a town maps its junction cues. The paint on the road is the same either way where both
/// draw it; what differs is how the map cuts it into elements and how many poles stand there,
/// which is what the network's map side sees (model/doc/experiments.md, "The towns' maps
/// against Tokyo's").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CueMapping {
    /// One stop line across all incoming lanes of a mouth, a light (and at a median, a second
    /// one) on the near side of a signalled mouth, boundaries beyond a shoulder as one way per
    /// side: the towns of every dataset made before this option existed, kept byte for byte.
    #[default]
    Towns,
    /// The conventions of Autoware's Lanelet2 maps, such as Tokyo's: a stop line per incoming
    /// lane (each with real ends, where the paint runs on across the lanes), a far-side light
    /// and pedestrian lights at both ends of a signalled mouth's crossing, and boundaries split
    /// where the lanes' sections change. Draws more from the seed's generator, so its towns
    /// differ from the same seeds' [`CueMapping::Towns`] beyond the cues.
    Autoware,
}

impl CueMapping {
    /// The name in options, dataset keys and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            CueMapping::Towns => "towns",
            CueMapping::Autoware => "autoware",
        }
    }
}

impl std::str::FromStr for CueMapping {
    type Err = TownError;

    fn from_str(s: &str) -> Result<CueMapping, TownError> {
        match s {
            "towns" => Ok(CueMapping::Towns),
            "autoware" => Ok(CueMapping::Autoware),
            other => Err(TownError::BadOptions {
                field: "cues",
                problem: format!("is {other:?}, expected towns or autoware"),
            }),
        }
    }
}

/// Why a town could not be made or written.
#[derive(Debug, thiserror::Error)]
pub enum TownError {
    /// An option is out of range.
    #[error("town options: {field} {problem}")]
    BadOptions {
        field: &'static str,
        problem: String,
    },
    /// No attempt of this seed gave a valid map.
    #[error("town seed {seed}: no valid map in {attempts} attempts; last: {problem}")]
    Invalid {
        seed: u64,
        attempts: u32,
        problem: String,
    },
    /// The file could not be written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What a town holds (counts of what was written; lengths in metres).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TownSummary {
    pub seed: u64,
    /// Draws taken (1 unless a draw failed its checks; see the module docs).
    pub attempts: u32,
    pub region: String,
    pub left_hand_traffic: bool,
    pub junctions: usize,
    pub roads: usize,
    /// Directed lane length (road and junction lanelets, along their middles), km.
    pub lanes_km: f64,
    pub road_lanelets: usize,
    pub junction_lanelets: usize,
    pub crosswalk_lanelets: usize,
    pub stop_lines: usize,
    pub zebra_crossings: usize,
    pub plain_crossings: usize,
    pub traffic_lights: usize,
    pub traffic_signs: usize,
    /// Dashed divider ways (all with mapped dashes) and their dashes.
    pub dashed_ways: usize,
    pub dashes: usize,
    pub solid_lines: usize,
    pub double_lines: usize,
    pub yellow_lines: usize,
    /// Road-section lane bounds without paint (`virtual`: aprons, worn stretches, missing
    /// dividers); the junction lanelets' virtual bounds are not counted.
    pub virtual_lines: usize,
    pub boundaries: usize,
    pub worn_stretches: usize,
    /// Roads with only solid or no dividers and no cue along them.
    pub plain_roads: usize,
    /// Smallest / largest bend radius of the curved roads, metres (0 if none is curved).
    pub radius_min_m: f64,
    pub radius_max_m: f64,
    pub curved_roads: usize,
    /// Bytes of OSM text.
    pub bytes: usize,
}

/// A generated town: its OSM text and summary.
#[derive(Debug, Clone)]
pub struct Town {
    pub summary: TownSummary,
    osm: String,
}

impl Town {
    /// The Lanelet2 OSM XML text.
    pub fn to_osm_string(&self) -> &str {
        &self.osm
    }

    /// Writes the OSM text to `path`.
    pub fn write(&self, path: &Path) -> Result<(), TownError> {
        std::fs::write(path, self.osm.as_bytes()).map_err(|source| TownError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// The map as `bevloc_map` loads it from this text (`name` names it in errors and becomes
    /// the map's name, as a file stem would).
    pub fn load(&self, name: &str) -> Result<HdMap, bevloc_map::MapError> {
        let file = bevloc_map::osm::parse_osm(&self.osm, Path::new(name))?;
        bevloc_map::build_map(&file, &bevloc_map::LoadOptions::default())
    }
}

/// Generates and writes a town in one step.
pub fn write_town(seed: u64, opts: &TownOptions, path: &Path) -> Result<Town, TownError> {
    let town = generate_town(seed, opts)?;
    town.write(path)?;
    Ok(town)
}

/// Counts gathered while writing.
#[derive(Debug, Clone, Default)]
pub struct Counts {
    pub lane_m: f64,
    pub roads: usize,
    pub road_lanelets: usize,
    pub junction_lanelets: usize,
    pub stop_lines: usize,
    pub zebra_crossings: usize,
    pub plain_crossings: usize,
    pub traffic_lights: usize,
    pub traffic_signs: usize,
    pub mapped_dashed_ways: usize,
    pub dashes: usize,
    pub solid_lines: usize,
    pub double_lines: usize,
    pub yellow_lines: usize,
    pub virtual_lines: usize,
    pub boundaries: usize,
    pub worn_stretches: usize,
    pub plain_roads: usize,
    pub radii_m: Vec<f64>,
}

/// SplitMix64's finaliser: the sub-seed of a retry.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Generates the town of `seed` (see the module docs), checked through the project's loader.
pub fn generate_town(seed: u64, opts: &TownOptions) -> Result<Town, TownError> {
    if !(opts.size_m.is_finite() && (100.0..=1000.0).contains(&opts.size_m)) {
        return Err(TownError::BadOptions {
            field: "size_m",
            problem: format!("is {}, expected 100..=1000 m", opts.size_m),
        });
    }
    let mut last = String::new();
    for attempt in 0..MAX_ATTEMPTS {
        let sub = if attempt == 0 {
            seed
        } else {
            splitmix64(seed ^ u64::from(attempt))
        };
        match attempt_town(seed, sub, opts) {
            Ok((osm, mut summary)) => {
                summary.attempts = attempt + 1;
                return Ok(Town { summary, osm });
            }
            Err(problem) => {
                log::debug!("town seed {seed} attempt {attempt}: {problem}");
                last = problem;
            }
        }
    }
    Err(TownError::Invalid {
        seed,
        attempts: MAX_ATTEMPTS,
        problem: last,
    })
}

/// One draw: the text and summary, or what was wrong with it.
fn attempt_town(seed: u64, sub: u64, opts: &TownOptions) -> Result<(String, TownSummary), String> {
    let mut rng = ChaCha8Rng::seed_from_u64(sub);
    let left_hand = opts.left_hand.unwrap_or_else(|| rng.random_bool(0.5));
    let side: Vec<_> = ANCHORS
        .iter()
        .filter(|a| a.left_hand == left_hand)
        .collect();
    let anchor = *side[rng.random_range(0..side.len())];
    let style = TownStyle::sample(&mut rng);
    let net = layout::layout(&mut rng, &style, opts.size_m)?;

    let mut doc = OsmDoc::new();
    let mut counts = Counts::default();
    let mut lanelets: Vec<LaneletRec> = Vec::new();
    let mut mouths: Vec<Vec<Mouth>> = vec![Vec::new(); net.junctions.len()];
    for road in &net.roads {
        for m in road::emit_road(
            &mut rng,
            &mut doc,
            road,
            left_hand,
            opts.cues,
            anchor.region,
            &mut lanelets,
            &mut counts,
        ) {
            let j = m.junction;
            mouths[j].push(m);
        }
    }
    for m in &mut mouths {
        junction::emit_junction(
            &mut doc,
            m,
            left_hand,
            anchor.region,
            &mut lanelets,
            &mut counts,
        )?;
    }
    let osm = doc
        .to_xml(&anchor, seed)
        .ok_or("a node lies outside the UTM zone's range")?;
    let name = format!("town_{seed}.osm");
    validate::check(&osm, &name, left_hand, &lanelets)?;
    if counts.stop_lines == 0
        || counts.zebra_crossings + counts.plain_crossings == 0
        || counts.traffic_lights + counts.traffic_signs == 0
    {
        return Err("the draw has no stop line, crossing or pole".into());
    }
    let crosswalks = lanelets
        .iter()
        .filter(|l| l.kind == road::LaneletRole::Crosswalk)
        .count();
    let summary = TownSummary {
        seed,
        attempts: 1,
        region: anchor.region.to_string(),
        left_hand_traffic: left_hand,
        junctions: net.junctions.len(),
        roads: counts.roads,
        lanes_km: counts.lane_m / 1000.0,
        road_lanelets: counts.road_lanelets,
        junction_lanelets: counts.junction_lanelets,
        crosswalk_lanelets: crosswalks,
        stop_lines: counts.stop_lines,
        zebra_crossings: counts.zebra_crossings,
        plain_crossings: counts.plain_crossings,
        traffic_lights: counts.traffic_lights,
        traffic_signs: counts.traffic_signs,
        dashed_ways: counts.mapped_dashed_ways,
        dashes: counts.dashes,
        solid_lines: counts.solid_lines,
        double_lines: counts.double_lines,
        yellow_lines: counts.yellow_lines,
        virtual_lines: counts.virtual_lines,
        boundaries: counts.boundaries,
        worn_stretches: counts.worn_stretches,
        plain_roads: counts.plain_roads,
        radius_min_m: counts.radii_m.iter().copied().fold(f64::INFINITY, f64::min),
        radius_max_m: counts.radii_m.iter().copied().fold(0.0, f64::max),
        curved_roads: counts.radii_m.len(),
        bytes: osm.len(),
    };
    let mut summary = summary;
    if summary.curved_roads == 0 {
        summary.radius_min_m = 0.0;
    }
    Ok((osm, summary))
}

/// Result of checking a range of seeds ([`check_seeds`]).
#[derive(Debug, Clone, Serialize)]
pub struct SeedCheck {
    pub seeds: usize,
    pub valid: usize,
    /// Distinct texts (SHA-256) among the valid towns.
    pub distinct: usize,
    pub left_hand: usize,
    pub retried: usize,
    pub lanes_km: f64,
    /// Totals over the valid towns.
    pub roads: usize,
    pub plain_roads: usize,
    pub worn_stretches: usize,
    pub stop_lines: usize,
    pub crossings: usize,
    pub poles: usize,
    pub dashes: usize,
    pub curved_roads: usize,
    /// Smallest and largest bend radius over all towns, metres.
    pub radius_min_m: f64,
    pub radius_max_m: f64,
    pub ms_mean: f64,
    pub ms_max: f64,
    /// `seed: error` of each failure.
    pub failures: Vec<String>,
}

/// Generates every seed of `seeds`, each checked through the loader, and counts how many are
/// valid and how many texts are distinct.
pub fn check_seeds(seeds: std::ops::Range<u64>, opts: &TownOptions) -> SeedCheck {
    use sha2::{Digest, Sha256};
    let mut hashes = std::collections::BTreeSet::new();
    let mut out = SeedCheck {
        seeds: 0,
        valid: 0,
        distinct: 0,
        left_hand: 0,
        retried: 0,
        lanes_km: 0.0,
        roads: 0,
        plain_roads: 0,
        worn_stretches: 0,
        stop_lines: 0,
        crossings: 0,
        poles: 0,
        dashes: 0,
        curved_roads: 0,
        radius_min_m: f64::INFINITY,
        radius_max_m: 0.0,
        ms_mean: 0.0,
        ms_max: 0.0,
        failures: Vec::new(),
    };
    let mut total_ms = 0.0;
    for seed in seeds {
        out.seeds += 1;
        let t0 = Instant::now();
        let r = generate_town(seed, opts);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        total_ms += ms;
        out.ms_max = out.ms_max.max(ms);
        match r {
            Ok(town) => {
                out.valid += 1;
                out.left_hand += usize::from(town.summary.left_hand_traffic);
                out.retried += usize::from(town.summary.attempts > 1);
                let s = &town.summary;
                out.lanes_km += s.lanes_km;
                out.roads += s.roads;
                out.plain_roads += s.plain_roads;
                out.worn_stretches += s.worn_stretches;
                out.stop_lines += s.stop_lines;
                out.crossings += s.zebra_crossings + s.plain_crossings;
                out.poles += s.traffic_lights + s.traffic_signs;
                out.dashes += s.dashes;
                if s.curved_roads > 0 {
                    out.curved_roads += s.curved_roads;
                    out.radius_min_m = out.radius_min_m.min(s.radius_min_m);
                    out.radius_max_m = out.radius_max_m.max(s.radius_max_m);
                }
                hashes.insert(<[u8; 32]>::from(Sha256::digest(town.osm.as_bytes())));
            }
            Err(e) => out.failures.push(e.to_string()),
        }
    }
    out.distinct = hashes.len();
    if out.curved_roads == 0 {
        out.radius_min_m = 0.0;
    }
    if out.seeds > 0 {
        out.ms_mean = total_ms / out.seeds as f64;
    }
    out
}

impl TownError {
    /// The kind of failure: options out of range are input; a seed for which no draw gives a
    /// valid map is the generator's defect (internal); a file that cannot be written is the
    /// system's.
    pub fn kind(&self) -> bevloc_core::ErrorKind {
        match self {
            TownError::BadOptions { .. } => bevloc_core::ErrorKind::Input,
            TownError::Invalid { .. } => bevloc_core::ErrorKind::Internal,
            TownError::Io { .. } => bevloc_core::ErrorKind::System,
        }
    }
}
