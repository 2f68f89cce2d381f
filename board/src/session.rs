//! Loading what a localizer needs (map, rig, model bundle) with errors that name the input.

use std::path::{Path, PathBuf};

use anyhow::Context;
use bevloc_calib::Rig;
use bevloc_capture::StreamSpec;
use bevloc_infer::Bundle;
use bevloc_map::{CompiledMap, HdMap};
use bevloc_runtime::{Localizer, LocalizerOptions};

use crate::inputs::BadInput;

/// A source-tree path (relative to the workspace root) if it exists from the current folder
/// or from the binary's workspace.
pub fn tree_path(rel: &str) -> PathBuf {
    let here = PathBuf::from(rel);
    if here.exists() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

/// Opens a model bundle; a bad bundle is bad input (`BundleError::kind`, exit 2).
pub fn open_bundle(dir: &Path) -> anyhow::Result<Bundle> {
    Ok(Bundle::open(dir)?)
}

/// Builds a localizer on a Lanelet2 map (compiled here); a rig, stream or model mismatch is
/// bad input.
pub fn localizer(
    bundle: &Bundle,
    rig: &Rig,
    map: &HdMap,
    streams: &[StreamSpec],
    threads: usize,
) -> anyhow::Result<Localizer> {
    let compiled = CompiledMap::from_map(map).context("cannot compile the map")?;
    localizer_compiled(bundle, rig, compiled, streams, threads)
}

/// Builds a localizer on a compiled map (see [`localizer`]).
pub fn localizer_compiled(
    bundle: &Bundle,
    rig: &Rig,
    map: CompiledMap,
    streams: &[StreamSpec],
    threads: usize,
) -> anyhow::Result<Localizer> {
    if !(1..=2).contains(&threads) {
        return Err(BadInput(format!("--threads must be 1 or 2, got {threads}")).into());
    }
    Localizer::with_compiled_map(
        bundle,
        rig,
        map,
        streams,
        LocalizerOptions {
            threads,
            ..LocalizerOptions::default()
        },
    )
    .context("cannot set up the localizer")
}

/// The value at quantile `q` (0..=1) of `v` (sorted copy, nearest rank).
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let i = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
    s[i]
}

/// Errors (longitudinal m, lateral m, yaw rad) split per axis, yaw in degrees.
pub fn axes(errs: &[[f64; 3]]) -> [Vec<f64>; 3] {
    [0, 1, 2].map(|k| {
        errs.iter()
            .map(|e| if k == 2 { e[k].to_degrees() } else { e[k] })
            .collect()
    })
}

/// Mean absolute value.
pub fn mae(v: &[f64]) -> f64 {
    v.iter().map(|x| x.abs()).sum::<f64>() / v.len().max(1) as f64
}
