//! `bevloc-host run --config PROFILE` through the real binary, on the dev profile's simulated
//! source (the loop is the ECU binary's, board/src/run_loop.rs): the record format, bad
//! profiles, initial poses over UDP that stop, UDP output, a clean stop on SIGTERM; and
//! `bevloc-host record`, whose replay folder gives the same poses bit for bit.

mod common;

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

/// The dev profile with absolute paths, `frames` sim frames, and `extra` TOML appended
/// (tables that replace the dev profile's own are cut from it first).
fn dev_profile(dir: &Path, frames: usize, replace_tables: &[&str], extra: &str) -> PathBuf {
    let mut body = std::fs::read_to_string(repo().join("board/profiles/x86_64-dev.toml"))
        .unwrap()
        .replace("../../", &format!("{}/", repo().display()))
        .replace("frames = 10", &format!("frames = {frames}"));
    for table in replace_tables {
        let start = body.find(&format!("[{table}]")).unwrap();
        let end = body[start + 1..]
            .find("\n[")
            .map_or(body.len(), |e| start + 1 + e + 1);
        body.replace_range(start..end, "");
    }
    body.push_str(extra);
    let path = dir.join("p.toml");
    std::fs::write(&path, body).unwrap();
    path
}

/// `bevloc run --config profile` in the background at log level `rust_log`, its stderr piped.
fn spawn_run(profile: &Path, rust_log: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_bevloc-host"))
        .args(["run", "--config", s(profile)])
        .env("RUST_LOG", rust_log)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn records(stdout: &str) -> Vec<serde_json::Value> {
    stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn run_prints_one_pose_with_covariance_per_set() {
    let dir = tempfile::tempdir().unwrap();
    let profile = dev_profile(dir.path(), 2, &[], "");
    let out = host(&["run", "--config", s(&profile)]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let recs = records(&stdout);
    assert_eq!(recs.len(), 2, "{stdout}");
    for (i, r) in recs.iter().enumerate() {
        assert_eq!(r["header"]["frame_id"], "map", "{r}");
        assert!(r["header"]["stamp"]["sec"].is_u64() && r["header"]["stamp"]["nanosec"].is_u64());
        let q = &r["pose"]["pose"]["orientation"];
        let norm: f64 = ["x", "y", "z", "w"]
            .iter()
            .map(|k| q[k].as_f64().unwrap().powi(2))
            .sum();
        assert!((norm - 1.0).abs() < 1e-9, "{r}");
        let cov = r["pose"]["covariance"].as_array().unwrap();
        assert_eq!(cov.len(), 36);
        assert!(cov[0].as_f64().unwrap() > 0.0 && cov[35].as_f64().unwrap() > 0.0);
        assert_eq!(r["bevloc"]["set"], i as u64);
        assert_eq!(r["bevloc"]["status"], "ok", "{r}");
    }
    // The 12 Hz sim stamps: the second set is 1/12 s after the first.
    let ns = |r: &serde_json::Value| {
        r["header"]["stamp"]["sec"].as_u64().unwrap() * 1_000_000_000
            + r["header"]["stamp"]["nanosec"].as_u64().unwrap()
    };
    assert_eq!(ns(&recs[1]) - ns(&recs[0]), 83_333_333);
}

#[test]
fn a_bad_profile_names_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p.toml");
    std::fs::write(&p, "map = \"nope.osm\"\nrig = \"r.json\"\nmodel = \"m\"\n[source]\nkind = \"sim\"\nframes = 1\nseed = 0\n").unwrap();
    let out = host(&["run", "--config", s(&p)]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("key `map`") && stderr.contains("nope.osm"),
        "{stderr}"
    );
    std::fs::write(&p, "mapp = 1\n").unwrap();
    let out = host(&["run", "--config", s(&p)]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("mapp"), "{stderr}");
    // A V4L2 camera that is not there is named by key at start.
    let cams = "[source]\nkind = \"v4l2\"\n[[source.cameras]]\nname = \"CAM_FRONT\"\n\
                device = \"/dev/video-none\"\nformat = \"yuyv\"\nwidth = 1600\nheight = 900\n";
    let profile = dev_profile(dir.path(), 1, &["source"], cams);
    let out = host(&["run", "--config", s(&profile)]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("key `source.cameras[0].device`"),
        "{stderr}"
    );
    // A core the process may not use.
    let profile = dev_profile(dir.path(), 1, &[], "").to_path_buf();
    let body = std::fs::read_to_string(&profile)
        .unwrap()
        .replace("cpus = [0, 1]", "cpus = [0, 999]");
    std::fs::write(&profile, body).unwrap();
    let out = host(&["run", "--config", s(&profile)]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("key `cpus[1]`"), "{stderr}");
}

#[test]
fn the_shipped_profiles_check() {
    let dev = repo().join("board/profiles/x86_64-dev.toml");
    let out = host(&["run", "--config", s(&dev), "--check"]);
    assert!(out.status.success(), "{}", text(&out).1);
    // The ECU profile: board/tests/ecu_run.rs (the same loader, through the ECU binary).
}

#[test]
fn a_recording_replays_to_the_same_poses_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let sim = dev_profile(dir.path(), 2, &[], "");
    let replay = dir.path().join("replay");
    let out = host(&["record", "--config", s(&sim), "--out", s(&replay)]);
    assert!(out.status.success(), "{}", text(&out).1);
    assert!(replay.join("replay.json").is_file());
    // A second recording into the same folder is refused, naming it.
    let again = host(&["record", "--config", s(&sim), "--out", s(&replay)]);
    let (_, stderr) = text(&again);
    assert_eq!(again.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("not empty"), "{stderr}");
    let from_sim = host(&["run", "--config", s(&sim)]);
    assert!(from_sim.status.success(), "{}", text(&from_sim).1);
    let rdir = tempfile::tempdir().unwrap();
    let source = format!(
        "[source]\nkind = \"replay\"\ndir = \"{}\"\n",
        replay.display()
    );
    let replayed = dev_profile(rdir.path(), 2, &["source"], &source);
    let from_replay = host(&["run", "--config", s(&replayed)]);
    assert!(from_replay.status.success(), "{}", text(&from_replay).1);
    let pose = |stdout: &str| -> Vec<serde_json::Value> {
        records(stdout)
            .into_iter()
            .map(|r| r["pose"]["pose"].clone())
            .collect()
    };
    let (a, b) = (pose(&text(&from_sim).0), pose(&text(&from_replay).0));
    assert_eq!(a.len(), 2);
    assert_eq!(a, b, "the replay's poses differ from the simulated run's");
}

#[test]
fn udp_poses_in_and_out_and_a_stream_that_stops_goes_stale() {
    let dir = tempfile::tempdir().unwrap();
    let first = host(&["run", "--config", s(&dev_profile(dir.path(), 1, &[], ""))]);
    let rec = &records(&text(&first).0)[0];
    let start: Vec<f64> = (0..3)
        .map(|k| rec["bevloc"]["initial"][k].as_f64().unwrap())
        .collect();
    let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
    // A free port for the pose input: bind, read the port, release.
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let extra = format!(
        "[initial_pose]\nkind = \"udp\"\nbind = \"127.0.0.1:{port}\"\nmax_age_ms = 400.0\n\
         [output]\nsink = {{ kind = \"udp\", to = \"{}\" }}\n",
        rx.local_addr().unwrap()
    );
    let profile = dev_profile(dir.path(), 60, &["initial_pose", "output"], &extra);
    let mut child = spawn_run(&profile, "warn");
    let mut buf = [0u8; 8192];
    let mut next = || -> serde_json::Value {
        let n = rx.recv(&mut buf).expect("a record within the timeout");
        serde_json::from_slice(&buf[..n]).unwrap()
    };
    // Nothing sent yet: the first record says so and has no pose.
    let r = next();
    assert_eq!(r["bevloc"]["status"], "no_initial", "{r}");
    assert!(r.get("pose").is_none());
    // Send a pose on the map: the sim route's own first initial pose.
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let pose = serde_json::json!({"x": start[0], "y": start[1], "yaw_deg": start[2].to_degrees()})
        .to_string();
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut got_pose = false;
    while Instant::now() < deadline {
        tx.send_to(pose.as_bytes(), ("127.0.0.1", port)).unwrap();
        let r = next();
        if r["bevloc"]["initial"].is_array() {
            assert_eq!(r["bevloc"]["initial"][0].as_f64().unwrap(), start[0], "{r}");
            assert_eq!(r["bevloc"]["status"], "ok", "{r}");
            got_pose = true;
            break;
        }
    }
    assert!(got_pose, "no set took the UDP pose");
    // The stream stops: within a second the sets are flagged stale, never given a pose.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut stale = false;
    while Instant::now() < deadline {
        let r = next();
        if r["bevloc"]["status"] == "stale_initial" {
            assert!(
                r.get("pose").is_none() && r["bevloc"]["initial_age_ms"].as_f64().unwrap() > 400.0,
                "{r}"
            );
            stale = true;
            break;
        }
    }
    assert!(stale, "the stopped stream never went stale");
    child.kill().unwrap();
    child.wait().unwrap();
}

#[test]
fn sigterm_stops_the_loop_cleanly_with_the_last_pose_logged() {
    let dir = tempfile::tempdir().unwrap();
    let out_file = dir.path().join("poses.jsonl");
    let extra = format!(
        "[output]\nsink = {{ kind = \"file\", path = \"{}\" }}\n",
        out_file.display()
    );
    let profile = dev_profile(dir.path(), 200, &["output"], &extra);
    let mut child = spawn_run(&profile, "info");
    // Wait for the first record in the file.
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::read_to_string(&out_file).map_or(true, |t| t.lines().count() < 1) {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
            panic!("bevloc ended before any record: {status:?}: {err}");
        }
        assert!(Instant::now() < deadline, "no record written");
        std::thread::sleep(Duration::from_millis(50));
    }
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let stopped = Instant::now();
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    // Between sets: the stop comes within a step or two, not a hang.
    assert!(stopped.elapsed() < Duration::from_secs(30));
    let log: Vec<String> = BufReader::new(child.stderr.take().unwrap())
        .lines()
        .map(Result::unwrap)
        .collect();
    let last = log
        .iter()
        .find(|l| l.contains("stopped by signal"))
        .unwrap_or_else(|| panic!("{log:?}"));
    assert!(last.contains("last pose x"), "{last}");
    // Every set that was started is in the file, each a whole line.
    let text = std::fs::read_to_string(&out_file).unwrap();
    assert!(text.ends_with('\n'));
    for l in text.lines() {
        let r: serde_json::Value = serde_json::from_str(l).unwrap();
        assert_eq!(r["bevloc"]["status"], "ok", "{r}");
    }
}
