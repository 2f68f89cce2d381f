//! A bundle that does not match its manifest is refused before the first frame, with an error
//! that names the file and the field.

mod common;

use std::path::Path;

use bevloc_infer::{Bundle, BundleError};
use common::shipped;

/// A copy of the shipped f32 bundle (manifest and graphs) in a temporary folder.
fn copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for f in ["manifest.json", "trunk.onnx", "view.onnx", "head.onnx"] {
        std::fs::copy(shipped().join(f), dir.path().join(f)).unwrap();
    }
    dir
}

fn edit_manifest(dir: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = dir.join("manifest.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
}

#[test]
fn a_changed_graph_file_is_named_with_the_hash_field() {
    let dir = copy();
    let p = dir.path().join("trunk.onnx");
    let mut bytes = std::fs::read(&p).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0x55;
    std::fs::write(&p, bytes).unwrap();
    let err = Bundle::open(dir.path()).unwrap_err();
    assert!(matches!(err, BundleError::Mismatch { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("trunk.onnx") && msg.contains("files.trunk.sha256"),
        "{msg}"
    );
}

#[test]
fn a_truncated_graph_file_is_named_with_the_size_field() {
    let dir = copy();
    let p = dir.path().join("head.onnx");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 10]).unwrap();
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    assert!(
        msg.contains("head.onnx") && msg.contains("files.head.bytes"),
        "{msg}"
    );
}

#[test]
fn a_missing_graph_file_names_its_path() {
    let dir = copy();
    std::fs::remove_file(dir.path().join("head.onnx")).unwrap();
    let err = Bundle::open(dir.path()).unwrap_err();
    assert!(matches!(err, BundleError::Io { .. }), "{err}");
    assert!(err.to_string().contains("head.onnx"), "{err}");
}

#[test]
fn manifest_fields_the_graphs_contradict_are_named() {
    // A shape the graph does not have.
    let dir = copy();
    edit_manifest(dir.path(), |v| {
        v["files"]["trunk"]["inputs"][0]["shape"] = serde_json::json!([1, 64, 320, 3]);
        v["normalization"]["image_hw"] = serde_json::json!([64, 320]);
    });
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    assert!(msg.contains("files.trunk.inputs"), "{msg}");
    // An input name the graph does not have.
    let dir = copy();
    edit_manifest(dir.path(), |v| {
        v["files"]["head"]["inputs"][1]["name"] = "map_tensor".into()
    });
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    assert!(msg.contains("files.head.inputs"), "{msg}");
    // Another format, and a missing field.
    let dir = copy();
    edit_manifest(dir.path(), |v| v["format"] = "something-else".into());
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    assert!(msg.contains("`format`"), "{msg}");
    let dir = copy();
    edit_manifest(dir.path(), |v| {
        v.as_object_mut().unwrap().remove("bev_grid");
    });
    let err = Bundle::open(dir.path()).unwrap_err();
    assert!(
        matches!(err, BundleError::ManifestSyntax { .. }) && err.to_string().contains("bev_grid"),
        "{err}"
    );
}

#[test]
fn a_version_1_bundle_is_refused_by_name() {
    let dir = copy();
    edit_manifest(dir.path(), |v| v["version"] = 1.into());
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    assert!(
        msg.contains("`version`") && msg.contains("reads version 2"),
        "{msg}"
    );
}

#[test]
fn a_view_graph_with_the_wrong_top_view_shape_is_named() {
    let dir = copy();
    let mut ipm = false;
    edit_manifest(dir.path(), |v| {
        ipm = v["warp"]["view"] == "ipm";
        v["warp"]["topview_rows"] = 32.into();
    });
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    // With the IPM view the top views are the feature maps: the grid itself is named.
    let field = if ipm {
        "warp.topview_rows"
    } else {
        "files.view.outputs"
    };
    assert!(msg.contains(field), "{msg}");
}

#[test]
fn a_head_split_at_a_tensor_the_graph_lacks_is_named() {
    let dir = copy();
    edit_manifest(dir.path(), |v| {
        v["head_split"]["bev_outputs"][0] = "/no/such/tensor".into();
        v["head_split"]["decoder_inputs"][0] = "/no/such/tensor".into();
    });
    let err = Bundle::open(dir.path()).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(err, BundleError::ManifestField { .. })
            && msg.contains("head_split.bev_outputs")
            && msg.contains("/no/such/tensor"),
        "{msg}"
    );
    let dir = copy();
    edit_manifest(dir.path(), |v| {
        v["head_split"]["decoder_inputs"][0] = "bev".into()
    });
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    assert!(msg.contains("head_split.decoder_inputs"), "{msg}");
    let dir = copy();
    edit_manifest(dir.path(), |v| {
        v.as_object_mut().unwrap().remove("head_split");
    });
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    assert!(msg.contains("head_split"), "{msg}");
}

#[test]
fn head_outputs_other_than_delta_then_sigma_are_named() {
    // The manifest may declare a sigma, but the graph must then have it too: a head whose
    // sigma is renamed away, with a manifest (hash and size updated) that still declares it.
    let dir = common::edited_bundle(|_| {}, true);
    let err = Bundle::open(dir.path()).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(err, BundleError::GraphInterface { .. })
            && msg.contains("files.head.outputs")
            && msg.contains("sigma"),
        "{msg}"
    );
    // A sigma without the delta, or another second output, is refused by the manifest check.
    for outputs in [
        serde_json::json!([{"name": "sigma", "dtype": "float32", "shape": [1, 3]}]),
        serde_json::json!([{"name": "delta", "dtype": "float32", "shape": [1, 3]},
                           {"name": "other", "dtype": "float32", "shape": [1, 3]}]),
    ] {
        let dir = copy();
        edit_manifest(dir.path(), |v| {
            v["files"]["head"]["outputs"] = outputs.clone()
        });
        let err = Bundle::open(dir.path()).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, BundleError::ManifestField { .. })
                && msg.contains("`files.head.outputs`"),
            "{msg}"
        );
    }
}

#[test]
fn every_shipped_graph_loads_in_tract() {
    for v in ["f32", "int8-qop"] {
        let b = Bundle::open(&shipped().join("..").join(v)).unwrap();
        assert_eq!(b.manifest.variant, v);
        assert_eq!(b.view_order.len(), b.manifest.n_cams);
        assert_eq!(b.head_order.len(), 4);
    }
}

#[test]
fn a_changed_golden_sample_is_named_with_its_hash_field() {
    let dir = copy();
    let p = dir.path().join("golden.safetensors");
    let mut bytes = std::fs::read(shipped().join("golden.safetensors")).unwrap();
    let n = bytes.len();
    bytes[n - 1] ^= 0x01;
    std::fs::write(&p, bytes).unwrap();
    let bundle = Bundle::open(dir.path()).unwrap();
    let err = bevloc_infer::Golden::open(&bundle).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("golden.safetensors") && msg.contains("golden.sha256"),
        "{msg}"
    );
}

#[test]
fn a_map_tensor_layout_the_encoder_does_not_write_is_refused() {
    // The shipped manifest records the layout this runtime writes.
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(shipped().join("manifest.json")).unwrap())
            .unwrap();
    assert_eq!(v["map_tensor"]["shape"], serde_json::json!([32, 128, 8]));
    for edit in [
        serde_json::json!({"shape": [16, 128, 8]}),
        serde_json::json!({"attributes": ["y_start", "x_start", "x_end", "y_end", "shape", "class", "start_is_real", "end_is_real"]}),
    ] {
        let dir = copy();
        edit_manifest(dir.path(), |v| {
            for (k, val) in edit.as_object().unwrap() {
                v["map_tensor"][k] = val.clone();
            }
        });
        let err = Bundle::open(dir.path()).unwrap_err();
        assert!(
            matches!(err, BundleError::ManifestField { ref field, .. } if field == "map_tensor"),
            "{err}"
        );
        assert!(err.to_string().contains("manifest.json"), "{err}");
    }
}

#[test]
fn an_ipm_view_without_its_feature_grid_is_named() {
    let dir = copy();
    edit_manifest(dir.path(), |v| {
        v["warp"]["view"] = "ipm".into();
        v["warp"].as_object_mut().unwrap().remove("ipm");
    });
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    assert!(msg.contains("warp.ipm"), "{msg}");
}

#[test]
fn an_ipm_grid_that_is_not_the_trunks_output_is_named() {
    let dir = copy();
    edit_manifest(dir.path(), |v| {
        v["warp"]["view"] = "ipm".into();
        v["warp"]["ipm"] =
            serde_json::json!({"feat_rows": 5, "feat_cols": 7, "stride": 8, "min_depth_m": 0.5});
        v["warp"]["topview_rows"] = 5.into();
        v["warp"]["topview_cols"] = 7.into();
    });
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    assert!(msg.contains("warp.ipm") && msg.contains("5 x 7"), "{msg}");
}

#[test]
fn an_unknown_view_module_is_refused() {
    let dir = copy();
    edit_manifest(dir.path(), |v| v["warp"]["view"] = "voxels".into());
    let msg = Bundle::open(dir.path()).unwrap_err().to_string();
    assert!(
        msg.contains("manifest.json") && msg.contains("voxels"),
        "{msg}"
    );
}
