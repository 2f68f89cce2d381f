//! Bit-exact parity of the Rust warp tables with the Python reference `warp_tables_numpy`,
//! and of the IPM tables with `bevloc_model.ipm.ipm_tables_numpy` (`ipm_rigs`).
//!
//! `tests/data/warp_golden.json` is written by `model/scripts/write_warp_golden.py`: for each
//! rig it holds the exact `vehicle_from_camera` rows (tx, ty, tz, qx, qy, qz, qw), the SHA-256
//! of each table's little-endian C-order bytes and sampled entries.

use std::path::Path;

use bevloc_calib::{
    Camera, Distortion, Intrinsics, IpmSpec, Rig, WarpSpec, WarpTables, ipm_tables, warp_tables,
    warp_tables_from_poses,
};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;
use sha2::{Digest, Sha256};

fn golden() -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/warp_golden.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn sha256_hex(bytes: impl IntoIterator<Item = u8>) -> String {
    let mut h = Sha256::new();
    h.update(bytes.into_iter().collect::<Vec<u8>>());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn poses(rig: &Value) -> Vec<Isometry3<f64>> {
    rig["vehicle_from_camera"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| {
            let v: Vec<f64> = row
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            // Taken as stored: Python does not renormalize either.
            let q = Quaternion::new(v[6], v[3], v[4], v[5]);
            Isometry3::from_parts(
                Translation3::new(v[0], v[1], v[2]),
                UnitQuaternion::new_unchecked(q),
            )
        })
        .collect()
}

fn assert_matches(t: &WarpTables, rig: &Value) {
    let name = rig["name"].as_str().unwrap();
    let shape: Vec<usize> = rig["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect();
    assert_eq!(t.shape().to_vec(), shape, "{name}: shape");
    for (k, sample) in rig["samples"].as_array().unwrap().iter().enumerate() {
        let s = sample.as_array().unwrap();
        let (cam, corner, cell) = (
            s[0].as_u64().unwrap() as usize,
            s[1].as_u64().unwrap() as usize,
            s[2].as_u64().unwrap() as usize,
        );
        let o = t.offset(cam, corner, cell);
        assert_eq!(
            t.index[o],
            s[3].as_i64().unwrap(),
            "{name}: sample {k} index"
        );
        assert_eq!(
            f64::from(t.weight[o]).to_bits(),
            s[4].as_f64().unwrap().to_bits(),
            "{name}: sample {k} weight"
        );
    }
    for c in rig["coverage_samples"].as_array().unwrap() {
        let c = c.as_array().unwrap();
        let n = c[0].as_u64().unwrap() as usize;
        assert_eq!(
            f64::from(t.coverage[n]),
            c[1].as_f64().unwrap(),
            "{name}: coverage {n}"
        );
    }
    let inside = (0..t.n_cams)
        .flat_map(|k| (0..t.n_cells).map(move |n| (k, n)))
        .filter(|&(k, n)| (0..4).any(|q| t.weight[t.offset(k, q, n)] > 0.0))
        .count();
    assert_eq!(
        inside as u64,
        rig["inside_count"].as_u64().unwrap(),
        "{name}: covered (camera, cell) pairs"
    );
    let h = &rig["sha256"];
    assert_eq!(
        sha256_hex(t.index.iter().flat_map(|v| v.to_le_bytes())),
        h["index"].as_str().unwrap(),
        "{name}: index hash"
    );
    assert_eq!(
        sha256_hex(t.weight.iter().flat_map(|v| v.to_le_bytes())),
        h["weight"].as_str().unwrap(),
        "{name}: weight hash"
    );
    assert_eq!(
        sha256_hex(t.coverage.iter().flat_map(|v| v.to_le_bytes())),
        h["coverage"].as_str().unwrap(),
        "{name}: coverage hash"
    );
}

#[test]
fn golden_spec_is_the_edge_spec() {
    let g = golden();
    let (b, t) = (&g["spec"]["bev"], &g["spec"]["topview"]);
    let f = |v: &Value| v.as_f64().unwrap();
    let spec = WarpSpec {
        bev_x_min: f(&b["x_min"]),
        bev_x_max: f(&b["x_max"]),
        bev_y_min: f(&b["y_min"]),
        bev_y_max: f(&b["y_max"]),
        bev_cell_m: f(&b["cell_m"]),
        topview_depth_m: f(&t["depth_m"]),
        topview_half_width_m: f(&t["half_width_m"]),
        topview_cell_m: f(&t["cell_m"]),
        topview_wedge_slope: f(&t["wedge_slope"]),
    };
    assert_eq!(spec, WarpSpec::EDGE);
}

#[test]
fn tables_match_python_bit_for_bit() {
    let g = golden();
    let rigs = g["rigs"].as_array().unwrap();
    assert_eq!(rigs.len(), 2);
    for rig in rigs {
        let p = poses(rig);
        let named: Vec<(&str, Isometry3<f64>)> = p.iter().map(|x| ("golden", *x)).collect();
        let t = warp_tables_from_poses(&named, &WarpSpec::EDGE).unwrap();
        assert_matches(&t, rig);
    }
}

#[test]
fn loaded_default_rig_gives_the_golden_tables() {
    // The runtime path: Rig::load, then warp_tables on its cameras.
    let g = golden();
    let rig = Rig::load(bevloc_calib::default_rig_path()).unwrap();
    let t = warp_tables(&rig, &WarpSpec::EDGE).unwrap();
    assert_matches(&t, &g["rigs"][0]);
}

fn ipm_spec(g: &Value) -> IpmSpec {
    let u = |k: &str| g["ipm"][k].as_u64().unwrap();
    IpmSpec {
        grid: WarpSpec::EDGE,
        feat_rows: u("feat_rows") as usize,
        feat_cols: u("feat_cols") as usize,
        stride: u("stride") as u32,
    }
}

/// The golden rig's cameras as the model sees them: its poses and model-input intrinsics.
fn model_cameras(rig: &Value) -> Vec<Camera> {
    poses(rig)
        .into_iter()
        .zip(rig["intrinsics"].as_array().unwrap())
        .map(|(pose, k)| {
            let k: Vec<f64> = k
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            Camera {
                name: "golden".into(),
                width: 320,
                height: 128,
                intrinsics: Intrinsics {
                    fx: k[0],
                    fy: k[1],
                    cx: k[2],
                    cy: k[3],
                },
                distortion: Distortion::None,
                vehicle_from_camera: pose,
            }
        })
        .collect()
}

#[test]
fn ipm_tables_match_python_bit_for_bit() {
    let g = golden();
    let rigs = g["ipm_rigs"].as_array().unwrap();
    assert_eq!(rigs.len(), 2);
    for rig in rigs {
        let t = ipm_tables(&model_cameras(rig), &ipm_spec(&g)).unwrap();
        assert_matches(&t, rig);
    }
}

#[test]
fn the_loaded_rig_cropped_and_resized_gives_the_golden_ipm_tables() {
    // The runtime path: Rig::load, the edge crop (rows 260..900 of 1600 x 900, to 320 x 128),
    // then the IPM on those cameras: the intrinsics the crop gives are the training's.
    let g = golden();
    let rig = Rig::load(bevloc_calib::default_rig_path()).unwrap();
    let cams: Vec<Camera> = rig
        .cameras
        .iter()
        .map(|c| c.cropped_resized(0, 260, 1600, 640, 320, 128))
        .collect();
    let t = ipm_tables(&cams, &ipm_spec(&g)).unwrap();
    assert_matches(&t, &g["ipm_rigs"][0]);
}
