//! `bevloc run --config PROFILE`: the firmware-style loop. Start-up opens and allocates
//! everything (profile, map, rig, model, cameras, sockets, buffers) and pins the process;
//! the [`Pipeline`] then takes one frame set at the camera rate, its initial pose, steps the
//! localizer and hands the result to this module's record sink, which sends one record per
//! set, faults included. SIGTERM and SIGINT stop it
//! cleanly between sets, with the sink flushed and the last pose logged.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::Context;
use bevloc_calib::Rig;
use bevloc_capture::{
    CameraConfig, CameraOptions, FrameSet, FrameSource, ReplaySource, StreamSpec, V4l2Source,
};
use bevloc_map::{BLOB_EXTENSION, CompiledMap, HdMap};
use bevloc_runtime::{Pose2, PoseEstimate};

use crate::alloc_count;
use crate::args::RunArgs;
use crate::clock::SystemClock;
use crate::inputs::{BadInput, load_map, load_rig};
use crate::output::Sink;
use crate::pipeline::{Fault, Pipeline, PoseSink};
use crate::pose_in::InitialPoses;
use crate::pose_out::{fault_record, pose_record};
use crate::profile::{OutputProfile, Profile, SourceProfile, load_profile};
use crate::session::{localizer_compiled, open_bundle};

/// The simulated camera source, which the ECU binary does not link: the host tool passes one
/// to [`run`] for profiles with `source.kind = "sim"`.
pub trait SimSource {
    /// The map a localizer fed from the simulator must be given (the simulated world of the
    /// profile's map: it holds the dashes the cameras see).
    fn world(&self, map: HdMap) -> HdMap;
    /// A route of `frames` sets, 1 m apart, seeded, stamped at `rate_hz` (0: 10 Hz stamps).
    fn open(
        &self,
        map: &HdMap,
        rig: &Rig,
        frames: usize,
        seed: u64,
        rate_hz: f64,
    ) -> anyhow::Result<Box<dyn FrameSource>>;
}

/// Runs the loop of the profile in `args`; `sim` serves a simulated source (`None` in the ECU
/// binary, where such a profile is bad input that says where to run it).
pub fn run(args: &RunArgs, sim: Option<&dyn SimSource>) -> anyhow::Result<()> {
    let p = load_profile(&args.config)?;
    if matches!(p.source, SourceProfile::Sim { .. }) && sim.is_none() {
        return Err(BadInput(format!(
            "{}: source.kind = \"sim\": this binary has no simulator (the ECU build does not \
             link it); run the profile with the host tool (`bevloc-host run --config ...`), or \
             record it as a replay folder (`bevloc-host record`) and use source.kind = \"replay\"",
            args.config.display()
        ))
        .into());
    }
    if args.check {
        println!("{}: ok", args.config.display());
        return Ok(());
    }
    // Pinned before any thread starts: the lane worker inherits the mask (and the heap's
    // arenas are set before it allocates).
    crate::affinity::pin(&p.cpus)?;
    crate::heap::prepare(p.memory.heap);
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).context("cannot handle signals")?;
    }
    // Before any session runs: tract reads it when a session first runs on a thread.
    bevloc_infer::kept_packs::set_kept_pack_bytes((p.memory.kept_pack_mib as usize) << 20)
        .map_err(|e| {
            anyhow::anyhow!("{}: key `memory.kept_pack_mib`: {e}", args.config.display())
        })?;
    let (map, compiled) = load_maps(&p, &args.config, sim)?;
    let (rig, _) = load_rig(Some(&p.rig))?;
    let bundle = open_bundle(&p.model)?;
    let mut source = open_source(&p, map.as_ref(), &rig, sim)?;
    drop(map); // the source has what it needs; the loop queries the compiled map only
    let loc = localizer_compiled(&bundle, &rig, compiled, source.streams(), p.threads)?;
    drop(bundle); // the plans are in the localizer; the bundle's graphs are not needed
    crate::heap::settle(p.memory.heap);
    let mut poses = InitialPoses::open(&p.initial_pose)?;
    let mut sink = RecordSink {
        output: &p.output,
        sink: Sink::open(&p.output.sink)?,
        cov: [0.0; 36],
        last: None,
        counts: Counts::default(),
        allocs_at: alloc_count::allocations(),
    };
    // A camera source is paced by its cameras, a replay runs flat out.
    let period = p.source.period();
    log::info!(
        "running: {} cameras, model {}, {} thread(s)",
        source.streams().len(),
        loc.variant(),
        p.threads
    );
    let clock = SystemClock::new();
    let mut localizers = [loc];
    let end = Pipeline::new(&mut localizers, &clock)
        .paced(period)
        .stop_on(&stop)
        .run(source.as_mut(), &mut poses, &mut sink)?;
    sink.sink.flush().context("cannot flush the output")?;
    let why = if end.stopped {
        "stopped by signal"
    } else {
        "source ended"
    };
    let i = end.sets;
    match sink.last {
        Some(p) => log::info!(
            "{why} after {i} sets ({} poses, {} faults, {} late, {} undelivered); last pose x {:.3} m, y {:.3} m, yaw {:.3} deg",
            sink.counts.poses,
            sink.counts.faults,
            end.overruns,
            sink.sink.failed,
            p.x_m,
            p.y_m,
            p.yaw_rad.to_degrees()
        ),
        None => log::info!("{why} after {i} sets; no pose"),
    }
    // The loop went on through the output's failures; the run still says it lost records.
    match sink.sink.failed {
        0 => Ok(()),
        n => Err(anyhow::anyhow!(
            "{n} of {} records could not be delivered to the output (see the warnings above)",
            sink.counts.poses + sink.counts.faults
        )),
    }
}

/// The ECU's sink: one record per set, pose or fault, to stdout, a file or UDP.
struct RecordSink<'a> {
    output: &'a OutputProfile,
    sink: Sink,
    /// The record's covariance, rewritten per pose.
    cov: [f64; 36],
    last: Option<Pose2>,
    counts: Counts,
    /// The allocation counter at the previous record.
    allocs_at: Option<u64>,
}

impl PoseSink for RecordSink<'_> {
    fn pose(
        &mut self,
        index: u64,
        _set: &FrameSet,
        initial: Pose2,
        estimates: &[PoseEstimate],
    ) -> anyhow::Result<()> {
        let allocations = self.allocations_since_last();
        for est in estimates {
            let mut record = pose_record(self.output, index, initial, est, &mut self.cov);
            record.bevloc.allocations = allocations;
            self.sink.send(&record)?;
            self.last = Some(est.world_from_vehicle);
            self.counts.poses += 1;
        }
        Ok(())
    }

    /// A set that is not localized still gets its record: (outcome, age, why); the loop goes
    /// on with the next set.
    fn fault(&mut self, index: u64, set: &FrameSet, fault: Fault) -> anyhow::Result<()> {
        let allocations = self.allocations_since_last();
        let why = fault.why();
        match &fault {
            Fault::Source(_) | Fault::Step { .. } => log::error!("set {index}: {why}"),
            Fault::StaleInitial { age_ms } => {
                log::warn!("set {index}: initial pose is {age_ms:.0} ms old: not localized")
            }
            Fault::NoInitial => {}
        }
        let mut record = fault_record(
            self.output,
            index,
            set.stamp_ns,
            fault.outcome(),
            fault.initial_age_ms(),
            &why,
        );
        record.bevloc.allocations = allocations;
        self.sink.send(&record)?;
        self.counts.faults += 1;
        Ok(())
    }
}

impl RecordSink<'_> {
    /// The process's allocations since the previous record (or since the sink was made).
    fn allocations_since_last(&mut self) -> Option<u64> {
        let now = alloc_count::allocations()?;
        let since = self.allocs_at.map(|then| now - then);
        self.allocs_at = Some(now);
        since
    }
}

#[derive(Default)]
struct Counts {
    poses: u64,
    faults: u64,
}

/// The profile's map: a compiled `.bevmap` is loaded as is (the ECU's way: no XML parser, no
/// compile at start); a Lanelet2 `.osm` is parsed and compiled, and kept for a simulated
/// source, which renders the simulated world of it (the localizer then gets that world too).
fn load_maps(
    p: &Profile,
    config: &Path,
    sim: Option<&dyn SimSource>,
) -> anyhow::Result<(Option<HdMap>, CompiledMap)> {
    let is_blob = p.map.extension().is_some_and(|e| e == BLOB_EXTENSION);
    match (&p.source, sim) {
        (SourceProfile::Sim { .. }, _) if is_blob => Err(BadInput(format!(
            "{}: map = {}: a simulated source renders the Lanelet2 map: give the .osm file",
            config.display(),
            p.map.display()
        ))
        .into()),
        _ if is_blob => {
            let compiled = CompiledMap::load(&p.map).context("cannot load map")?;
            log::info!(
                "map {}: {} elements, compiled ({})",
                compiled.name(),
                compiled.elements().len(),
                p.map.display()
            );
            Ok((None, compiled))
        }
        (SourceProfile::Sim { .. }, Some(sim)) => {
            let world = sim.world(load_map(&p.map)?);
            let compiled = CompiledMap::from_map(&world).context("cannot compile the map")?;
            Ok((Some(world), compiled))
        }
        _ => {
            let map = load_map(&p.map)?;
            let compiled = CompiledMap::from_map(&map).context("cannot compile the map")?;
            Ok((None, compiled))
        }
    }
}

fn open_source(
    p: &Profile,
    map: Option<&HdMap>,
    rig: &Rig,
    sim: Option<&dyn SimSource>,
) -> anyhow::Result<Box<dyn FrameSource>> {
    Ok(match &p.source {
        SourceProfile::Sim {
            frames,
            seed,
            rate_hz,
        } => match (sim, map) {
            (Some(sim), Some(map)) => sim.open(map, rig, *frames, *seed, *rate_hz)?,
            // Refused at the top of `run` and by `load_maps`; kept as an error, not a panic.
            _ => {
                return Err(BadInput(
                    "source.kind = \"sim\" needs the simulator and the .osm map".into(),
                )
                .into());
            }
        },
        SourceProfile::Replay { dir } => Box::new(ReplaySource::open(dir)?),
        SourceProfile::V4l2 {
            cameras,
            tolerance_ms,
            timeout_ms,
        } => {
            let cams: Vec<CameraConfig> = cameras
                .iter()
                .map(|c| CameraConfig {
                    device: c.device.clone(),
                    spec: StreamSpec {
                        camera: c.name.clone(),
                        width: c.width,
                        height: c.height,
                        format: c.format,
                    },
                    fps: c.fps,
                })
                .collect();
            let opts = CameraOptions {
                tolerance_ns: (tolerance_ms * 1e6) as u64,
                timeout: Duration::from_millis(*timeout_ms),
                ..CameraOptions::default()
            };
            // At start a camera that cannot be opened is bad input naming it.
            Box::new(
                V4l2Source::open(&cams, opts)
                    .map_err(|e| BadInput(format!("source.cameras: {e}")))?,
            )
        }
    })
}
