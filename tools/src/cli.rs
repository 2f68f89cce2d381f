//! Command-line arguments of `bevloc-host`.

use std::path::PathBuf;

pub use bevloc_board::args::{DEFAULT_MAP, DEFAULT_MODEL, ProfileArgs, RunArgs, SHIPPED_MODELS};
use bevloc_sim::Split;
use bevloc_sim::places::TownSplit;
use bevloc_sim::town::{CueMapping, TownError};
use clap::{Args, Parser, Subcommand};

/// bevloc-host: the host-side tools of bevloc (demo, evaluation, rendering, datasets, towns,
/// the oracle) and `run` with the simulated source. The ECU binary is `bevloc`.
///
/// Exit codes: 0 success; 1 failure while working (an output that cannot be written, a render
/// or query failure); 2 usage error or bad input (bad arguments, unreadable or malformed map or
/// rig file, a pose that is not finite or lies off the map). Logging goes to stderr; set
/// RUST_LOG (error, warn, info, debug, trace) to change how much.
#[derive(Debug, Parser)]
#[command(name = "bevloc-host", version, about, long_about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print one JSON object of statistics about a Lanelet2 map: element count and total length
    /// per class (boundary, divider, stop_line, crossing, pole) and the extent. With
    /// `--compile FILE.bevmap`, also write the compiled map the ECU loads instead of the XML.
    Map(MapArgs),
    /// Render each camera of a rig at one pose (one PNG per camera, named by camera) and a
    /// top-down PNG of the map elements around the pose (topdown.png: 60 m x 30 m at 0.1 m per
    /// pixel, forward up; boundary red, divider white, stop line yellow, crossing green, pole
    /// violet, vehicle cyan).
    Render(RenderArgs),
    /// Write a training dataset: safetensors shards plus index.json (see model/README.md).
    Dataset(DatasetArgs),
    /// The main job: drive a simulated route on the bundled map, rig and model; print the
    /// refined pose, its error and the latency per frame, a summary table, and overlay PNGs of
    /// the map at the initial and at the refined pose.
    Demo(DemoArgs),
    /// Accuracy and latency on simulated frames at random poses, for one or more model
    /// bundles on the same frames: a markdown table, JSON and an error-CDF PNG.
    Eval(EvalArgs),
    /// The live loop from a board profile (TOML), as `bevloc run` on the ECU, and with the
    /// simulated source (`source.kind = "sim"`, the dev profile) as well.
    Run(RunArgs),
    /// Record a profile's simulated source as a replay folder (replay.json and one file per
    /// frame) with its initial poses and truth, for `bevloc run` with `source.kind = "replay"`.
    Record(RecordArgs),
    /// Where a model bundle spends its time: tract's time per operator for the trunk (one
    /// camera) and the head, on the bundle's golden sample, as a markdown table per graph.
    Profile(ProfileArgs),
    /// Write a rig's camera-to-BEV warp tables on a model's grids (safetensors: index i64
    /// [C, 4, N], weight f32 [C, 4, N], coverage f32 [N]) and print the cells each camera
    /// covers, as one JSON line.
    Warp(WarpArgs),
    /// Write a procedural town as a Lanelet2 map (.osm) and print its summary, or check a
    /// range of seeds (each generated and loaded back; all must be valid and distinct).
    Town(TownArgs),
    /// The ceiling the data allows: slide the renderer's ground truth of what the cameras
    /// resolve against the map over the initial-pose deviation, and report how often every
    /// best match is within 0.1 m / 0.25 m / 0.3 deg of the truth, with the split's size and
    /// the share of poses with each longitudinal cue in view.
    Oracle(OracleArgs),
}

/// `bevloc-host demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Lanelet2 map (.osm); default: the bundled Tokyo map.
    #[arg(long, value_name = "PATH")]
    pub map: Option<PathBuf>,
    #[command(flatten)]
    pub rig: RigArg,
    /// Model bundle folder (manifest.json, trunk.onnx, head.onnx); default: the shipped f32.
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// Frames on the route (1 m apart). The default shows the refinement in well under a
    /// minute after the build; 100 or more give steadier figures.
    #[arg(long, default_value_t = 20)]
    pub frames: usize,
    /// Seed of the route, the initial-pose errors and the looks (default 1: a route that stays
    /// where the Tokyo map has elements; seed 0's leaves them for 37 of 100 frames).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// 1 or 2 cores.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Output folder for the overlays and summary.json.
    #[arg(long, value_name = "DIR", default_value = "out/demo")]
    pub out: PathBuf,
    /// Write an overlay every N frames (0: none).
    #[arg(long, default_value_t = 10)]
    pub overlay_every: usize,
}

/// `bevloc-host eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub map: MapArg,
    #[command(flatten)]
    pub rig: RigArg,
    /// Model bundle folder; repeat to compare on the same frames. Default: both shipped
    /// bundles (f32 and int8-qop).
    #[arg(long, value_name = "DIR")]
    pub model: Vec<PathBuf>,
    /// Frame sets (random poses on the map's lanelets).
    #[arg(long, default_value_t = 200)]
    pub frames: usize,
    /// Seed of the poses, initial-pose errors and looks.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// 1 or 2 cores.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// JSON output file (the CDF PNG goes next to it).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// `bevloc-host record`.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Board profile (TOML) with `source.kind = "sim"`: its map, rig, route and rate.
    #[arg(long, value_name = "PROFILE")]
    pub config: PathBuf,
    /// Output folder (created; must be empty or missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// The map file argument shared by every subcommand.
#[derive(Debug, Args)]
pub struct MapArg {
    /// Lanelet2 map (.osm).
    #[arg(long, value_name = "PATH")]
    pub map: PathBuf,
}

/// The rig argument: defaults to the repository's nuScenes-like rig when that file exists.
#[derive(Debug, Args)]
pub struct RigArg {
    /// Camera rig file (native JSON, nuScenes calibrated_sensor JSON or ROS YAML). Defaults to
    /// calib/rigs/nuscenes_like.json of the source tree, if present.
    #[arg(long, value_name = "PATH")]
    pub rig: Option<PathBuf>,
}

/// `bevloc-host warp`.
#[derive(Debug, Args)]
pub struct WarpArgs {
    #[command(flatten)]
    pub rig: RigArg,
    /// Model bundle whose manifest gives the BEV and top-view grids; default: the shipped f32.
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// Output file (safetensors).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// `bevloc-host map`.
#[derive(Debug, Args)]
pub struct MapArgs {
    #[command(flatten)]
    pub map: MapArg,
    /// Also compile the map and write it to FILE (ending .bevmap): the form the ECU loads
    /// without parsing XML (docs/formats/compiled-map.md).
    #[arg(long, value_name = "FILE")]
    pub compile: Option<PathBuf>,
}

/// `bevloc-host render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    #[command(flatten)]
    pub map: MapArg,
    #[command(flatten)]
    pub rig: RigArg,
    /// Vehicle pose in the map frame: X,Y,YAW (metres, metres, degrees counter-clockwise from
    /// east), or `auto` for a pose on a lanelet picked from --seed.
    #[arg(long, value_name = "X,Y,YAW|auto", allow_hyphen_values = true)]
    pub pose: String,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Seed of the look (light, wear, occluders) and of `--pose auto`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Render the model-input cameras (cropped and resized) instead of the native ones.
    #[arg(long)]
    pub model_res: bool,
}

/// `bevloc-host dataset`.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// Lanelet2 map (.osm); repeatable. With several maps or with --towns, each place gives
    /// a block of --per-place samples in turn.
    #[arg(long, value_name = "PATH", required_unless_present = "towns")]
    pub map: Vec<PathBuf>,
    /// Procedural towns of this split (train: seeds 0.., val: seeds 2^40..), after the maps.
    #[arg(long, value_enum)]
    pub towns: Option<TownSet>,
    /// Towns with --towns.
    #[arg(long, default_value_t = 100)]
    pub places: u64,
    /// How the towns map their junction cues (towns: the datasets' towns so far; autoware: a
    /// stop line per lane, far-side and pedestrian lights, boundaries cut per section, as
    /// Tokyo's map does). A non-default mapping names itself in the index's place keys.
    #[arg(long, default_value = "towns", value_parser = parse_cues)]
    pub town_cues: CueMapping,
    /// Samples per place with several places (default: --count / places, rounded up, so every
    /// place is used once).
    #[arg(long)]
    pub per_place: Option<u64>,
    #[command(flatten)]
    pub rig: RigArg,
    /// Number of samples (true poses).
    #[arg(long)]
    pub count: u64,
    /// Base seed; sample i depends only on (seed, i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (created if missing; complete shards already there are kept).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Lanelets to draw true poses from (a fixed 85/15 hash split of lanelet ids).
    #[arg(long, default_value_t = Split::All)]
    pub split: Split,
    /// Samples per shard file.
    #[arg(long, default_value_t = 256)]
    pub shard_size: usize,
    /// Stored reference perturbations per true pose (K): the map encoded in Rust at K fixed
    /// initial poses, for fixed-delta validation and the loader's golden check. 0 for training
    /// sets (the loader draws a fresh deviation per use from the stored margin map).
    #[arg(long, default_value_t = 0)]
    pub perturbations: usize,
    /// Render native-resolution images and run the runtime's resizer on them (slower) instead
    /// of rendering directly at the model-input camera.
    #[arg(long)]
    pub native: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// `bevloc-host town`.
#[derive(Debug, Args)]
pub struct TownArgs {
    /// Seed of the town.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output .osm file (required unless --check-seeds).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Print the summary as one line of JSON (default: one line of text).
    #[arg(long)]
    pub json: bool,
    /// Check the seeds A..B (B excluded): generate each, load it through the map loader, and
    /// require every one valid and all texts distinct.
    #[arg(long, value_name = "A..B")]
    pub check_seeds: Option<String>,
    /// Rough side of the junction grid, metres (100..=1000).
    #[arg(long, default_value_t = 300.0)]
    pub size: f64,
    /// How the town maps its junction cues (see `dataset --town-cues`).
    #[arg(long, default_value = "towns", value_parser = parse_cues)]
    pub cues: CueMapping,
}

/// `--cues` / `--town-cues`: the names `CueMapping` parses (towns, autoware), its error naming
/// them otherwise (a usage error, exit 2).
fn parse_cues(s: &str) -> Result<CueMapping, TownError> {
    s.parse()
}

/// A split of the procedural towns (`--towns`): train seeds 0.., val seeds 2^40.. .
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TownSet {
    Train,
    Val,
}

/// `bevloc-host oracle`.
#[derive(Debug, Args)]
pub struct OracleArgs {
    /// Lanelet2 map (.osm) to survey; repeatable.
    #[arg(long, value_name = "PATH")]
    pub map: Vec<PathBuf>,
    /// Survey procedural towns of this split (train: seeds 0.., val: seeds 2^40..).
    #[arg(long, value_enum)]
    pub towns: Option<TownSet>,
    /// Towns to survey with --towns.
    #[arg(long, default_value_t = 20)]
    pub places: usize,
    /// Poses per map or town (uniform per metre of lane).
    #[arg(long, default_value_t = 50)]
    pub poses: usize,
    /// Seed of the poses (map i uses seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub rig: RigArg,
    /// Name of the split in the report (default: the towns' split or the maps' names).
    #[arg(long)]
    pub name: Option<String>,
    /// Also write the report to this JSON file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

impl From<TownSet> for TownSplit {
    fn from(t: TownSet) -> TownSplit {
        match t {
            TownSet::Train => TownSplit::Train,
            TownSet::Val => TownSplit::Val,
        }
    }
}

impl TownSet {
    pub fn key(self) -> &'static str {
        TownSplit::from(self).key()
    }
}
