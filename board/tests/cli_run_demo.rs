//! `bevloc run`, `bevloc demo` and `bevloc eval` through the real binary.

mod common;

use common::*;

#[test]
fn run_with_the_dev_profile_prints_one_json_pose_per_frame() {
    let dir = tempfile::tempdir().unwrap();
    let profile = dir.path().join("p.toml");
    let body = std::fs::read_to_string(repo().join("board/profiles/sim-dev.toml"))
        .unwrap()
        .replace("../../", &format!("{}/", repo().display()))
        .replace("frames = 10", "frames = 2");
    std::fs::write(&profile, body).unwrap();
    let out = bevloc(&["run", "--config", profile.to_str().unwrap()]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2, "{stdout}");
    for l in &lines {
        assert!(l["x"].is_f64() && l["status"] == "ok", "{l}");
    }
}

#[test]
fn a_bad_profile_names_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p.toml");
    std::fs::write(&p, "map = \"nope.osm\"\nrig = \"r.json\"\nmodel = \"m\"\n[source]\nkind = \"sim\"\nframes = 1\nseed = 0\n").unwrap();
    let out = bevloc(&["run", "--config", p.to_str().unwrap()]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("key `map`") && stderr.contains("nope.osm"),
        "{stderr}"
    );
    std::fs::write(&p, "mapp = 1\n").unwrap();
    let out = bevloc(&["run", "--config", p.to_str().unwrap()]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("mapp"), "{stderr}");
}

#[test]
fn demo_prints_frames_a_summary_and_overlays() {
    let dir = tempfile::tempdir().unwrap();
    let out = bevloc(&[
        "demo",
        "--frames",
        "3",
        "--overlay-every",
        "2",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("| refined |") && stdout.contains("| initial |"),
        "{stdout}"
    );
    assert!(
        dir.path().join("overlay_000.png").is_file()
            && dir.path().join("overlay_002.png").is_file()
    );
}

#[test]
fn a_model_that_does_not_match_its_manifest_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    for f in ["manifest.json", "trunk.onnx", "view.onnx", "head.onnx"] {
        std::fs::copy(
            repo().join("model/artifacts/edge/f32").join(f),
            dir.path().join(f),
        )
        .unwrap();
    }
    std::fs::write(dir.path().join("trunk.onnx"), b"not onnx").unwrap();
    let out = bevloc(&[
        "demo",
        "--frames",
        "1",
        "--model",
        dir.path().to_str().unwrap(),
    ]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("trunk.onnx") && stderr.contains("files.trunk.bytes"),
        "{stderr}"
    );
}

#[test]
fn profile_lists_the_operators_of_every_graph() {
    let out = bevloc(&["profile", "--runs", "1"]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let graphs = [
        "## trunk:",
        "## view:",
        "## fusion:",
        "## map branch:",
        "## bev branch:",
        "## decoder:",
    ];
    assert!(graphs.iter().all(|g| stdout.contains(g)), "{stdout}");
    // The trunk's convolutions are matrix products in tract's optimized plan.
    assert!(stdout.contains("| OptMatMul |"), "{stdout}");
    // By node: the rows carry the ONNX node names of the export.
    let nodes = bevloc(&["profile", "--runs", "1", "--nodes", "--top", "400"]);
    let (stdout, stderr) = text(&nodes);
    assert!(nodes.status.success(), "{stderr}");
    assert!(stdout.contains("/map_encoder/"), "{stdout}");
    assert!(stdout.contains("/transformer/encoder.0/"), "{stdout}");
    let bad = bevloc(&["profile", "--runs", "0"]);
    assert_eq!(bad.status.code(), Some(2));
}
