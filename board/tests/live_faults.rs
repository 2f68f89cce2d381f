//! Faults that arrive mid-run, through the live loop: the shipped model's localizer, the
//! pipeline, a camera source whose cameras are scripted (the V4L2 source's loop with another
//! driver), and initial poses over real UDP on the loop's clock. A camera that stops and
//! returns, sends a truncated MJPEG or a frame of another size, or whose stamp jumps back;
//! every camera silent; the pose stream going silent and returning. Each set gets one record
//! with the status the fault calls for, the loop recovers when the fault ends, and a stop
//! requested while a fault is on ends the run cleanly after that set.

#[path = "../../runtime/capture/tests/scripted/mod.rs"]
mod scripted;

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bevloc_board::clock::{Clock, ManualClock};
use bevloc_board::pipeline::{Fault, Pipeline, PoseSink, RunEnd};
use bevloc_board::pose_in::InitialPoses;
use bevloc_board::pose_out::Outcome;
use bevloc_board::profile::InitialPoseProfile;
use bevloc_calib::Rig;
use bevloc_capture::{CameraSource, FrameSet, FrameSource, PixelFormat, StreamSpec};
use bevloc_infer::Bundle;
use bevloc_map::HdMap;
use bevloc_runtime::{CameraFault, Localizer, LocalizerOptions, Pose2, PoseEstimate};
use bevloc_sim::{Perturbation, SimFrameOptions, SimFrameSource, SimPath};
use scripted::{Event, Scripted, configs, quick_options};

/// The camera sent as MJPEG (the others are RGB24), so a truncated JPEG can reach it.
const JPEG_CAM: usize = 3;
/// How far the loop's clock moves per set (a 10 Hz camera).
const PERIOD: Duration = Duration::from_millis(100);
const MAX_AGE_MS: f64 = 150.0;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

struct World {
    bundle: Bundle,
    rig: Rig,
    map: HdMap,
    streams: Vec<StreamSpec>,
    /// Each camera's frame as its stream carries it.
    frames: Vec<Vec<u8>>,
    initial: Pose2,
}

/// One simulated set of the Tokyo route, camera 3 re-encoded as MJPEG.
fn world() -> World {
    let rig = Rig::load(root().join("calib/rigs/nuscenes_like.json")).unwrap();
    let map = bevloc_sim::sim_world(
        &bevloc_map::load_map(
            &root().join("runtime/map/maps/tokyo_tier4/lanelet2_map.osm"),
            &bevloc_map::LoadOptions::default(),
        )
        .unwrap(),
    );
    let mut sim = SimFrameSource::new(
        &map,
        &rig,
        SimFrameOptions {
            seed: 3,
            path: SimPath::Random { frames: 1 },
            perturbation: Perturbation::PAPER,
            period_ns: 100_000_000,
        },
    )
    .unwrap();
    let mut set = FrameSet::new(sim.streams()).unwrap();
    assert!(sim.next_set(&mut set).unwrap());
    let mut streams = sim.streams().to_vec();
    streams[JPEG_CAM].format = PixelFormat::Mjpeg;
    let frames = set
        .slots
        .iter()
        .enumerate()
        .map(|(i, s)| match i {
            JPEG_CAM => jpeg(s.bytes(), s.spec.width, s.spec.height),
            _ => s.bytes().to_vec(),
        })
        .collect();
    World {
        bundle: Bundle::open(&root().join("model/artifacts/edge/f32")).unwrap(),
        rig,
        map,
        streams,
        frames,
        initial: set.initial.unwrap(),
    }
}

fn jpeg(rgb: &[u8], w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode(rgb, w, h, image::ExtendedColorType::Rgb8)
        .unwrap();
    out
}

/// What the sink saw of one set.
#[derive(Debug, Clone, PartialEq)]
struct Seen {
    outcome: Outcome,
    faults: Vec<(u8, CameraFault)>,
}

/// Collects the outcomes; advances the loop's clock one period per set and sends the next
/// set's initial pose over UDP unless the script keeps the stream silent for it.
struct Collect<'a> {
    seen: Vec<Seen>,
    clock: &'a ManualClock,
    tx: UdpSocket,
    to: SocketAddr,
    pose: Pose2,
    udp_silent: std::ops::Range<u64>,
    /// Raises the stop flag when set `n` has its record.
    stop_after: Option<(u64, Rc<AtomicBool>)>,
}

impl Collect<'_> {
    fn next(&mut self, index: u64) {
        self.clock.advance(PERIOD);
        if !self.udp_silent.contains(&(index + 1)) {
            send_pose(&self.tx, self.to, self.pose);
        }
        if let Some((n, flag)) = &self.stop_after
            && *n == index
        {
            flag.store(true, Ordering::Relaxed);
        }
    }
}

impl PoseSink for Collect<'_> {
    fn pose(
        &mut self,
        index: u64,
        _set: &FrameSet,
        _initial: Pose2,
        estimates: &[PoseEstimate],
    ) -> anyhow::Result<()> {
        let est = &estimates[0];
        self.seen.push(Seen {
            outcome: est.status.into(),
            faults: est
                .camera_faults
                .iter()
                .map(|f| (f.camera, f.fault))
                .collect(),
        });
        self.next(index);
        Ok(())
    }

    fn fault(&mut self, index: u64, _set: &FrameSet, fault: Fault) -> anyhow::Result<()> {
        self.seen.push(Seen {
            outcome: fault.outcome(),
            faults: Vec::new(),
        });
        self.next(index);
        Ok(())
    }
}

fn send_pose(tx: &UdpSocket, to: SocketAddr, p: Pose2) {
    let msg = format!(
        r#"{{"x": {}, "y": {}, "yaw_deg": {}}}"#,
        p.x_m,
        p.y_m,
        p.yaw_rad.to_degrees()
    );
    tx.send_to(msg.as_bytes(), to).unwrap();
    // Loopback delivery is immediate in practice; the loop reads without waiting.
    std::thread::sleep(Duration::from_millis(2));
}

/// Runs `sets` sets with `script` applied to the cameras, the pose stream silent for the
/// sets in `udp_silent`, and a stop raised where `stop` says (by the script or the sink).
fn run(
    w: &World,
    sets: usize,
    script: &dyn Fn(&Scripted),
    udp_silent: std::ops::Range<u64>,
    stop: Option<(Option<u64>, Rc<AtomicBool>)>,
) -> (RunEnd, Vec<Seen>, Vec<u32>) {
    let driver = Scripted::new(
        w.streams
            .iter()
            .zip(&w.frames)
            .map(|(s, f)| (s.camera.clone(), f.clone()))
            .collect(),
    );
    script(&driver);
    let mut source =
        CameraSource::with_driver(driver, &configs(&w.streams), quick_options()).unwrap();
    let mut poses = InitialPoses::open(&InitialPoseProfile::Udp {
        bind: "127.0.0.1:0".parse().unwrap(),
        max_age_ms: MAX_AGE_MS,
    })
    .unwrap();
    let InitialPoses::Udp { socket, .. } = &poses else {
        unreachable!()
    };
    let to = socket.local_addr().unwrap();
    let clock = ManualClock::default();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    send_pose(&tx, to, w.initial);
    let mut localizers = [Localizer::new(
        &w.bundle,
        &w.rig,
        &w.map,
        &w.streams,
        LocalizerOptions {
            threads: 2,
            ..LocalizerOptions::default()
        },
    )
    .unwrap()];
    let mut sink = Collect {
        seen: Vec::new(),
        clock: &clock,
        tx,
        to,
        pose: w.initial,
        udp_silent,
        stop_after: stop
            .as_ref()
            .and_then(|(n, f)| n.map(|n| (n, Rc::clone(f)))),
    };
    let never = AtomicBool::new(false);
    let flag: &AtomicBool = stop.as_ref().map_or(&never, |(_, f)| f);
    let mut limited = Limited {
        inner: &mut source,
        left: sets,
    };
    let end = Pipeline::new(&mut localizers, &clock as &dyn Clock)
        .stop_on(flag)
        .run(&mut limited, &mut poses, &mut sink)
        .unwrap();
    (end, sink.seen, source.reopens())
}

/// A live source cut to `left` sets.
struct Limited<'a> {
    inner: &'a mut dyn FrameSource,
    left: usize,
}

impl FrameSource for Limited<'_> {
    fn streams(&self) -> &[StreamSpec] {
        self.inner.streams()
    }

    fn next_set(&mut self, set: &mut FrameSet) -> Result<bool, bevloc_capture::CaptureError> {
        if self.left == 0 {
            return Ok(false);
        }
        self.left -= 1;
        self.inner.next_set(set)
    }
}

fn seen(outcome: Outcome, faults: &[(u8, CameraFault)]) -> Seen {
    Seen {
        outcome,
        faults: faults.to_vec(),
    }
}

/// A JPEG of a quarter the stream's size: a camera that changed its mode.
fn small_jpeg(w: &World) -> Vec<u8> {
    let s = &w.streams[JPEG_CAM];
    let (sw, sh) = (s.width / 4, s.height / 4);
    jpeg(&vec![128u8; (sw * sh * 3) as usize], sw, sh)
}

#[test]
fn each_fault_gets_its_status_and_the_loop_recovers_when_it_ends() {
    let w = world();
    let truncated = w.frames[JPEG_CAM][..w.frames[JPEG_CAM].len() / 3].to_vec();
    let small = small_jpeg(&w);
    let frames = |n: usize| (0..n).map(|_| Event::Frame).collect::<Vec<_>>();
    let script = |d: &Scripted| {
        // Camera 0: unplugged at set 5, its reopen fails at sets 6 and 7 (no grab) and works
        // at set 8. Camera 1: its stamp jumps back at set 4. Camera 3: a truncated JPEG at
        // set 2, a JPEG of another size at set 3. Set 9: every camera silent.
        d.then(0, frames(5));
        d.then(0, [Event::Unplug(2), Event::Frame, Event::Silent]);
        d.then(1, frames(4));
        d.then(1, [Event::StampBack]);
        d.then(1, frames(4));
        d.then(1, [Event::Silent]);
        d.then(JPEG_CAM, frames(2));
        d.then(
            JPEG_CAM,
            [Event::Bytes(truncated.clone()), Event::Bytes(small.clone())],
        );
        d.then(JPEG_CAM, frames(5));
        d.then(JPEG_CAM, [Event::Silent]);
        for cam in [2, 4, 5] {
            d.then(cam, frames(9));
            d.then(cam, [Event::Silent]);
        }
    };
    // Sets 11, 12, 13: no initial pose arrives (the stream is silent).
    let (end, got, reopens) = run(&w, 16, &script, 11..14, None);
    use CameraFault::{Decode, NoFrame};
    use Outcome::{Degraded, Error, Ok, StaleInitial};
    let want = vec![
        seen(Ok, &[]),
        seen(Ok, &[]),
        seen(Degraded, &[(3, Decode)]),
        seen(Degraded, &[(3, Decode)]),
        seen(Degraded, &[(1, NoFrame)]),
        seen(Degraded, &[(0, NoFrame)]),
        seen(Degraded, &[(0, NoFrame)]),
        seen(Degraded, &[(0, NoFrame)]),
        seen(Ok, &[]),
        seen(Error, &[]), // no camera gave a frame
        seen(Ok, &[]),
        seen(Ok, &[]), // the pose of set 10 is 100 ms old: still fresh
        seen(StaleInitial, &[]),
        seen(StaleInitial, &[]),
        seen(Ok, &[]),
        seen(Ok, &[]),
    ];
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(g, w, "set {i}: {got:#?}");
    }
    assert_eq!(got.len(), want.len());
    assert_eq!(
        end,
        RunEnd {
            sets: 16,
            stopped: false,
            overruns: 0
        }
    );
    // Camera 0: two failed reopens, one that worked, one after the silence; the others
    // reopened once, after the silence.
    assert_eq!(reopens, [4, 1, 1, 1, 1, 1]);
}

#[test]
fn a_stop_during_any_fault_ends_the_run_after_that_set() {
    let w = world();
    let truncated = w.frames[JPEG_CAM][..w.frames[JPEG_CAM].len() / 3].to_vec();
    let small = small_jpeg(&w);
    // Each fault starts at set 1 and the stop is raised as it starts (in the camera's grab),
    // or, for the pose stream, when the stale set's record is out.
    let faults: Vec<(&str, Vec<(usize, Event)>, Outcome)> = vec![
        (
            "truncated jpeg",
            vec![(JPEG_CAM, Event::Bytes(truncated))],
            Outcome::Degraded,
        ),
        (
            "jpeg of another size",
            vec![(JPEG_CAM, Event::Bytes(small))],
            Outcome::Degraded,
        ),
        ("stamp back", vec![(1, Event::StampBack)], Outcome::Degraded),
        (
            "unplugged",
            vec![(0, Event::Unplug(1000))],
            Outcome::Degraded,
        ),
        (
            "every camera silent",
            (0..6).map(|c| (c, Event::Silent)).collect(),
            Outcome::Error,
        ),
    ];
    for (name, events, outcome) in faults {
        let flag = Rc::new(AtomicBool::new(false));
        let raise = {
            let flag = Rc::clone(&flag);
            Rc::new(move || flag.store(true, Ordering::Relaxed)) as Rc<dyn Fn()>
        };
        let script = |d: &Scripted| {
            for (i, (cam, e)) in events.iter().enumerate() {
                let mut at = vec![Event::Frame];
                if i == 0 {
                    at.push(Event::Then(Rc::clone(&raise)));
                }
                at.push(e.clone());
                d.then(*cam, at);
            }
        };
        let (end, got, _) = run(&w, 10, &script, 0..0, Some((None, Rc::clone(&flag))));
        assert_eq!((end.sets, end.stopped), (2, true), "{name}: {got:?}");
        assert_eq!(got[1].outcome, outcome, "{name}: {got:?}");
    }
    // The pose stream silent from set 1: set 2 is stale, and the stop raised then ends it.
    let flag = Rc::new(AtomicBool::new(false));
    let (end, got, _) = run(&w, 10, &|_| (), 1..10, Some((Some(2), Rc::clone(&flag))));
    assert_eq!((end.sets, end.stopped), (3, true), "{got:?}");
    assert_eq!(got[2].outcome, Outcome::StaleInitial, "{got:?}");
}
