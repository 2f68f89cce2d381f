//! `bevloc-host dataset`: shards, resume, determinism and bad output folders.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::{host, karlsruhe, s, text, tokyo};

/// Every file by name; `index.json` without its `run` figures (timings of the run).
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            let mut bytes = std::fs::read(&p).unwrap();
            if name == "index.json" {
                let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                v.as_object_mut().unwrap().remove("run");
                bytes = serde_json::to_vec(&v).unwrap();
            }
            (name, bytes)
        })
        .collect()
}

fn dataset(map: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "dataset",
        "--map",
        s(map),
        "--count",
        "8",
        "--seed",
        "3",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    host(&args)
}

#[test]
fn dataset_writes_shards_and_a_resumed_run_skips_them_with_identical_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    let run = dataset(
        &tokyo(),
        &out,
        &["--shard-size", "3", "--perturbations", "2"],
    );
    let (_, stderr) = text(&run);
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("longitudinal cue in range"), "{stderr}");
    assert!(stderr.contains("samples/s on"), "{stderr}");
    assert!(stderr.contains("GB per 100,000 samples"), "{stderr}");
    let first = files(&out);
    let names: Vec<&str> = first.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "index.json",
            "shard-00000.json",
            "shard-00000.safetensors",
            "shard-00001.json",
            "shard-00001.safetensors",
            "shard-00002.json",
            "shard-00002.safetensors"
        ]
    );
    let index: serde_json::Value = serde_json::from_slice(&first["index.json"]).unwrap();
    assert_eq!(index["count"], 8);
    assert_eq!(index["pairs"], 16);
    let samples: Vec<u64> = index["shards"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["samples"].as_u64().unwrap())
        .collect();
    assert_eq!(samples, [3, 3, 2]);
    assert_eq!(index["meta"]["layout"]["image_w"], 320);
    let fraction = index["cue_fraction"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&fraction));
    // The run's figures (left out of `files`, they are timings).
    let raw: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("index.json")).unwrap()).unwrap();
    assert!(raw["run"]["samples_per_s"].as_f64().unwrap() > 0.0);
    assert_eq!(raw["run"]["samples_made"], 8);

    // Resume: every shard is kept, nothing changes.
    let std::process::Output { status, stderr, .. } = bevloc_info(&[
        "dataset",
        "--map",
        s(&tokyo()),
        "--count",
        "8",
        "--seed",
        "3",
        "--out",
        s(&out),
        "--shard-size",
        "3",
        "--perturbations",
        "2",
    ]);
    let stderr = String::from_utf8_lossy(&stderr);
    assert!(status.success(), "{stderr}");
    assert_eq!(
        stderr.matches("complete on disk, skipped").count(),
        3,
        "{stderr}"
    );
    assert_eq!(files(&out), first);

    // A damaged shard and a missing one are rewritten to the same bytes; one thread gives
    // the same bytes as many.
    std::fs::write(out.join("shard-00001.safetensors"), b"truncated").unwrap();
    std::fs::remove_file(out.join("shard-00002.safetensors")).unwrap();
    let run = dataset(
        &tokyo(),
        &out,
        &[
            "--shard-size",
            "3",
            "--perturbations",
            "2",
            "--threads",
            "1",
        ],
    );
    let (_, stderr) = text(&run);
    assert!(run.status.success(), "{stderr}");
    assert!(
        stderr.contains("shard-00001.safetensors: 9 bytes, its sidecar says"),
        "{stderr}"
    );
    assert!(
        stderr.contains("shard-00002.safetensors: missing"),
        "{stderr}"
    );
    assert_eq!(files(&out), first);
}

/// Runs bevloc with info logging (to see which shards were skipped).
fn bevloc_info(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_bevloc-host"))
        .args(args)
        .env("RUST_LOG", "info")
        .output()
        .unwrap()
}

#[test]
fn dataset_val_split_on_karlsruhe_is_disjoint_from_train() {
    let dir = tempfile::tempdir().unwrap();
    let lanelets = |split: &str| -> Vec<i64> {
        let out = dir.path().join(split);
        let run = dataset(&karlsruhe(), &out, &["--split", split]);
        assert!(run.status.success(), "{}", text(&run).1);
        let index: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("index.json")).unwrap()).unwrap();
        assert_eq!(index["meta"]["split"], split);
        let bytes = std::fs::read(out.join("shard-00000.safetensors")).unwrap();
        // lanelet_id is an i64 tensor of 8 values: read it through the safetensors header.
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        let [a, b] =
            [0, 1].map(|i| header["lanelet_id"]["data_offsets"][i].as_u64().unwrap() as usize);
        bytes[8 + n + a..8 + n + b]
            .chunks(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
            .collect()
    };
    let (train, val) = (lanelets("train"), lanelets("val"));
    assert_eq!((train.len(), val.len()), (8, 8));
    assert!(
        train.iter().all(|id| !val.contains(id)),
        "train {train:?} val {val:?}"
    );
}

#[test]
fn unwritable_dataset_output_names_the_folder_and_exits_1() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plain-file");
    std::fs::write(&file, b"not a folder").unwrap();
    let out = file.join("ds");
    let run = dataset(&tokyo(), &out, &[]);
    let (_, stderr) = text(&run);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("cannot create output folder"), "{stderr}");
    assert!(stderr.contains(s(&out)), "{stderr}");
}

#[test]
fn dataset_bad_arguments_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    for extra in [
        &["--perturbations", "65"][..],
        &["--shard-size", "0"],
        &["--split", "test"],
    ] {
        let run = dataset(&tokyo(), &out, extra);
        assert_eq!(run.status.code(), Some(2), "{extra:?}: {}", text(&run).1);
    }
    let bad_rig = dir.path().join("rig.json");
    std::fs::write(&bad_rig, "{\"name\": \"x\", \"cameras\": 3}").unwrap();
    let run = dataset(&tokyo(), &out, &["--rig", s(&bad_rig)]);
    let (_, stderr) = text(&run);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("rig.json"), "{stderr}");
    assert!(!out.exists());
}
