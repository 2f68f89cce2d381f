//! `bevloc-host oracle`: the report's shape and bounds on a real map and on validation towns; a call
//! with no place is a usage error (exit 2).

mod common;

use common::{host, text};

/// The JSON report printed before the closing markdown row.
fn report(stdout: &str) -> serde_json::Value {
    let json = stdout
        .trim_end()
        .rsplit_once('\n')
        .expect("JSON then a row")
        .0;
    serde_json::from_str(json).expect("a JSON report")
}

fn share(v: &serde_json::Value) -> f64 {
    let x = v.as_f64().expect("a number");
    assert!((0.0..=1.0).contains(&x), "{x}");
    x
}

#[test]
fn tokyo_report_has_its_poses_cues_and_ceiling() {
    let out = host(&[
        "oracle",
        "--map",
        "../runtime/map/maps/tokyo_tier4/lanelet2_map.osm",
        "--poses",
        "6",
        "--seed",
        "3",
    ]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let r = report(&stdout);
    assert_eq!(r["poses"], 6);
    assert_eq!(r["places"], 1);
    assert!(r["lanes_km"].as_f64().unwrap() > 1.0, "{r}");
    for axis in ["lateral", "longitudinal", "yaw", "all"] {
        share(&r["oracle"][axis]);
    }
    // Poses with a dash end in view and poses with no cue at all split the poses between them
    // (with the other cue kinds overlapping).
    let any = share(&r["cue_share"]["any"]);
    let none = r["oracle_by_cue"]["none"]["poses"].as_u64().unwrap() as f64 / 6.0;
    assert!((any + none - 1.0).abs() < 1e-9, "{r}");
    assert!(stdout.trim_end().lines().last().unwrap().starts_with("| "));
}

#[test]
fn validation_towns_are_surveyed() {
    let out = host(&["oracle", "--towns", "val", "--places", "2", "--poses", "3"]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let r = report(&stdout);
    assert_eq!(r["split"], "towns-val");
    assert_eq!(
        (r["places"].as_u64(), r["poses"].as_u64()),
        (Some(2), Some(6))
    );
}

#[test]
fn no_place_is_a_usage_error() {
    let out = host(&["oracle"]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--map"), "{stderr}");
}
