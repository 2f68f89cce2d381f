//! `bevloc-host demo`, `bevloc-host eval` and `bevloc profile` through the real binary.

mod common;

use common::*;

#[test]
fn demo_prints_frames_a_summary_and_overlays() {
    let dir = tempfile::tempdir().unwrap();
    let out = host(&[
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
    assert!(
        stdout.contains("cpu: ") && stdout.contains("first frame printed after"),
        "{stdout}"
    );
    // summary.json holds what the summary printed, with the machine it was taken on.
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"], 3);
    assert!(
        summary["cpu"].as_str().is_some_and(|c| c.contains("cores")),
        "{summary}"
    );
    let refined = summary["mae"]["refined"]["lateral_m"].as_f64().unwrap();
    assert!(refined.is_finite() && refined >= 0.0, "{summary}");
    let (p50, p99) = (
        summary["latency_ms"]["p50"].as_f64().unwrap(),
        summary["latency_ms"]["p99"].as_f64().unwrap(),
    );
    assert!(p50 > 0.0 && p99 >= p50, "{summary}");
    assert!(summary["first_frame_s"].as_f64().unwrap() <= summary["total_s"].as_f64().unwrap());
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
    let out = host(&[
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
    let out = host(&["profile", "--runs", "1"]);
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
    let nodes = host(&["profile", "--runs", "1", "--nodes", "--top", "400"]);
    let (stdout, stderr) = text(&nodes);
    assert!(nodes.status.success(), "{stderr}");
    // The shipped head is the matching volume: its map splat and the map and BEV conv stacks.
    assert!(stdout.contains("/matching/splat/"), "{stdout}");
    assert!(stdout.contains("/matching/map_net/"), "{stdout}");
    assert!(stdout.contains("/matching/bev_net/"), "{stdout}");
    let bad = host(&["profile", "--runs", "0"]);
    assert_eq!(bad.status.code(), Some(2));
}
