//! `bevloc-host map`: one JSON object of map statistics on stdout.

use crate::cli::MapArgs;
use bevloc_board::inputs::load_map;

/// Loads the map and prints `bevloc_map::map_stats` as one line of JSON.
pub fn run(args: &MapArgs) -> anyhow::Result<()> {
    let map = load_map(&args.map.map)?;
    let stats = bevloc_map::map_stats(&map);
    println!("{}", serde_json::to_string(&stats)?);
    Ok(())
}
