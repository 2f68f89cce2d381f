//! Command-line arguments of `bevloc`.

use std::path::PathBuf;

use bevloc_sim::Split;
use clap::{Args, Parser, Subcommand};

/// bevloc: visual semantic localisation on the edge (host tools).
///
/// Exit codes: 0 success; 1 failure while working (an output that cannot be written, a render
/// or query failure); 2 usage error or bad input (bad arguments, unreadable or malformed map or
/// rig file, a pose that is not finite or lies off the map). Logging goes to stderr; set
/// RUST_LOG (error, warn, info, debug, trace) to change how much.
#[derive(Debug, Parser)]
#[command(name = "bevloc", version, about, long_about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print one JSON object of statistics about a Lanelet2 map: element count and total length
    /// per class (boundary, divider, stop_line, crossing, pole) and the extent.
    Map(MapArgs),
    /// Render each camera of a rig at one pose (one PNG per camera, named by camera) and a
    /// top-down PNG of the map elements around the pose (topdown.png: 60 m x 30 m at 0.1 m per
    /// pixel, forward up; boundary red, divider white, stop line yellow, crossing green, pole
    /// violet, vehicle cyan).
    Render(RenderArgs),
    /// Write a training dataset: safetensors shards plus index.json (see model/README.md).
    Dataset(DatasetArgs),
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

/// `bevloc map`.
#[derive(Debug, Args)]
pub struct MapArgs {
    #[command(flatten)]
    pub map: MapArg,
}

/// `bevloc render`.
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

/// `bevloc dataset`.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    #[command(flatten)]
    pub map: MapArg,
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
    /// Perturbed initial poses per true pose (K).
    #[arg(long, default_value_t = 1)]
    pub perturbations: usize,
    /// Render native-resolution images and run the runtime's resizer on them (slower) instead
    /// of rendering directly at the model-input camera.
    #[arg(long)]
    pub native: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}
