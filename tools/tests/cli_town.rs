//! `bevloc-host town`: writes a town that `bevloc-host map` and `bevloc-host render` take; exit codes for bad
//! input (2) and an unwritable output (1); the seed check.

mod common;

use common::{host, s, text};

#[test]
fn town_is_written_and_map_and_render_take_it() {
    let dir = tempfile::tempdir().unwrap();
    let osm = dir.path().join("town.osm");
    let out = host(&["town", "--seed", "7", "--out", s(&osm), "--json"]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(stdout.trim().lines().count(), 1, "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("one line of JSON");
    assert_eq!(v["seed"], 7);
    assert!(v["lanes_km"].as_f64().unwrap() > 0.5, "{v}");

    let out = host(&["map", "--map", s(&osm)]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let m: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(m["left_hand_traffic"], v["left_hand_traffic"]);
    assert_eq!(m["dashed_dividers"]["unmapped"], 0);

    let render = dir.path().join("render");
    let out = host(&[
        "render",
        "--map",
        s(&osm),
        "--pose",
        "auto",
        "--out",
        s(&render),
        "--model-res",
    ]);
    let (_, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(render.join("CAM_FRONT.png").is_file());
}

#[test]
fn bad_input_is_2_and_an_unwritable_output_is_1() {
    for args in [
        vec!["town", "--seed", "1"],
        vec!["town", "--check-seeds", "5..2"],
        vec!["town", "--check-seeds", "x"],
        vec!["town", "--seed", "1", "--out", "t.osm", "--size", "10"],
        vec!["town", "--seed", "1", "--out", "t.osm", "--cues", "tokyo"],
    ] {
        let out = host(&args);
        let (_, stderr) = text(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains("error"), "{stderr}");
    }
    let out = host(&["town", "--seed", "1", "--out", "/nonexistent-dir/t.osm"]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("/nonexistent-dir/t.osm"), "{stderr}");
}

#[test]
fn check_seeds_counts_valid_distinct_towns() {
    let out = host(&["town", "--check-seeds", "0..6"]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["seeds"], 6);
    assert_eq!(v["valid"], 6);
    assert_eq!(v["distinct"], 6);
}

#[test]
fn autoware_cues_map_a_stop_line_per_lane() {
    let dir = tempfile::tempdir().unwrap();
    let summary = |cues: &str| {
        let osm = dir.path().join(format!("town-{cues}.osm"));
        let out = host(&[
            "town",
            "--seed",
            "5",
            "--out",
            s(&osm),
            "--json",
            "--cues",
            cues,
        ]);
        let (stdout, stderr) = text(&out);
        assert!(out.status.success(), "{stderr}");
        serde_json::from_str::<serde_json::Value>(&stdout).expect("one line of JSON")
    };
    let (towns, autoware) = (summary("towns"), summary("autoware"));
    let n = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap();
    assert!(
        n(&autoware, "stop_lines") > n(&towns, "stop_lines"),
        "{towns} / {autoware}"
    );
    assert!(
        n(&autoware, "traffic_lights") > n(&towns, "traffic_lights"),
        "{towns} / {autoware}"
    );
}
