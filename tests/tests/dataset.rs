//! The dataset writer end to end on a bundled map: determinism across shard sizes and thread
//! counts, the map crop at the perturbed pose, and the Python checker on the result.

use std::path::Path;
use std::process::Command;

use bevloc_calib::Rig;
use bevloc_map::{BevRange, CompiledMap, LocalMap, MapTensor, encode};
use bevloc_sim::dataset::{DatasetOptions, InputFile, NoProgress, SimSource};
use bevloc_sim::{WritePlan, write_dataset};
use bevloc_tests::{load, repo_root, tokyo_path};
use nalgebra::{Isometry2, Vector2};
use safetensors::SafeTensors;

fn source(k: usize) -> SimSource {
    let map = load(&tokyo_path());
    let rig_path = bevloc_calib::rig::default_rig_path();
    let rig = Rig::load(&rig_path).unwrap();
    let map_file = InputFile::from_path(&map.name, &tokyo_path()).unwrap();
    let rig_file = InputFile::from_path(&rig.name, &rig_path).unwrap();
    let options = DatasetOptions {
        seed: 9,
        perturbations: k,
        ..DatasetOptions::default()
    };
    SimSource::new(&map, &rig, map_file, rig_file, options).unwrap()
}

/// The bytes of tensor `name` for each sample of every shard in `dir`, in sample order.
fn per_sample(dir: &Path, name: &str) -> Vec<Vec<u8>> {
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("index.json")).unwrap()).unwrap();
    let mut out = Vec::new();
    for shard in index["shards"].as_array().unwrap() {
        let bytes = std::fs::read(dir.join(shard["file"].as_str().unwrap())).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let t = st.tensor(name).unwrap();
        let n = t.shape()[0];
        let row = t.data().len() / n;
        out.extend(t.data().chunks(row).map(<[u8]>::to_vec));
    }
    out
}

/// Each sample's slices of the ragged tensors: its compressed images (blob + `image_offsets`)
/// or its margin map (`lm_*` + `lm_offsets`), in sample order.
fn per_sample_ragged(dir: &Path, what: &str) -> Vec<Vec<u8>> {
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("index.json")).unwrap()).unwrap();
    let i64s = |d: &[u8]| -> Vec<usize> {
        d.chunks(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as usize)
            .collect()
    };
    let mut out = Vec::new();
    for shard in index["shards"].as_array().unwrap() {
        let bytes = std::fs::read(dir.join(shard["file"].as_str().unwrap())).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let n = shard["samples"].as_u64().unwrap() as usize;
        if what == "images" {
            let blob = st.tensor("images_jpeg").unwrap();
            let off = i64s(st.tensor("image_offsets").unwrap().data());
            for i in 0..n {
                let cams = &off[i * 12..(i + 1) * 12];
                out.push(blob.data()[cams[0]..cams[10] + cams[11]].to_vec());
            }
        } else {
            let off = i64s(st.tensor("lm_offsets").unwrap().data());
            let mut sample = vec![Vec::new(); n];
            for (col, (name, row)) in [("lm_elements", 48), ("lm_runs", 32), ("lm_points", 8)]
                .into_iter()
                .enumerate()
            {
                let t = st.tensor(name).unwrap();
                let total = t.shape()[0];
                for (i, s) in sample.iter_mut().enumerate() {
                    let end = if i + 1 < n {
                        off[(i + 1) * 3 + col]
                    } else {
                        total
                    };
                    s.extend_from_slice(&t.data()[off[i * 3 + col] * row..end * row]);
                }
            }
            out.extend(sample);
        }
    }
    out
}

fn pose(v: &[u8]) -> Isometry2<f64> {
    let f: Vec<f64> = v
        .chunks(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    Isometry2::new(Vector2::new(f[0], f[1]), f[2])
}

#[test]
fn samples_do_not_depend_on_shard_size_or_thread_count() {
    let src = source(2);
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    write_dataset(
        &src,
        WritePlan {
            count: 5,
            shard_size: 5,
        },
        a.path(),
        &NoProgress,
    )
    .unwrap();
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    one_thread
        .install(|| {
            write_dataset(
                &src,
                WritePlan {
                    count: 5,
                    shard_size: 2,
                },
                b.path(),
                &NoProgress,
            )
        })
        .unwrap();
    for what in ["images", "margin map"] {
        assert_eq!(
            per_sample_ragged(a.path(), what),
            per_sample_ragged(b.path(), what),
            "{what}"
        );
    }
    for name in [
        "map",
        "vector_mask",
        "target",
        "init_pose",
        "true_pose",
        "has_cue",
        "bev_truth",
        "vehicle_from_camera",
    ] {
        assert_eq!(
            per_sample(a.path(), name),
            per_sample(b.path(), name),
            "{name}"
        );
    }
    // And different samples do differ.
    let images = per_sample_ragged(a.path(), "images");
    assert_ne!(images[0], images[1]);
}

#[test]
fn the_map_is_cropped_at_the_perturbed_pose_not_the_true_one() {
    let src = source(1);
    let dir = tempfile::tempdir().unwrap();
    write_dataset(
        &src,
        WritePlan {
            count: 3,
            shard_size: 3,
        },
        dir.path(),
        &NoProgress,
    )
    .unwrap();
    // The dataset's map is the simulated world's (its unmapped dashes mapped).
    let compiled = CompiledMap::from_map(&bevloc_sim::sim_world(&load(&tokyo_path()))).unwrap();
    let (maps, inits, trues) = (
        per_sample(dir.path(), "map"),
        per_sample(dir.path(), "init_pose"),
        per_sample(dir.path(), "true_pose"),
    );
    let encoded_at = |p: &Isometry2<f64>| -> Vec<u8> {
        let mut local = LocalMap::new_boxed();
        let mut t = MapTensor::new_boxed();
        compiled.query(p, &BevRange::PAPER, &mut local).unwrap();
        encode(&local, &BevRange::PAPER, &mut t);
        t.as_flat()
            .data
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect()
    };
    for i in 0..3 {
        assert_eq!(
            maps[i],
            encoded_at(&pose(&inits[i])),
            "sample {i}: map not encoded at init_pose"
        );
        assert_ne!(
            maps[i],
            encoded_at(&pose(&trues[i])),
            "sample {i}: map encoded at the true pose"
        );
    }
}

fn python_with_deps() -> Option<&'static str> {
    let ok = Command::new("python3")
        .args(["-c", "import numpy, safetensors"])
        .output()
        .is_ok_and(|o| o.status.success());
    ok.then_some("python3")
}

#[test]
fn check_shard_py_accepts_a_written_dataset_and_rejects_a_tampered_index() {
    // CI installs numpy and safetensors, so there a missing Python is a failure, not a skip.
    let Some(python) = python_with_deps() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must provide python3 with numpy and safetensors (model/requirements-ci.txt)"
        );
        eprintln!(
            "not run here: python3 with numpy and safetensors not found (pip install -r model/requirements-ci.txt)"
        );
        return;
    };
    let src = source(2);
    let dir = tempfile::tempdir().unwrap();
    write_dataset(
        &src,
        WritePlan {
            count: 4,
            shard_size: 3,
        },
        dir.path(),
        &NoProgress,
    )
    .unwrap();
    let script = repo_root().join("model/scripts/check_shard.py");
    let run = Command::new(python)
        .arg(&script)
        .arg(dir.path())
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr),
    );
    assert!(run.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.starts_with("ok "), "{stdout}");

    let index_path = dir.path().join("index.json");
    let mut index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&index_path).unwrap()).unwrap();
    index["cue_pairs"] = serde_json::json!(index["cue_pairs"].as_u64().unwrap() + 1);
    std::fs::write(&index_path, serde_json::to_vec(&index).unwrap()).unwrap();
    let run = Command::new(python)
        .arg(&script)
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&run.stderr).contains("has_cue"));
}
