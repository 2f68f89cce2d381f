//! `bevloc-host dataset` over several places: validation towns after a map, each place a block of
//! samples, recorded in index.json; a rerun keeps every shard.

mod common;

use common::{host, s, text};

#[test]
fn towns_after_a_map_give_one_block_each_and_resume() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    let args = [
        "dataset",
        "--map",
        "../runtime/map/maps/tokyo_tier4/lanelet2_map.osm",
        "--towns",
        "val",
        "--places",
        "2",
        "--count",
        "6",
        "--shard-size",
        "4",
        "--seed",
        "5",
        "--out",
        s(&out),
    ];
    let run = host(&args);
    let (_, stderr) = text(&run);
    assert!(run.status.success(), "{stderr}");
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("index.json")).unwrap()).unwrap();
    let places = &index["meta"]["places"];
    assert_eq!(places["per_place"], 2, "6 samples over 3 places");
    let keys: Vec<&str> = places["places"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(keys.len(), 3);
    assert!(keys[0].starts_with("map:lanelet2_map:"), "{keys:?}");
    assert_eq!(keys[1], format!("town:{}", 1u64 << 40));
    assert_eq!(index["count"], 6);

    let stamp = |name: &str| {
        std::fs::metadata(out.join(name))
            .unwrap()
            .modified()
            .unwrap()
    };
    let before = [
        stamp("shard-00000.safetensors"),
        stamp("shard-00001.safetensors"),
    ];
    let again = host(&args);
    let (_, stderr) = text(&again);
    assert!(again.status.success(), "{stderr}");
    let after = [
        stamp("shard-00000.safetensors"),
        stamp("shard-00001.safetensors"),
    ];
    assert_eq!(before, after, "a rerun keeps both shards");
}

#[test]
fn neither_map_nor_towns_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let run = host(&["dataset", "--count", "2", "--out", s(dir.path())]);
    assert_eq!(run.status.code(), Some(2));
}
