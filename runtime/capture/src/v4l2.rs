//! V4L2 capture through the `v4l` crate: N devices, mmap streaming, the devices' own buffer
//! timestamps, sets assembled within a tolerance, and cameras that stop reopened with
//! back-off while the sets they miss are reported degraded.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use v4l::buffer::Type;
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, Format, FourCC};

use crate::error::CaptureError;
use crate::frame::{FrameSet, FrameSlot, StreamSpec};
use crate::source::FrameSource;
use crate::sync::{DEFAULT_TOLERANCE_NS, Synchronizer};

/// One camera: its device node and what to ask it for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct V4l2Camera {
    pub device: PathBuf,
    pub spec: StreamSpec,
    /// Frame rate to request; `None` keeps the device's.
    pub fps: Option<u32>,
}

/// How the source waits, resynchronizes and reopens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct V4l2Options {
    /// Largest spread of stamps within a set.
    pub tolerance_ns: u64,
    /// How long to wait for one camera's frame before calling it missing.
    pub timeout: Duration,
    /// mmap buffers per device.
    pub buffers: u32,
    /// Frames a set may re-grab to come within tolerance before it is flagged.
    pub max_resync: u32,
    /// First and longest wait between reopen attempts of a failed camera.
    pub reopen_min: Duration,
    pub reopen_max: Duration,
}

impl Default for V4l2Options {
    fn default() -> Self {
        V4l2Options {
            tolerance_ns: DEFAULT_TOLERANCE_NS,
            timeout: Duration::from_millis(200),
            buffers: 4,
            max_resync: 12,
            reopen_min: Duration::from_millis(100),
            reopen_max: Duration::from_secs(5),
        }
    }
}

struct Live {
    stream: MmapStream<'static>,
    _device: Device,
}

struct Cam {
    cfg: V4l2Camera,
    live: Option<Live>,
    backoff: Duration,
    retry_at: Instant,
    reopens: u32,
}

/// Six (or N) V4L2 devices as one [`FrameSource`].
pub struct V4l2Source {
    cams: Vec<Cam>,
    streams: Vec<StreamSpec>,
    opts: V4l2Options,
    sync: Synchronizer,
}

fn device_err(cfg: &V4l2Camera, reason: impl Into<String>) -> CaptureError {
    CaptureError::Device {
        camera: cfg.spec.camera.clone(),
        device: cfg.device.display().to_string(),
        reason: reason.into(),
    }
}

/// Opens and configures one device and maps its buffers; the device must accept the exact
/// size and format (a driver that substitutes another is an error, not a silent rescale).
fn open(cfg: &V4l2Camera, opts: &V4l2Options) -> Result<Live, CaptureError> {
    cfg.spec.validate()?;
    let dev =
        Device::with_path(&cfg.device).map_err(|e| device_err(cfg, format!("cannot open: {e}")))?;
    let fourcc = FourCC::new(&cfg.spec.format.fourcc());
    let want = Format::new(cfg.spec.width, cfg.spec.height, fourcc);
    let got = dev
        .set_format(&want)
        .map_err(|e| device_err(cfg, format!("cannot set format: {e}")))?;
    if (got.width, got.height, got.fourcc) != (want.width, want.height, want.fourcc) {
        return Err(device_err(
            cfg,
            format!(
                "asked for {}x{} {}, the device gives {}x{} {}",
                want.width, want.height, want.fourcc, got.width, got.height, got.fourcc
            ),
        ));
    }
    // Raw formats: one row is the frame length of a one-row image.
    if let Some(row) = cfg.spec.format.frame_len(got.width, 1)
        && got.stride as usize != row
    {
        return Err(device_err(
            cfg,
            format!("padded rows (stride {}) are not supported", got.stride),
        ));
    }
    if let Some(fps) = cfg.fps {
        let params = v4l::video::capture::Parameters::with_fps(fps);
        dev.set_params(&params)
            .map_err(|e| device_err(cfg, format!("cannot set {fps} fps: {e}")))?;
    }
    let mut stream = MmapStream::with_buffers(&dev, Type::VideoCapture, opts.buffers)
        .map_err(|e| device_err(cfg, format!("cannot map buffers: {e}")))?;
    stream.set_timeout(opts.timeout);
    Ok(Live {
        stream,
        _device: dev,
    })
}

impl V4l2Source {
    /// Opens every camera; at start a camera that cannot be opened is an error naming it.
    pub fn open(cameras: &[V4l2Camera], opts: V4l2Options) -> Result<V4l2Source, CaptureError> {
        let mut cams = Vec::with_capacity(cameras.len());
        for cfg in cameras {
            let live = open(cfg, &opts)?;
            log::info!(
                "camera {}: {} {}x{} {}",
                cfg.spec.camera,
                cfg.device.display(),
                cfg.spec.width,
                cfg.spec.height,
                cfg.spec.format
            );
            cams.push(Cam {
                cfg: cfg.clone(),
                live: Some(live),
                backoff: opts.reopen_min,
                retry_at: Instant::now(),
                reopens: 0,
            });
        }
        Ok(V4l2Source {
            streams: cameras.iter().map(|c| c.spec.clone()).collect(),
            cams,
            opts,
            sync: Synchronizer::new(opts.tolerance_ns),
        })
    }

    /// Reopen attempts made so far, per camera.
    pub fn reopens(&self) -> Vec<u32> {
        self.cams.iter().map(|c| c.reopens).collect()
    }

    /// Grabs camera `c`'s next frame into `slot`. A stream error closes the camera (it is then
    /// reopened with back-off); a bad or stale frame leaves the slot absent and is counted.
    fn grab(&mut self, c: usize, slot: &mut FrameSlot, dropped: &mut u32) {
        let cam = &mut self.cams[c];
        if cam.live.is_none() && Instant::now() >= cam.retry_at {
            cam.reopens += 1;
            match open(&cam.cfg, &self.opts) {
                Ok(live) => {
                    log::info!("camera {}: reopened", cam.cfg.spec.camera);
                    cam.live = Some(live);
                    cam.backoff = self.opts.reopen_min;
                    self.sync.forget(c);
                }
                Err(e) => {
                    log::warn!("{e}; next attempt in {:?}", cam.backoff);
                    cam.retry_at = Instant::now() + cam.backoff;
                    cam.backoff = (cam.backoff * 2).min(self.opts.reopen_max);
                }
            }
        }
        let Some(live) = cam.live.as_mut() else {
            slot.mark_missing();
            return;
        };
        match live.stream.next() {
            Ok((buf, meta)) => {
                let stamp_ns =
                    meta.timestamp.sec as u64 * 1_000_000_000 + meta.timestamp.usec as u64 * 1_000;
                let used = (meta.bytesused as usize).min(buf.len());
                if let Err(e) = self.sync.accept(c, &cam.cfg.spec.camera, stamp_ns) {
                    log::warn!("{e}: frame dropped");
                    *dropped += 1;
                    slot.mark_missing();
                } else if let Err(e) = slot.fill(&buf[..used], stamp_ns, u64::from(meta.sequence)) {
                    log::warn!("{e}: frame dropped");
                    *dropped += 1;
                }
            }
            Err(e) => {
                log::warn!(
                    "camera {} ({}): stream stopped: {e}; reopening",
                    cam.cfg.spec.camera,
                    cam.cfg.device.display()
                );
                cam.live = None;
                cam.retry_at = Instant::now() + cam.backoff;
                slot.mark_missing();
            }
        }
    }
}

impl FrameSource for V4l2Source {
    fn streams(&self) -> &[StreamSpec] {
        &self.streams
    }

    fn next_set(&mut self, set: &mut FrameSet) -> Result<bool, CaptureError> {
        if set.slots.len() != self.cams.len() {
            return Err(CaptureError::CameraCount {
                what: "v4l2 frame set".into(),
                expected: self.cams.len(),
                actual: set.slots.len(),
            });
        }
        set.reset();
        let mut dropped = 0;
        for c in 0..self.cams.len() {
            self.grab(c, &mut set.slots[c], &mut dropped);
        }
        let mut tries = 0;
        while let Some(old) = self.sync.oldest_out_of_tolerance(set) {
            if tries == self.opts.max_resync {
                set.unsynchronized = true;
                break;
            }
            tries += 1;
            dropped += 1; // the old frame is replaced by a newer one
            self.grab(old, &mut set.slots[old], &mut dropped);
        }
        set.dropped = dropped;
        set.stamp_ns = set
            .slots
            .iter()
            .filter(|s| s.present)
            .map(|s| s.stamp_ns)
            .max()
            .unwrap_or(0);
        Ok(true)
    }
}
