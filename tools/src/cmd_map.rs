//! `bevloc-host map`: one JSON object of map statistics on stdout; with `--compile`, also the
//! compiled map file the ECU loads.

use anyhow::Context;
use bevloc_board::inputs::{BadInput, load_map};
use bevloc_map::{BLOB_EXTENSION, CompiledMap};

use crate::cli::MapArgs;

/// Loads the map and prints `bevloc_map::map_stats` as one line of JSON; writes the compiled
/// map when asked, and reads it back to check it before saying so.
pub fn run(args: &MapArgs) -> anyhow::Result<()> {
    if let Some(out) = &args.compile
        && out.extension().is_none_or(|e| e != BLOB_EXTENSION)
    {
        return Err(BadInput(format!(
            "--compile {}: the file must end in .{BLOB_EXTENSION} (the ECU tells a compiled map from a Lanelet2 one by it)",
            out.display()
        ))
        .into());
    }
    let map = load_map(&args.map.map)?;
    if let Some(out) = &args.compile {
        let compiled = CompiledMap::from_map(&map).context("cannot compile the map")?;
        compiled
            .save(out)
            .with_context(|| format!("cannot write {}", out.display()))?;
        let back = CompiledMap::load(out)?;
        anyhow::ensure!(
            back == compiled,
            "{}: does not read back as written",
            out.display()
        );
        log::info!(
            "compiled {} elements into {} ({} bytes)",
            compiled.elements().len(),
            out.display(),
            std::fs::metadata(out).map(|m| m.len()).unwrap_or(0)
        );
    }
    let stats = bevloc_map::map_stats(&map);
    println!("{}", serde_json::to_string(&stats)?);
    Ok(())
}
