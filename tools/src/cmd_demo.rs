//! `bevloc-host demo`: a simulated route on the bundled map, rig and model, frame by frame.

use std::time::Instant;

use anyhow::Context;
use std::path::PathBuf;

use bevloc_calib::Rig;
use bevloc_capture::{FrameSet, FrameSource};
use bevloc_map::HdMap;
use bevloc_runtime::{Pose2, PoseEstimate, Status, error_in_vehicle, isometry};
use bevloc_sim::Perturbation;
use bevloc_sim::{SimFrameOptions, SimFrameSource, SimPath};
use serde_json::json;

use crate::cli::{DEFAULT_MAP, DEFAULT_MODEL, DemoArgs};
use bevloc_board::inputs::load_rig;

use crate::overlay::draw_map;
use crate::sim::load_sim_world;
use bevloc_board::clock::SystemClock;
use bevloc_board::machine::cpu_summary;
use bevloc_board::pipeline::{Fault, Pipeline, PoseSink};
use bevloc_board::pose_in::InitialPoses;
use bevloc_board::session::{axes, localizer, mae, open_bundle, quantile, tree_path};

/// Frame period of the simulated cameras (10 Hz, the paper's rate), nanoseconds.
const PERIOD_NS: u64 = 100_000_000;

pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let cpu = cpu_summary();
    let map_path = args.map.clone().unwrap_or_else(|| tree_path(DEFAULT_MAP));
    let model_dir = args
        .model
        .clone()
        .unwrap_or_else(|| tree_path(DEFAULT_MODEL));
    let map = load_sim_world(&map_path)?;
    let (rig, _) = load_rig(args.rig.rig.as_deref())?;
    let bundle = open_bundle(&model_dir)?;
    let mut source = SimFrameSource::new(
        &map,
        &rig,
        SimFrameOptions {
            seed: args.seed,
            path: SimPath::Route {
                frames: args.frames,
                spacing_m: 1.0,
            },
            perturbation: Perturbation::PAPER,
            period_ns: PERIOD_NS,
        },
    )
    .context("cannot set up the simulated route")?;
    let loc = localizer(&bundle, &rig, &map, source.streams(), args.threads)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    println!(
        "bevloc-host demo: {} frames on {}, model {} ({}), {} thread(s)",
        source.len(),
        map.name,
        bundle.manifest.model,
        bundle.manifest.variant,
        args.threads
    );
    println!("cpu: {cpu}");
    println!(
        "frame  status        x (m)      y (m)   yaw (deg) | error lon/lat (m), yaw (deg): refined   [initial]         | ms"
    );
    let front = rig
        .cameras
        .iter()
        .position(|c| c.name == "CAM_FRONT")
        .unwrap_or(0);
    let mut demo = DemoSink {
        args,
        map: &map,
        rig: &rig,
        front,
        started,
        init_err: Vec::new(),
        ref_err: Vec::new(),
        lat: Vec::new(),
        stages: Default::default(),
        constrained: Vec::new(),
        overlays: Vec::new(),
        first_frame_s: None,
    };
    let clock = SystemClock::new();
    let mut localizers = [loc];
    let end = Pipeline::new(&mut localizers, &clock).run(
        &mut source,
        &mut InitialPoses::Source,
        &mut demo,
    )?;
    let i = end.sets as usize;
    let DemoSink {
        init_err,
        ref_err,
        lat,
        stages,
        constrained,
        overlays,
        first_frame_s,
        ..
    } = demo;
    println!();
    println!(
        "| {} frames | longitudinal MAE (m) | lateral MAE (m) | yaw MAE (deg) |",
        i
    );
    println!("|---|---|---|---|");
    let only = |errs: &[[f64; 3]]| -> Vec<[f64; 3]> {
        errs.iter()
            .zip(&constrained)
            .filter(|(_, c)| **c)
            .map(|(e, _)| *e)
            .collect()
    };
    let n_con = constrained.iter().filter(|c| **c).count();
    let (init_con, ref_con) = (only(&init_err), only(&ref_err));
    let con_init = format!("initial, the {n_con} constrained frames");
    let con_ref = format!("refined, the {n_con} constrained frames");
    let mut table = serde_json::Map::new();
    for (name, key, errs) in [
        ("initial", "initial", &init_err),
        ("refined", "refined", &ref_err),
        (con_init.as_str(), "initial_constrained", &init_con),
        (con_ref.as_str(), "refined_constrained", &ref_con),
    ] {
        let [lon, lat, yaw] = axes(errs);
        let [lon, lat, yaw] = [mae(&lon), mae(&lat), mae(&yaw)];
        println!("| {name} | {lon:.3} | {lat:.3} | {yaw:.3} |");
        table.insert(
            key.into(),
            json!({"longitudinal_m": lon, "lateral_m": lat, "yaw_deg": yaw}),
        );
    }
    println!(
        "\n{} of {i} frames unconstrained (no map element within the BEV range: initial pose passed through)",
        i - n_con
    );
    let (p50, p99) = (quantile(&lat, 0.5), quantile(&lat, 0.99));
    println!(
        "latency per step: p50 {p50:.1} ms, p99 {p99:.1} ms (threads {}, unpinned; wall time, includes no rendering; {cpu})",
        args.threads
    );
    let stage_p50 = stages.each_ref().map(|s| quantile(s, 0.5));
    println!(
        "stage p50: preprocess {:.1} ms, trunk {:.1} ms, map {:.1} ms, head {:.1} ms",
        stage_p50[0], stage_p50[1], stage_p50[2], stage_p50[3]
    );
    let rss_mib = peak_rss_kib().map(|kb| kb as f64 / 1024.0);
    if let Some(mib) = rss_mib {
        println!("peak RSS: {mib:.1} MiB (VmHWM, whole process: map, renderer, model, buffers)");
    }
    let total_s = started.elapsed().as_secs_f64();
    println!(
        "time: first frame printed after {:.1} s, summary after {total_s:.1} s (from the start of the process)",
        first_frame_s.unwrap_or(total_s)
    );
    let summary = json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "cpu": cpu, "frames": i, "constrained_frames": n_con, "seed": args.seed,
        "threads": args.threads, "model": bundle.manifest.model, "variant": bundle.manifest.variant,
        "mae": table,
        "latency_ms": {"p50": p50, "p99": p99},
        "stage_p50_ms": {
            "preprocess": stage_p50[0], "trunk": stage_p50[1],
            "map": stage_p50[2], "head": stage_p50[3],
        },
        "peak_rss_mib": rss_mib,
        "first_frame_s": first_frame_s, "total_s": total_s,
    });
    let path = args.out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    println!("summary: {}", path.display());
    for p in &overlays {
        println!(
            "overlay (red: map at the initial pose, green: at the refined pose): {}",
            p.display()
        );
    }
    Ok(())
}

/// The demo's sink: a table row per frame, an overlay every `overlay_every` frames, and the
/// errors and latencies the summary is made of. A set that cannot be localized ends the demo.
struct DemoSink<'a> {
    args: &'a DemoArgs,
    map: &'a HdMap,
    rig: &'a Rig,
    /// The camera the overlays are drawn on (CAM_FRONT, else the first).
    front: usize,
    started: Instant,
    /// Per frame: initial and refined errors (lon m, lat m, yaw rad), step latency, the
    /// stage latencies (preprocess, trunk, map, head) and whether the map constrained it.
    init_err: Vec<[f64; 3]>,
    ref_err: Vec<[f64; 3]>,
    lat: Vec<f64>,
    stages: [Vec<f64>; 4],
    constrained: Vec<bool>,
    overlays: Vec<PathBuf>,
    first_frame_s: Option<f64>,
}

impl PoseSink for DemoSink<'_> {
    fn pose(
        &mut self,
        index: u64,
        set: &FrameSet,
        initial: Pose2,
        estimates: &[PoseEstimate],
    ) -> anyhow::Result<()> {
        let (Some(truth), [est]) = (set.truth, estimates) else {
            anyhow::bail!("simulated set {index} has no true pose");
        };
        let refined = est.world_from_vehicle;
        let e0 = error_in_vehicle(initial, truth);
        let e1 = error_in_vehicle(refined, truth);
        self.constrained.push(est.status != Status::Unconstrained);
        self.init_err.push(e0);
        self.ref_err.push(e1);
        self.lat.push(est.latency.total_ms);
        let l = &est.latency;
        for (v, x) in self
            .stages
            .iter_mut()
            .zip([l.preprocess_ms, l.trunk_ms, l.map_ms, l.head_ms])
        {
            v.push(x);
        }
        let status = match est.status {
            Status::Ok => "ok",
            Status::Degraded => "degraded",
            Status::Unconstrained => "unconstrained",
        };
        println!(
            "{index:5}  {status:<13} {:9.2} {:9.2} {:9.2} | {:+6.2} {:+6.2} {:+6.2}   [{:+6.2} {:+6.2} {:+6.2}] | {:6.1}",
            refined.x_m,
            refined.y_m,
            refined.yaw_rad.to_degrees(),
            e1[0],
            e1[1],
            e1[2].to_degrees(),
            e0[0],
            e0[1],
            e0[2].to_degrees(),
            est.latency.total_ms
        );
        self.first_frame_s
            .get_or_insert(self.started.elapsed().as_secs_f64());
        let every = self.args.overlay_every as u64;
        if every > 0 && index.is_multiple_of(every) {
            let cam = &self.rig.cameras[self.front];
            let mut rgb = set.slots[self.front].bytes().to_vec();
            let map = self.map;
            draw_map(&mut rgb, cam, map, &isometry(initial), [255, 60, 40], 40.0);
            draw_map(&mut rgb, cam, map, &isometry(refined), [40, 255, 80], 40.0);
            let path = self.args.out.join(format!("overlay_{index:03}.png"));
            image::save_buffer(&path, &rgb, cam.width, cam.height, image::ColorType::Rgb8)
                .with_context(|| format!("cannot write {}", path.display()))?;
            self.overlays.push(path);
        }
        Ok(())
    }

    fn fault(&mut self, index: u64, _set: &FrameSet, fault: Fault) -> anyhow::Result<()> {
        Err(fault.into_error(format!("frame {index}")))
    }
}

/// The process's peak resident set (Linux `VmHWM`), KiB.
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}
