//! The ECU binary, `bevloc`, as it runs on the car: a replay folder in, one record per set
//! out; and a simulated profile refused with an error that says where it runs, since this
//! binary links no simulator.

mod common;

use std::path::{Path, PathBuf};

use bevloc_calib::Rig;
use bevloc_capture::{FrameSet, FrameSource, ReplayWriter};
use bevloc_sim::{Perturbation, SimFrameOptions, SimFrameSource, SimPath};
use common::*;

/// A replay folder of `frames` simulated sets on the Tokyo map (the dev profile's route).
fn record(dir: &Path, frames: usize) -> PathBuf {
    let map = bevloc_map::load_map(&tokyo(), &bevloc_map::LoadOptions::default()).unwrap();
    let rig = Rig::load(&repo().join("calib/rigs/nuscenes_like.json")).unwrap();
    let mut src = SimFrameSource::new(
        &map,
        &rig,
        SimFrameOptions {
            seed: 0,
            path: SimPath::Route {
                frames,
                spacing_m: 1.0,
            },
            perturbation: Perturbation::PAPER,
            period_ns: 83_333_333,
        },
    )
    .unwrap();
    let out = dir.join("replay");
    let mut w = ReplayWriter::create(&out, src.streams()).unwrap();
    let mut set = FrameSet::new(src.streams()).unwrap();
    while src.next_set(&mut set).unwrap() {
        w.push(&set).unwrap();
    }
    w.finish().unwrap();
    out
}

/// The dev profile with absolute paths and `source` replaced by `source_toml`.
fn profile(dir: &Path, source_toml: &str) -> PathBuf {
    let body = std::fs::read_to_string(repo().join("board/profiles/x86_64-dev.toml")).unwrap();
    let body = body.replace("../../", &format!("{}/", repo().display()));
    let start = body.find("[source]").unwrap();
    let end = start + 1 + body[start + 1..].find("\n[").unwrap() + 1;
    let body = format!("{}{}\n{}", &body[..start], source_toml, &body[end..])
        .replace("cpus = [0, 1]", "cpus = []");
    let path = dir.join("p.toml");
    std::fs::write(&path, body).unwrap();
    path
}

#[test]
fn the_ecu_binary_localizes_a_replay_folder() {
    let dir = tempfile::tempdir().unwrap();
    let replay = record(dir.path(), 2);
    let p = profile(
        dir.path(),
        &format!(
            "[source]\nkind = \"replay\"\ndir = \"{}\"\n",
            replay.display()
        ),
    );
    let out = bevloc(&["run", "--config", s(&p)]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let recs: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(recs.len(), 2, "{stdout}");
    for (i, r) in recs.iter().enumerate() {
        assert_eq!(r["bevloc"]["set"], i as u64, "{r}");
        assert_eq!(r["bevloc"]["status"], "ok", "{r}");
        // The binary counts its allocations: every record says how many its set took.
        assert!(
            r["bevloc"]["allocations"].as_u64().is_some_and(|n| n > 0),
            "{r}"
        );
    }
}

#[test]
fn a_full_disk_loses_counted_records_and_the_loop_runs_to_the_end() {
    // /dev/full: every write fails with ENOSPC, as a file sink on a full disk.
    let dir = tempfile::tempdir().unwrap();
    let replay = record(dir.path(), 3);
    let p = profile(
        dir.path(),
        &format!(
            "[source]\nkind = \"replay\"\ndir = \"{}\"\n",
            replay.display()
        ),
    );
    let body = std::fs::read_to_string(&p).unwrap().replace(
        "sink = { kind = \"stdout\" }",
        "sink = { kind = \"file\", path = \"/dev/full\" }",
    );
    assert!(body.contains("/dev/full"), "{body}");
    std::fs::write(&p, body).unwrap();
    let out = bevloc(&["run", "--config", s(&p)]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("3 of 3 records could not be delivered"),
        "{stderr}"
    );
    // Warned once, when the failures started, not once per record.
    assert_eq!(
        stderr.matches("No space left on device").count(),
        1,
        "{stderr}"
    );
}

/// The records' localization fields (latency and timing left out).
fn poses(stdout: &str) -> Vec<serde_json::Value> {
    stdout
        .lines()
        .map(|l| {
            let r: serde_json::Value = serde_json::from_str(l).unwrap();
            serde_json::json!([r["pose"], r["bevloc"]["delta"], r["bevloc"]["status"]])
        })
        .collect()
}

#[test]
fn a_compiled_map_file_localizes_like_the_lanelet2_map_it_came_from() {
    let dir = tempfile::tempdir().unwrap();
    let replay = record(dir.path(), 2);
    let source = format!(
        "[source]\nkind = \"replay\"\ndir = \"{}\"\n",
        replay.display()
    );
    let osm = profile(dir.path(), &source);
    let from_osm = bevloc(&["run", "--config", s(&osm)]);
    let (stdout_osm, stderr) = text(&from_osm);
    assert!(from_osm.status.success(), "{stderr}");
    // What `bevloc-host map --compile` writes (the same library call).
    let map = bevloc_map::load_map(&tokyo(), &bevloc_map::LoadOptions::default()).unwrap();
    let blob = dir.path().join("tokyo.bevmap");
    bevloc_map::CompiledMap::from_map(&map)
        .unwrap()
        .save(&blob)
        .unwrap();
    let body = std::fs::read_to_string(&osm).unwrap();
    let body = body.replace(s(&tokyo()), s(&blob));
    assert!(body.contains("tokyo.bevmap"), "{body}");
    let compiled = dir.path().join("compiled.toml");
    std::fs::write(&compiled, body).unwrap();
    let from_blob = bevloc(&["run", "--config", s(&compiled)]);
    let (stdout_blob, stderr) = text(&from_blob);
    assert!(from_blob.status.success(), "{stderr}");
    assert_eq!(poses(&stdout_blob), poses(&stdout_osm));
    assert_eq!(poses(&stdout_blob).len(), 2);
    // A damaged file is bad input that names it.
    let mut bytes = std::fs::read(&blob).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x55;
    std::fs::write(&blob, bytes).unwrap();
    let out = bevloc(&["run", "--config", s(&compiled)]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("tokyo.bevmap") && stderr.contains("corrupt"),
        "{stderr}"
    );
}

/// The `[memory]` table changes how the loop holds memory, not what it computes: the same
/// poses bit for bit, and tract's packs made afresh each step without kept packs (more
/// allocations per set: the knob reached tract).
#[test]
fn the_memory_table_changes_the_footprint_not_the_poses() {
    let dir = tempfile::tempdir().unwrap();
    let replay = record(dir.path(), 3);
    let source = format!(
        "[source]\nkind = \"replay\"\ndir = \"{}\"\n",
        replay.display()
    );
    let default = profile(dir.path(), &source);
    let run = |p: &Path| {
        let out = bevloc(&["run", "--config", s(p)]);
        let (stdout, stderr) = text(&out);
        assert!(out.status.success(), "{stderr}");
        stdout
    };
    let stdout_default = run(&default);
    let body = std::fs::read_to_string(&default).unwrap()
        + "\n[memory]\nkept_pack_mib = 0\nheap = \"pinned\"\n";
    let lean = dir.path().join("lean.toml");
    std::fs::write(&lean, body).unwrap();
    let stdout_lean = run(&lean);
    assert_eq!(poses(&stdout_lean), poses(&stdout_default));
    assert_eq!(poses(&stdout_lean).len(), 3);
    let last_allocs = |stdout: &str| {
        let r: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
        r["bevloc"]["allocations"].as_u64().unwrap()
    };
    assert!(
        last_allocs(&stdout_lean) > last_allocs(&stdout_default),
        "{} allocations without kept packs, {} with",
        last_allocs(&stdout_lean),
        last_allocs(&stdout_default)
    );
}

#[test]
fn a_simulated_profile_is_refused_and_told_where_it_runs() {
    let dev = repo().join("board/profiles/x86_64-dev.toml");
    for args in [
        vec!["run", "--config", s(&dev)],
        vec!["run", "--config", s(&dev), "--check"],
    ] {
        let out = bevloc(&args);
        let (_, stderr) = text(&out);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains("source.kind = \"sim\"") && stderr.contains("bevloc-host"),
            "{stderr}"
        );
    }
}

#[test]
fn the_ecu_profile_checks_up_to_its_files() {
    // The ECU profile's files are on the ECU: here it parses, then names its first missing file.
    let ecu = repo().join("board/profiles/aarch64-ecu.toml");
    let out = bevloc(&["run", "--config", s(&ecu), "--check"]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("key `map`") && stderr.contains("/opt/bevloc"),
        "{stderr}"
    );
}

#[test]
fn sigterm_during_a_full_disk_and_a_silent_pose_stream_stops_the_binary_cleanly() {
    // Two faults at once: no initial pose ever arrives (every set `no_initial`) and every
    // record fails to write (/dev/full). SIGTERM must still end the run between sets, with
    // the end logged and the lost records counted.
    let dir = tempfile::tempdir().unwrap();
    let replay = record(dir.path(), 2);
    // 5,000 sets over the two recorded ones (stamps advancing): far more than the test waits.
    let index = replay.join("replay.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&index).unwrap()).unwrap();
    let base = v["sets"].as_array().unwrap().clone();
    let sets: Vec<serde_json::Value> = (0..5000u64)
        .map(|i| {
            let mut s = base[(i % 2) as usize].clone();
            let shift = (i / 2) * 2 * 83_333_333;
            s["stamp_ns"] = (s["stamp_ns"].as_u64().unwrap() + shift).into();
            for f in s["frames"].as_array_mut().unwrap() {
                f["stamp_ns"] = (f["stamp_ns"].as_u64().unwrap() + shift).into();
            }
            s
        })
        .collect();
    v["sets"] = sets.into();
    std::fs::write(&index, v.to_string()).unwrap();
    let p = profile(
        dir.path(),
        &format!(
            "[source]\nkind = \"replay\"\ndir = \"{}\"\n",
            replay.display()
        ),
    );
    let body = std::fs::read_to_string(&p)
        .unwrap()
        .replace(
            "[initial_pose]\nkind = \"source\"",
            "[initial_pose]\nkind = \"udp\"\nbind = \"127.0.0.1:0\"",
        )
        .replace(
            "sink = { kind = \"stdout\" }",
            "sink = { kind = \"file\", path = \"/dev/full\" }",
        );
    assert!(body.contains("/dev/full") && body.contains("udp"), "{body}");
    std::fs::write(&p, body).unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_bevloc"))
        .args(["run", "--config", s(&p)])
        .env("RUST_LOG", "info")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    assert!(
        child.try_wait().unwrap().is_none(),
        "ended before the signal"
    );
    let term = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    let sent = std::time::Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(
        sent.elapsed() < std::time::Duration::from_secs(30),
        "a stop hung"
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "records were lost: {stderr}");
    let end = stderr
        .lines()
        .find(|l| l.contains("stopped by signal after"))
        .unwrap_or_else(|| panic!("{stderr}"));
    let n: u64 = end
        .split("after ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("{end}"));
    assert!((1..5000).contains(&n), "{end}");
    assert!(
        stderr.contains(&format!("{n} of {n} records could not be delivered")),
        "{stderr}"
    );
}
