//! `bevloc-host map` on the bundled maps, and bad map files.

mod common;

use common::{host, karlsruhe, s, text, tokyo};

#[test]
fn map_prints_one_json_object_with_the_five_classes_on_both_maps() {
    for (path, min_boundaries, min_stop_lines) in [(karlsruhe(), 300, 20), (tokyo(), 20, 10)] {
        let out = host(&["map", "--map", s(&path)]);
        let (stdout, stderr) = text(&out);
        assert!(out.status.success(), "{stderr}");
        assert_eq!(
            stdout.trim().lines().count(),
            1,
            "one line of JSON: {stdout}"
        );
        let v: serde_json::Value = serde_json::from_str(&stdout).expect("valid JSON");
        let classes = v["classes"].as_object().expect("classes object");
        for key in ["boundary", "divider", "stop_line", "crossing", "pole"] {
            let c = &classes[key];
            assert!(c["elements"].as_u64().is_some(), "{key}: {c}");
            assert!(c["length_m"].as_f64().unwrap() >= 0.0, "{key}: {c}");
        }
        assert!(classes["boundary"]["elements"].as_u64().unwrap() >= min_boundaries);
        assert!(classes["stop_line"]["elements"].as_u64().unwrap() >= min_stop_lines);
        assert!(classes["divider"]["length_m"].as_f64().unwrap() > 100.0);
        let e = &v["extent"];
        assert!(e["max_x_m"].as_f64().unwrap() > e["min_x_m"].as_f64().unwrap());
        assert!(e["width_m"].as_f64().unwrap() > 100.0, "{e}");
    }
}

#[test]
fn compile_writes_the_map_file_the_ecu_loads() {
    let dir = tempfile::tempdir().unwrap();
    let blob = dir.path().join("tokyo.bevmap");
    let out = host(&["map", "--map", s(&tokyo()), "--compile", s(&blob)]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains("\"classes\""), "{stdout}");
    let compiled = bevloc_map::CompiledMap::load(&blob).unwrap();
    let map = bevloc_map::load_map(&tokyo(), &bevloc_map::LoadOptions::default()).unwrap();
    assert_eq!(compiled, bevloc_map::CompiledMap::from_map(&map).unwrap());
    // Another ending is refused before anything is written.
    let other = dir.path().join("tokyo.bin");
    let out = host(&["map", "--map", s(&tokyo()), "--compile", s(&other)]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(".bevmap") && !other.exists(), "{stderr}");
}

#[test]
fn malformed_osm_is_bad_input_and_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.osm");
    std::fs::write(
        &bad,
        "<?xml version='1.0'?>\n<osm>\n  <node id='1' lat='49.0' lon='8.4'>\n</osm>\n",
    )
    .unwrap();
    let out = host(&["map", "--map", s(&bad)]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("broken.osm"), "{stderr}");
    assert!(
        stderr.contains("line 4") || stderr.contains(":4:"),
        "names the line: {stderr}"
    );

    let out = host(&["map", "--map", s(&dir.path().join("missing.osm"))]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("missing.osm"), "{stderr}");
}

#[test]
fn usage_errors_exit_2() {
    let out = host(&["map"]);
    assert_eq!(out.status.code(), Some(2));
    let out = host(&["frobnicate"]);
    assert_eq!(out.status.code(), Some(2));
}
