//! The arguments of the subcommands both binaries have (`run`, `profile`), and the source
//! tree's defaults.

use std::path::PathBuf;

use clap::Args;

/// The model bundle folders shipped in the source tree.
pub const SHIPPED_MODELS: [&str; 2] = ["model/artifacts/edge/f32", "model/artifacts/edge/int8-qop"];
pub const DEFAULT_MODEL: &str = SHIPPED_MODELS[0];
/// The bundled map the demo drives on.
pub const DEFAULT_MAP: &str = "runtime/map/maps/tokyo_tier4/lanelet2_map.osm";

/// `bevloc run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Board profile (TOML); see board/profiles/.
    #[arg(long, value_name = "PROFILE")]
    pub config: PathBuf,
    /// Only check the profile (its values and that its files exist), then exit.
    #[arg(long)]
    pub check: bool,
}

/// `bevloc profile`.
#[derive(Debug, Args)]
pub struct ProfileArgs {
    /// Model bundle folder; default: the shipped f32.
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// One row per node (its ONNX name) instead of per operator kind.
    #[arg(long)]
    pub nodes: bool,
    /// Profiled runs per graph (after 3 warm-up runs).
    #[arg(long, default_value_t = 10)]
    pub runs: usize,
    /// Rows listed per graph (the rest are summed on one line).
    #[arg(long, default_value_t = 12)]
    pub top: usize,
    /// Run the whole decoder in tract, its correlation included, instead of the correlation
    /// in Rust (the A/B of bevloc_infer::correlation; bundles without the pattern always do).
    #[arg(long)]
    pub tract_decoder: bool,
}
