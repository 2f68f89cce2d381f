//! The board profile (TOML) of `bevloc run`: what the loop reads, where the initial pose comes
//! from and where poses go. Every check names the key at fault; relative paths are relative to
//! the profile's folder. The shipped profiles are in `board/profiles/`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use bevloc_capture::PixelFormat;
use serde::Deserialize;

use crate::heap::HeapPolicy;
use crate::inputs::BadInput;

/// A board profile, checked.
#[derive(Debug, Clone)]
pub struct Profile {
    /// A Lanelet2 `.osm` map (parsed and compiled at start) or a compiled `.bevmap` file
    /// (`bevloc-host map --compile`: loaded as is, no XML on the car).
    pub map: PathBuf,
    pub rig: PathBuf,
    pub model: PathBuf,
    /// Threads of the localizer (1 or 2: the main thread and the lane worker).
    pub threads: usize,
    /// CPU cores the process is pinned to before any thread starts (the lane worker inherits
    /// them); empty: not pinned. Whether the cores exist is checked when pinning.
    pub cpus: Vec<usize>,
    pub source: SourceProfile,
    pub initial_pose: InitialPoseProfile,
    pub output: OutputProfile,
    pub memory: MemoryProfile,
}

/// How the loop holds its memory (profile table `[memory]`; board/README, "Memory against
/// step time").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemoryProfile {
    /// MiB of packed matmul operands each tract session keeps between steps
    /// (`TRACT_KEPT_PACK_BYTES`; the environment variable still wins). tract's 64 by default;
    /// 0 frees 44 MB of the decoder's, at no cost in step time on a pinned heap.
    pub kept_pack_mib: u64,
    /// The C allocator's policy after start-up (by default its own).
    pub heap: HeapPolicy,
}

impl Default for MemoryProfile {
    /// What the loop did before the table existed. The smaller footprint (`kept_pack_mib =
    /// 0`, `heap = "pinned"`) is a profile's choice until a long soak has shown its held heap
    /// flat (board/README, "Memory against step time").
    fn default() -> Self {
        MemoryProfile {
            kept_pack_mib: 64,
            heap: HeapPolicy::System,
        }
    }
}

/// Largest `memory.kept_pack_mib`: tract's own default is 64; beyond a few hundred is a typo.
pub const MAX_KEPT_PACK_MIB: u64 = 1024;

/// Where frames come from.
#[derive(Debug, Clone)]
pub enum SourceProfile {
    /// Simulated route with ground truth and perturbed initial poses.
    Sim {
        frames: usize,
        seed: u64,
        /// Sets per second the loop is paced at (the simulated camera rate); 0: as fast as
        /// the step allows.
        rate_hz: f64,
    },
    /// A recorded folder (bevloc-capture's replay format).
    Replay { dir: PathBuf },
    /// V4L2 devices, one per rig camera, in rig order.
    V4l2 {
        cameras: Vec<CameraProfile>,
        /// Largest spread of the cameras' stamps within a set, milliseconds.
        tolerance_ms: f64,
        /// How long to wait for one camera's frame, milliseconds.
        timeout_ms: u64,
    },
}

/// Fastest simulated camera a profile may ask for, sets per second.
pub const MAX_RATE_HZ: f64 = 1000.0;
/// Slowest nonzero simulated camera: one set every 100 s. Below it the period would not be a
/// pace but a stall (and near zero, not a time at all).
pub const MIN_RATE_HZ: f64 = 0.01;
/// Oldest an initial pose may be and still be used: one hour. A longer `max_age_ms` is a typo,
/// not a tolerance (and past about 1.8e19 ms it is no longer a time the loop can hold).
pub const MAX_POSE_AGE_MS: f64 = 3_600_000.0;

impl SourceProfile {
    /// The loop's pace: one set per period for a simulated camera with a rate; `None` for a
    /// camera source (paced by its cameras), a replay or a rate of 0 (as fast as the step
    /// allows). `check_values` keeps the rate inside `MIN_RATE_HZ..=MAX_RATE_HZ`, so the
    /// period is always a time.
    pub fn period(&self) -> Option<Duration> {
        match *self {
            SourceProfile::Sim { rate_hz, .. } if rate_hz > 0.0 => {
                Duration::try_from_secs_f64(1.0 / rate_hz).ok()
            }
            _ => None,
        }
    }
}

fn default_tolerance_ms() -> f64 {
    bevloc_capture::DEFAULT_TOLERANCE_NS as f64 / 1e6
}

fn default_timeout_ms() -> u64 {
    200
}

/// One V4L2 camera.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraProfile {
    /// The rig camera it is (its name in the rig file).
    pub name: String,
    pub device: PathBuf,
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    /// Frame rate to request; absent: the device's.
    pub fps: Option<u32>,
}

/// Where each set's initial pose comes from.
#[derive(Debug, Clone)]
pub enum InitialPoseProfile {
    /// The frame source's own (the simulator's perturbed pose, a replay's recorded one).
    Source,
    /// One pose for every set: metres, metres, degrees.
    Fixed { x: f64, y: f64, yaw_deg: f64 },
    /// JSON lines `{"stamp_ns", "x", "y", "yaw_deg"}` in stamp order; each set takes the
    /// newest pose at or before its stamp.
    File { path: PathBuf, max_age_ms: f64 },
    /// The same JSON objects, one per UDP datagram (GNSS/odometry fusion); each set takes the
    /// newest one received.
    Udp { bind: SocketAddr, max_age_ms: f64 },
}

impl InitialPoseProfile {
    /// How old a pose from a file or the UDP stream may be; `None` for the other kinds.
    /// `check_values` keeps `max_age_ms` inside `(0, MAX_POSE_AGE_MS]`.
    pub fn max_age(&self) -> Option<Duration> {
        match *self {
            InitialPoseProfile::File { max_age_ms, .. }
            | InitialPoseProfile::Udp { max_age_ms, .. } => {
                Duration::try_from_secs_f64(max_age_ms / 1e3).ok()
            }
            _ => None,
        }
    }
}

/// An initial pose older than this (by stamp for a file, by arrival for UDP) is stale.
fn default_max_age_ms() -> f64 {
    200.0
}

/// Where poses go, and how they are labelled.
#[derive(Debug, Clone)]
pub struct OutputProfile {
    pub sink: SinkProfile,
    /// The ROS frame id of the output poses.
    pub frame_id: String,
    /// One-sigma error of a refined pose in the vehicle frame, for the covariance when the
    /// bundle's head has no sigma output: the fallback. A head that outputs `sigma` gives the
    /// covariance of a refined pose per frame instead (`pose_out::pose_covariance`).
    pub sigma: Sigma,
    /// One-sigma error of the initial pose, the covariance of an unconstrained pose.
    pub initial_sigma: Sigma,
}

impl Default for OutputProfile {
    fn default() -> Self {
        OutputProfile {
            sink: SinkProfile::Stdout,
            frame_id: default_frame_id(),
            sigma: Sigma::refined_default(),
            initial_sigma: Sigma::initial_default(),
        }
    }
}

fn default_frame_id() -> String {
    "map".into()
}

/// Per-axis standard deviations in the vehicle frame.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sigma {
    pub longitudinal_m: f64,
    pub lateral_m: f64,
    pub yaw_deg: f64,
}

impl Sigma {
    /// From the shipped edge model's measured errors (its evaluation on 1,000 Tokyo pairs,
    /// model/artifacts/edge/f32/metrics.json: MAE 0.989 m longitudinal, 0.322 m lateral,
    /// 0.694 deg yaw), as the sigma of a normal error with that MAE (sigma = MAE * sqrt(pi / 2)).
    pub fn refined_default() -> Sigma {
        let k = (std::f64::consts::PI / 2.0).sqrt();
        Sigma {
            longitudinal_m: 0.989 * k,
            lateral_m: 0.322 * k,
            yaw_deg: 0.694 * k,
        }
    }

    /// The paper's initial error, uniform in ±2 m, ±1 m, ±2 deg: sigma = half-width / sqrt(3).
    pub fn initial_default() -> Sigma {
        let k = 3f64.sqrt();
        Sigma {
            longitudinal_m: 2.0 / k,
            lateral_m: 1.0 / k,
            yaw_deg: 2.0 / k,
        }
    }
}

/// The output sink.
#[derive(Debug, Clone)]
pub enum SinkProfile {
    /// JSON lines on standard output.
    Stdout,
    /// JSON lines appended to a file, flushed per line.
    File { path: PathBuf },
    /// One JSON object per UDP datagram.
    Udp { to: SocketAddr },
}

/// Largest image side a camera may ask for: beyond any automotive camera, and a typo guard.
const MAX_SIDE: u32 = 8192;

/// A bad value at a key of the profile file.
fn bad_key(file: &Path, key: &str, why: impl std::fmt::Display) -> anyhow::Error {
    BadInput(format!("{}: key `{key}`: {why}", file.display())).into()
}

/// The profile as written. Tagged tables are flat structs with a `kind` here, not serde's
/// internally tagged enums: those buffer their fields and lose the key and line of a bad
/// value, which toml otherwise reports. [`Profile::parse`] turns them into the typed form.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProfile {
    map: PathBuf,
    rig: PathBuf,
    model: PathBuf,
    threads: Option<usize>,
    #[serde(default)]
    cpus: Vec<usize>,
    source: RawSource,
    initial_pose: Option<RawInitialPose>,
    output: Option<RawOutput>,
    memory: Option<RawMemory>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMemory {
    kept_pack_mib: Option<u64>,
    heap: Option<HeapPolicy>,
}

fn memory(file: &Path, r: Option<RawMemory>) -> anyhow::Result<MemoryProfile> {
    let d = MemoryProfile::default();
    let Some(r) = r else { return Ok(d) };
    let kept_pack_mib = r.kept_pack_mib.unwrap_or(d.kept_pack_mib);
    if kept_pack_mib > MAX_KEPT_PACK_MIB {
        return Err(bad_key(
            file,
            "memory.kept_pack_mib",
            format!("{kept_pack_mib} MiB is more than {MAX_KEPT_PACK_MIB}"),
        ));
    }
    let heap = r.heap.unwrap_or(d.heap);
    Ok(MemoryProfile {
        kept_pack_mib,
        heap,
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
enum SourceKind {
    Sim,
    Replay,
    V4l2,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSource {
    kind: SourceKind,
    frames: Option<usize>,
    seed: Option<u64>,
    rate_hz: Option<f64>,
    dir: Option<PathBuf>,
    cameras: Option<Vec<CameraProfile>>,
    tolerance_ms: Option<f64>,
    timeout_ms: Option<u64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
enum InitialKind {
    Source,
    Fixed,
    File,
    Udp,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInitialPose {
    kind: InitialKind,
    x: Option<f64>,
    y: Option<f64>,
    yaw_deg: Option<f64>,
    path: Option<PathBuf>,
    bind: Option<SocketAddr>,
    max_age_ms: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOutput {
    sink: Option<RawSink>,
    frame_id: Option<String>,
    sigma: Option<Sigma>,
    initial_sigma: Option<Sigma>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
enum SinkKind {
    Stdout,
    File,
    Udp,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSink {
    kind: SinkKind,
    path: Option<PathBuf>,
    to: Option<SocketAddr>,
}

/// Checks a tagged table's keys against its kind: what the kind needs is there (else the key
/// is named as missing), what it does not take is absent (named as not a key of that kind).
struct Keys<'a> {
    file: &'a Path,
    table: &'a str,
    kind: &'a str,
}

impl Keys<'_> {
    fn need<T>(&self, key: &str, v: Option<T>) -> anyhow::Result<T> {
        v.ok_or_else(|| {
            bad_key(
                self.file,
                &format!("{}.{key}", self.table),
                format!("missing (a `{}` {} needs it)", self.kind, self.table),
            )
        })
    }

    /// Refuses each `(key, present)` that is present.
    fn refuse(&self, keys: &[(&str, bool)]) -> anyhow::Result<()> {
        match keys.iter().find(|(_, present)| *present) {
            Some((key, _)) => Err(bad_key(
                self.file,
                &format!("{}.{key}", self.table),
                format!("not a key of a `{}` {}", self.kind, self.table),
            )),
            None => Ok(()),
        }
    }
}

fn source(file: &Path, r: RawSource) -> anyhow::Result<SourceProfile> {
    let kind = match r.kind {
        SourceKind::Sim => "sim",
        SourceKind::Replay => "replay",
        SourceKind::V4l2 => "v4l2",
    };
    let k = Keys {
        file,
        table: "source",
        kind,
    };
    // The keys each kind owns; a kind refuses the others' keys.
    let sim = [
        ("frames", r.frames.is_some()),
        ("seed", r.seed.is_some()),
        ("rate_hz", r.rate_hz.is_some()),
    ];
    let dir = ("dir", r.dir.is_some());
    let v4l2 = [
        ("cameras", r.cameras.is_some()),
        ("tolerance_ms", r.tolerance_ms.is_some()),
        ("timeout_ms", r.timeout_ms.is_some()),
    ];
    Ok(match r.kind {
        SourceKind::Sim => {
            k.refuse(&[dir])?;
            k.refuse(&v4l2)?;
            SourceProfile::Sim {
                frames: k.need("frames", r.frames)?,
                seed: r.seed.unwrap_or(0),
                rate_hz: r.rate_hz.unwrap_or(0.0),
            }
        }
        SourceKind::Replay => {
            k.refuse(&sim)?;
            k.refuse(&v4l2)?;
            SourceProfile::Replay {
                dir: k.need("dir", r.dir)?,
            }
        }
        SourceKind::V4l2 => {
            k.refuse(&sim)?;
            k.refuse(&[dir])?;
            SourceProfile::V4l2 {
                cameras: k.need("cameras", r.cameras)?,
                tolerance_ms: r.tolerance_ms.unwrap_or_else(default_tolerance_ms),
                timeout_ms: r.timeout_ms.unwrap_or_else(default_timeout_ms),
            }
        }
    })
}

fn initial_pose(file: &Path, r: Option<RawInitialPose>) -> anyhow::Result<InitialPoseProfile> {
    let Some(r) = r else {
        return Ok(InitialPoseProfile::Source);
    };
    let kind = match r.kind {
        InitialKind::Source => "source",
        InitialKind::Fixed => "fixed",
        InitialKind::File => "file",
        InitialKind::Udp => "udp",
    };
    let k = Keys {
        file,
        table: "initial_pose",
        kind,
    };
    let pose = [
        ("x", r.x.is_some()),
        ("y", r.y.is_some()),
        ("yaw_deg", r.yaw_deg.is_some()),
    ];
    let (path, bind, age) = (
        ("path", r.path.is_some()),
        ("bind", r.bind.is_some()),
        ("max_age_ms", r.max_age_ms.is_some()),
    );
    Ok(match r.kind {
        InitialKind::Source => {
            k.refuse(&pose)?;
            k.refuse(&[path, bind, age])?;
            InitialPoseProfile::Source
        }
        InitialKind::Fixed => {
            k.refuse(&[path, bind, age])?;
            InitialPoseProfile::Fixed {
                x: k.need("x", r.x)?,
                y: k.need("y", r.y)?,
                yaw_deg: k.need("yaw_deg", r.yaw_deg)?,
            }
        }
        InitialKind::File => {
            k.refuse(&pose)?;
            k.refuse(&[bind])?;
            InitialPoseProfile::File {
                path: k.need("path", r.path)?,
                max_age_ms: r.max_age_ms.unwrap_or_else(default_max_age_ms),
            }
        }
        InitialKind::Udp => {
            k.refuse(&pose)?;
            k.refuse(&[path])?;
            InitialPoseProfile::Udp {
                bind: k.need("bind", r.bind)?,
                max_age_ms: r.max_age_ms.unwrap_or_else(default_max_age_ms),
            }
        }
    })
}

fn output(file: &Path, r: Option<RawOutput>) -> anyhow::Result<OutputProfile> {
    let Some(r) = r else {
        return Ok(OutputProfile::default());
    };
    let sink = match r.sink {
        None => SinkProfile::Stdout,
        Some(s) => {
            let kind = match s.kind {
                SinkKind::Stdout => "stdout",
                SinkKind::File => "file",
                SinkKind::Udp => "udp",
            };
            let k = Keys {
                file,
                table: "output.sink",
                kind,
            };
            let (path, to) = (("path", s.path.is_some()), ("to", s.to.is_some()));
            match s.kind {
                SinkKind::Stdout => {
                    k.refuse(&[path, to])?;
                    SinkProfile::Stdout
                }
                SinkKind::File => {
                    k.refuse(&[to])?;
                    SinkProfile::File {
                        path: k.need("path", s.path)?,
                    }
                }
                SinkKind::Udp => {
                    k.refuse(&[path])?;
                    SinkProfile::Udp {
                        to: k.need("to", s.to)?,
                    }
                }
            }
        }
    };
    Ok(OutputProfile {
        sink,
        frame_id: r.frame_id.unwrap_or_else(default_frame_id),
        sigma: r.sigma.unwrap_or_else(Sigma::refined_default),
        initial_sigma: r.initial_sigma.unwrap_or_else(Sigma::initial_default),
    })
}

impl Profile {
    /// Parses a profile and checks its values, not whether its files exist (see
    /// [`load_profile`]); relative paths are made relative to `file`'s folder.
    pub fn parse(file: &Path, text: &str) -> anyhow::Result<Profile> {
        // toml names the key of a syntax, type or unknown-key error, with the line.
        let raw: RawProfile = toml::from_str(text)
            .map_err(|e| BadInput(format!("{}: {}", file.display(), e.to_string().trim())))?;
        let mut p = Profile {
            map: raw.map,
            rig: raw.rig,
            model: raw.model,
            threads: raw.threads.unwrap_or(2),
            cpus: raw.cpus,
            source: source(file, raw.source)?,
            initial_pose: initial_pose(file, raw.initial_pose)?,
            output: output(file, raw.output)?,
            memory: memory(file, raw.memory)?,
        };
        let base = file.parent().unwrap_or(Path::new("."));
        for path in p.paths_mut() {
            if path.is_relative() {
                *path = base.join(&*path);
            }
        }
        p.check_values(file)?;
        Ok(p)
    }

    fn paths_mut(&mut self) -> Vec<&mut PathBuf> {
        let mut v = vec![&mut self.map, &mut self.rig, &mut self.model];
        if let SourceProfile::Replay { dir } = &mut self.source {
            v.push(dir);
        }
        if let InitialPoseProfile::File { path, .. } = &mut self.initial_pose {
            v.push(path);
        }
        if let SinkProfile::File { path } = &mut self.output.sink {
            v.push(path);
        }
        v
    }

    /// The files the profile reads, by key.
    pub fn inputs(&self) -> Vec<(String, &Path)> {
        let mut v: Vec<(String, &Path)> = vec![
            ("map".into(), &self.map),
            ("rig".into(), &self.rig),
            ("model".into(), &self.model),
        ];
        match &self.source {
            SourceProfile::Replay { dir } => v.push(("source.dir".into(), dir)),
            SourceProfile::V4l2 { cameras, .. } => {
                for (i, c) in cameras.iter().enumerate() {
                    v.push((format!("source.cameras[{i}].device"), &c.device));
                }
            }
            SourceProfile::Sim { .. } => {}
        }
        if let InitialPoseProfile::File { path, .. } = &self.initial_pose {
            v.push(("initial_pose.path".into(), path));
        }
        v
    }

    fn check_values(&self, file: &Path) -> anyhow::Result<()> {
        if !(1..=2).contains(&self.threads) {
            return Err(bad_key(
                file,
                "threads",
                format!("must be 1 or 2, got {}", self.threads),
            ));
        }
        for (i, &c) in self.cpus.iter().enumerate() {
            if c >= 1024 {
                return Err(bad_key(
                    file,
                    &format!("cpus[{i}]"),
                    format!("core {c} is not a CPU"),
                ));
            }
            if self.cpus[..i].contains(&c) {
                return Err(bad_key(
                    file,
                    &format!("cpus[{i}]"),
                    format!("core {c} is listed twice"),
                ));
            }
        }
        match &self.source {
            SourceProfile::Sim {
                frames, rate_hz, ..
            } => {
                if *frames == 0 {
                    return Err(bad_key(file, "source.frames", "must be at least 1"));
                }
                if !(*rate_hz == 0.0 || (MIN_RATE_HZ..=MAX_RATE_HZ).contains(rate_hz)) {
                    return Err(bad_key(
                        file,
                        "source.rate_hz",
                        format!(
                            "{rate_hz} is not a camera rate (0: unpaced, or \
                             {MIN_RATE_HZ}..={MAX_RATE_HZ} sets per second)"
                        ),
                    ));
                }
            }
            SourceProfile::Replay { .. } => {}
            SourceProfile::V4l2 {
                cameras,
                tolerance_ms,
                timeout_ms,
            } => {
                if cameras.is_empty() {
                    return Err(bad_key(file, "source.cameras", "names no camera"));
                }
                if cameras.len() > bevloc_capture::MAX_CAMS {
                    return Err(bad_key(
                        file,
                        "source.cameras",
                        format!(
                            "{} cameras, at most {}",
                            cameras.len(),
                            bevloc_capture::MAX_CAMS
                        ),
                    ));
                }
                for (i, c) in cameras.iter().enumerate() {
                    check_camera(file, i, c, &cameras[..i])?;
                }
                if !(tolerance_ms.is_finite() && *tolerance_ms > 0.0) {
                    return Err(bad_key(
                        file,
                        "source.tolerance_ms",
                        "must be a positive time",
                    ));
                }
                if *timeout_ms == 0 {
                    return Err(bad_key(file, "source.timeout_ms", "must be at least 1"));
                }
            }
        }
        match &self.initial_pose {
            InitialPoseProfile::Fixed { x, y, yaw_deg } => {
                for (k, v) in [("x", x), ("y", y), ("yaw_deg", yaw_deg)] {
                    if !v.is_finite() {
                        return Err(bad_key(
                            file,
                            &format!("initial_pose.{k}"),
                            "must be finite",
                        ));
                    }
                }
            }
            InitialPoseProfile::File { max_age_ms, .. }
            | InitialPoseProfile::Udp { max_age_ms, .. } => {
                if !(*max_age_ms > 0.0 && *max_age_ms <= MAX_POSE_AGE_MS) {
                    return Err(bad_key(
                        file,
                        "initial_pose.max_age_ms",
                        format!(
                            "{max_age_ms} must be a positive time of at most {MAX_POSE_AGE_MS} \
                             (one hour)"
                        ),
                    ));
                }
            }
            InitialPoseProfile::Source => {}
        }
        for (key, s) in [
            ("output.sigma", &self.output.sigma),
            ("output.initial_sigma", &self.output.initial_sigma),
        ] {
            for (k, v) in [
                ("longitudinal_m", s.longitudinal_m),
                ("lateral_m", s.lateral_m),
                ("yaw_deg", s.yaw_deg),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(bad_key(
                        file,
                        &format!("{key}.{k}"),
                        format!("{v} is not a standard deviation"),
                    ));
                }
            }
        }
        if self.output.frame_id.trim().is_empty() {
            return Err(bad_key(file, "output.frame_id", "is empty"));
        }
        Ok(())
    }
}

/// A camera's resolution and format must be one a sensor can give and the format can carry.
fn check_camera(
    file: &Path,
    i: usize,
    c: &CameraProfile,
    before: &[CameraProfile],
) -> anyhow::Result<()> {
    let key = |k: &str| format!("source.cameras[{i}].{k}");
    for (k, side) in [("width", c.width), ("height", c.height)] {
        if side == 0 || side > MAX_SIDE {
            return Err(bad_key(
                file,
                &key(k),
                format!("{side} is not an image side (1..={MAX_SIDE})"),
            ));
        }
    }
    if c.format == PixelFormat::Yuyv && c.width % 2 == 1 {
        return Err(bad_key(
            file,
            &key("width"),
            format!("yuyv needs an even width, got {}", c.width),
        ));
    }
    if c.fps == Some(0) {
        return Err(bad_key(file, &key("fps"), "must be at least 1"));
    }
    // A device node is named from the root: joined to the profile's folder (as the files
    // are) "dev/video0" would name a file beside the profile, and left as it is it would be
    // opened from wherever the binary was started. Either way a typo, so refused.
    if !c.device.is_absolute() {
        return Err(bad_key(
            file,
            &key("device"),
            format!(
                "{:?} is not an absolute path (a device node: /dev/videoN or /dev/v4l/by-path/...)",
                c.device.display().to_string()
            ),
        ));
    }
    if let Some(j) = before.iter().position(|o| o.name == c.name) {
        return Err(bad_key(
            file,
            &key("name"),
            format!("{:?} is also camera {j}", c.name),
        ));
    }
    if let Some(j) = before.iter().position(|o| o.device == c.device) {
        return Err(bad_key(
            file,
            &key("device"),
            format!("{} is also camera {j}'s", c.device.display()),
        ));
    }
    Ok(())
}

/// Reads a profile, checks its values and that every file it reads exists (named by key).
pub fn load_profile(path: &Path) -> anyhow::Result<Profile> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| BadInput(format!("{}: cannot read: {e}", path.display())))?;
    let p = Profile::parse(path, &text)?;
    for (key, file) in p.inputs() {
        if !file.exists() {
            return Err(bad_key(
                path,
                &key,
                format!("{} does not exist", file.display()),
            ));
        }
    }
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Profile, String> {
        Profile::parse(Path::new("/b/p.toml"), text).map_err(|e| e.to_string())
    }

    const HEAD: &str = "map = \"m.osm\"\nrig = \"r.json\"\nmodel = \"f32\"\n";

    fn v4l2(cam: &str) -> String {
        format!("{HEAD}[source]\nkind = \"v4l2\"\n[[source.cameras]]\n{cam}\n")
    }

    #[test]
    fn relative_paths_follow_the_profile_and_defaults_are_sane() {
        let p = parse(&format!(
            "{HEAD}[source]\nkind = \"sim\"\nframes = 3\nseed = 1\n"
        ))
        .unwrap();
        assert_eq!(p.map, Path::new("/b/m.osm"));
        assert_eq!(p.threads, 2);
        assert!(matches!(p.initial_pose, InitialPoseProfile::Source));
        assert!(matches!(p.output.sink, SinkProfile::Stdout));
        assert_eq!(p.output.frame_id, "map");
        assert!((p.output.initial_sigma.lateral_m - 0.577).abs() < 1e-3);
    }

    #[test]
    fn memory_defaults_to_tracts_kept_packs_on_the_system_heap_and_bad_values_name_their_key() {
        let sim = "[source]\nkind = \"sim\"\nframes = 3\nseed = 1\n";
        assert_eq!(
            parse(&format!("{HEAD}{sim}")).unwrap().memory,
            MemoryProfile::default()
        );
        assert_eq!(MemoryProfile::default().kept_pack_mib, 64);
        assert_eq!(MemoryProfile::default().heap, HeapPolicy::System);
        let p = parse(&format!(
            "{HEAD}{sim}[memory]\nkept_pack_mib = 0\nheap = \"pinned\"\n"
        ))
        .unwrap();
        assert_eq!(p.memory.kept_pack_mib, 0);
        assert_eq!(p.memory.heap, HeapPolicy::Pinned);
        // Half the table takes the other half's default.
        let p = parse(&format!("{HEAD}{sim}[memory]\nheap = \"pinned\"\n")).unwrap();
        assert_eq!(p.memory.kept_pack_mib, 64);
        let e = parse(&format!("{HEAD}{sim}[memory]\nkept_pack_mib = 4096\n")).unwrap_err();
        assert!(e.contains("key `memory.kept_pack_mib`"), "{e}");
        let e = parse(&format!("{HEAD}{sim}[memory]\nheap = \"jemalloc\"\n")).unwrap_err();
        assert!(
            e.contains("heap = \"jemalloc\"") && e.contains("unknown variant"),
            "{e}"
        );
        let e = parse(&format!("{HEAD}{sim}[memory]\narenas = 1\n")).unwrap_err();
        assert!(e.contains("arenas"), "{e}");
    }

    #[test]
    fn impossible_cameras_name_their_key() {
        let ok = "name = \"CAM_FRONT\"\ndevice = \"/dev/video0\"\nformat = \"yuyv\"\nwidth = 1600\nheight = 900";
        assert!(parse(&v4l2(ok)).is_ok());
        let e = parse(&v4l2(&ok.replace("1600", "0"))).unwrap_err();
        assert!(e.contains("key `source.cameras[0].width`"), "{e}");
        let e = parse(&v4l2(&ok.replace("1600", "1601"))).unwrap_err();
        assert!(e.contains("even width"), "{e}");
        let e = parse(&v4l2(&ok.replace("900", "100000"))).unwrap_err();
        assert!(e.contains("cameras[0].height"), "{e}");
        // toml shows the line of the bad value.
        let e = parse(&v4l2(&ok.replace("yuyv", "nv12"))).unwrap_err();
        assert!(
            e.contains("format = \"nv12\"") && e.contains("unknown variant"),
            "{e}"
        );
        let twice = format!(
            "{ok}\n[[source.cameras]]\n{}",
            ok.replace("CAM_FRONT", "CAM_BACK")
        );
        let e = parse(&v4l2(&twice)).unwrap_err();
        assert!(
            e.contains("cameras[1].device") && e.contains("camera 0"),
            "{e}"
        );
    }

    /// Found by the profile fuzz target (fuzz/artifacts, 10-minute run of 2026-12-21): a
    /// relative device (` d/ev/video5`) was neither joined to the profile's folder nor
    /// refused, so `bevloc run` would have opened it from its working directory.
    #[test]
    fn a_relative_v4l2_device_is_refused_naming_the_camera() {
        let ok = "name = \"CAM_FRONT\"\ndevice = \"/dev/video0\"\nformat = \"yuyv\"\nwidth = 1600\nheight = 900\n";
        assert!(parse(&v4l2(ok)).is_ok());
        for bad in [" d/ev/video5", "dev/video0", "video0", ""] {
            let e = parse(&v4l2(&ok.replace("/dev/video0", bad))).unwrap_err();
            assert!(
                e.contains("key `source.cameras[0].device`") && e.contains("not an absolute path"),
                "{bad:?}: {e}"
            );
        }
    }

    #[test]
    fn bad_poses_sinks_and_threads_name_their_key() {
        let sim = "[source]\nkind = \"sim\"\nframes = 3\nseed = 1\n";
        let e = parse(&format!("{HEAD}threads = 3\n{sim}")).unwrap_err();
        assert!(e.contains("key `threads`"), "{e}");
        let e = parse(&format!("{HEAD}cpus = [1, 1]\n{sim}")).unwrap_err();
        assert!(e.contains("key `cpus[1]`"), "{e}");
        let e = parse(&format!(
            "{HEAD}{sim}[initial_pose]\nkind = \"udp\"\nbind = \"nowhere\"\n"
        ))
        .unwrap_err();
        assert!(
            e.contains("bind = \"nowhere\"") && e.contains("socket address"),
            "{e}"
        );
        let e = parse(&format!("{HEAD}{sim}[initial_pose]\nkind = \"udp\"\n")).unwrap_err();
        assert!(e.contains("key `initial_pose.bind`: missing"), "{e}");
        let e = parse(&format!(
            "{HEAD}{sim}[initial_pose]\nkind = \"udp\"\nbind = \"0.0.0.0:1\"\nx = 1.0\n"
        ))
        .unwrap_err();
        assert!(
            e.contains("key `initial_pose.x`: not a key of a `udp` initial_pose"),
            "{e}"
        );
        let e = parse(&format!("{HEAD}[source]\nkind = \"sim\"\ndir = \"d\"\n")).unwrap_err();
        assert!(e.contains("key `source.dir`: not a key"), "{e}");
        let e = parse(&format!("{HEAD}[source]\nkind = \"sim\"\n")).unwrap_err();
        assert!(e.contains("key `source.frames`: missing"), "{e}");
        let e = parse(&format!(
            "{HEAD}{sim}[initial_pose]\nkind = \"fixed\"\nx = 1.0\ny = nan\nyaw_deg = 0.0\n"
        ))
        .unwrap_err();
        assert!(e.contains("initial_pose.y"), "{e}");
        let e = parse(&format!(
            "{HEAD}{sim}[output.sigma]\nlongitudinal_m = 1.0\nlateral_m = 0.0\nyaw_deg = 1.0\n"
        ))
        .unwrap_err();
        assert!(e.contains("output.sigma.lateral_m"), "{e}");
        let e = parse(&format!("{HEAD}{sim}[output.sink]\nkind = \"udp\"\n")).unwrap_err();
        assert!(e.contains("key `output.sink.to`: missing"), "{e}");
    }

    #[test]
    fn rates_and_pose_ages_are_times_the_loop_can_hold() {
        let sim =
            |rate: &str| format!("{HEAD}[source]\nkind = \"sim\"\nframes = 3\nrate_hz = {rate}\n");
        let p = Profile::parse(Path::new("/b/p.toml"), &sim("20.0")).unwrap();
        assert_eq!(p.source.period(), Some(Duration::from_millis(50)));
        let p = Profile::parse(Path::new("/b/p.toml"), &sim("0.0")).unwrap();
        assert_eq!(p.source.period(), None);
        // 1e-300 Hz would be a period of 1e300 s: a Duration panics on it.
        for bad in ["1e-300", "0.001", "1e6", "-1.0", "inf", "nan"] {
            let e = parse(&sim(bad)).unwrap_err();
            assert!(
                e.contains("key `source.rate_hz`") && e.contains("camera rate"),
                "{bad}: {e}"
            );
        }
        let udp = |age: &str| {
            format!(
                "{HEAD}[source]\nkind = \"sim\"\nframes = 3\n[initial_pose]\nkind = \"udp\"\n\
                 bind = \"127.0.0.1:0\"\nmax_age_ms = {age}\n"
            )
        };
        let p = Profile::parse(Path::new("/b/p.toml"), &udp("250.0")).unwrap();
        assert_eq!(p.initial_pose.max_age(), Some(Duration::from_millis(250)));
        for bad in ["1e300", "3600001.0", "0.0", "-5.0", "nan"] {
            let e = parse(&udp(bad)).unwrap_err();
            assert!(e.contains("key `initial_pose.max_age_ms`"), "{bad}: {e}");
        }
    }

    #[test]
    fn the_shipped_profiles_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                Profile::parse(&path, &text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                n += 1;
            }
        }
        assert!(n >= 2, "profiles in {}", dir.display());
    }
}
