//! `bevloc-host warp --rig R --out FILE.safetensors`: a rig's camera-to-BEV warp tables (the
//! View Fusion's bilinear taps) on a model's grids, as the runtime computes them at start
//! (top-view taps for a `linear` bundle, feature-map taps for an `ipm` one).
//! For checking a recalibrated rig's coverage, and for the parity check against the Python
//! reference on random extrinsics (`model/scripts/check_warp_random.py`).

use anyhow::Context;
use bevloc_board::inputs::{BadInput, load_rig};
use bevloc_board::session::tree_path;
use bevloc_infer::{MANIFEST_FILE, parse_manifest};
use bevloc_runtime::view_tables;
use safetensors::{Dtype, tensor::TensorView};

use crate::cli::{DEFAULT_MODEL, WarpArgs};

/// Writes `index` (i64 [C, 4, N]), `weight` (f32 [C, 4, N]) and `coverage` (f32 [N]),
/// little-endian, and prints one JSON line: the shape and the cells each camera covers.
pub fn run(args: &WarpArgs) -> anyhow::Result<()> {
    let (rig, rig_path) = load_rig(args.rig.rig.as_deref())?;
    let model = args
        .model
        .clone()
        .unwrap_or_else(|| tree_path(DEFAULT_MODEL));
    let manifest_path = model.join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&manifest_path)
        .map_err(|e| BadInput(format!("{}: cannot read: {e}", manifest_path.display())))?;
    let manifest = parse_manifest(&text, &manifest_path)?;
    let t = view_tables(&rig, &manifest)
        .with_context(|| format!("{}: no warp tables", rig_path.display()))?;
    let [c, corners, n] = t.shape();
    let index: Vec<u8> = t.index.iter().flat_map(|v| v.to_le_bytes()).collect();
    let weight: Vec<u8> = t.weight.iter().flat_map(|v| v.to_le_bytes()).collect();
    let coverage: Vec<u8> = t.coverage.iter().flat_map(|v| v.to_le_bytes()).collect();
    let views = [
        (
            "index",
            TensorView::new(Dtype::I64, vec![c, corners, n], &index)?,
        ),
        (
            "weight",
            TensorView::new(Dtype::F32, vec![c, corners, n], &weight)?,
        ),
        ("coverage", TensorView::new(Dtype::F32, vec![n], &coverage)?),
    ];
    safetensors::serialize_to_file(views, None, &args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let covered: Vec<usize> = (0..c)
        .map(|k| {
            (0..n)
                .filter(|&cell| (0..corners).any(|q| t.weight[t.offset(k, q, cell)] > 0.0))
                .count()
        })
        .collect();
    let cameras: Vec<&str> = rig.cameras.iter().map(|cam| cam.name.as_str()).collect();
    println!(
        "{}",
        serde_json::json!({
            "rig": rig_path.display().to_string(),
            "model": model.display().to_string(),
            "shape": [c, corners, n],
            "cameras": cameras,
            "cells_covered": covered,
            "out": args.out.display().to_string(),
        })
    );
    Ok(())
}
