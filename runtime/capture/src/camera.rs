//! N live cameras as one [`FrameSource`], over any driver: V4L2 on the car (`v4l2`), a
//! scripted driver in the fault tests. What happens when a camera misbehaves is decided here,
//! once, whatever the driver:
//!
//! - a camera whose stream fails or times out is closed, its slot reported absent, and it is
//!   reopened with back-off (`reopen_min` doubling to `reopen_max`) while the sets it misses
//!   are delivered degraded;
//! - a frame whose stamp does not advance, or whose length is not the stream's, is dropped and
//!   counted (`FrameSet::dropped`), its slot absent;
//! - a set whose frames spread past the tolerance re-grabs its oldest camera at most
//!   `max_resync` times and is then flagged `unsynchronized`.
//!
//! A set therefore waits at most `(cameras + max_resync) x timeout` for its frames
//! ([`CameraOptions::longest_wait`]): the loop never stalls longer, whatever the cameras do.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::error::CaptureError;
use crate::frame::{FrameSet, FrameSlot, StreamSpec};
use crate::source::FrameSource;
use crate::sync::{DEFAULT_TOLERANCE_NS, Synchronizer};

/// One camera: its device node and what to ask it for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraConfig {
    pub device: PathBuf,
    pub spec: StreamSpec,
    /// Frame rate to request; `None` keeps the device's.
    pub fps: Option<u32>,
}

/// How the source waits, resynchronizes and reopens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraOptions {
    /// Largest spread of stamps within a set.
    pub tolerance_ns: u64,
    /// How long to wait for one camera's frame before calling it missing.
    pub timeout: Duration,
    /// Driver buffers per device.
    pub buffers: u32,
    /// Frames a set may re-grab to come within tolerance before it is flagged.
    pub max_resync: u32,
    /// First and longest wait between reopen attempts of a failed camera.
    pub reopen_min: Duration,
    pub reopen_max: Duration,
}

impl Default for CameraOptions {
    fn default() -> Self {
        CameraOptions {
            tolerance_ns: DEFAULT_TOLERANCE_NS,
            timeout: Duration::from_millis(200),
            buffers: 4,
            max_resync: 12,
            reopen_min: Duration::from_millis(100),
            reopen_max: Duration::from_secs(5),
        }
    }
}

impl CameraOptions {
    /// The longest a set of `cameras` waits on its drivers: one timeout per grab, one grab per
    /// camera and per resync. (Reopening a device is on top, bounded by the driver's open.)
    pub fn longest_wait(&self, cameras: usize) -> Duration {
        self.timeout * (cameras as u32 + self.max_resync)
    }
}

/// One frame as a driver hands it: the bytes the camera used and the driver's own stamp.
#[derive(Debug, Clone, Copy)]
pub struct DriverFrame<'a> {
    pub bytes: &'a [u8],
    pub stamp_ns: u64,
    pub sequence: u64,
}

/// An open camera stream.
pub trait CameraStream {
    /// The next frame, waiting at most the options' timeout. An error (a timeout included)
    /// closes the stream; the source then reopens it with back-off.
    fn next_frame(&mut self) -> std::io::Result<DriverFrame<'_>>;
}

/// Opens camera streams.
pub trait CameraDriver {
    type Stream: CameraStream;

    /// Opens and configures `cfg`'s device exactly as asked (a driver that substitutes a
    /// size or format is an error naming the camera, not a silent rescale).
    fn open(
        &mut self,
        cfg: &CameraConfig,
        opts: &CameraOptions,
    ) -> Result<Self::Stream, CaptureError>;
}

struct Cam<S> {
    cfg: CameraConfig,
    live: Option<S>,
    backoff: Duration,
    retry_at: Instant,
    reopens: u32,
}

/// N cameras of one driver as one [`FrameSource`]; [`crate::V4l2Source`] on the car.
pub struct CameraSource<D: CameraDriver> {
    driver: D,
    cams: Vec<Cam<D::Stream>>,
    streams: Vec<StreamSpec>,
    opts: CameraOptions,
    sync: Synchronizer,
}

impl<D: CameraDriver> CameraSource<D> {
    /// Opens every camera through `driver`; at start a camera that cannot be opened is an
    /// error naming it.
    pub fn with_driver(
        mut driver: D,
        cameras: &[CameraConfig],
        opts: CameraOptions,
    ) -> Result<CameraSource<D>, CaptureError> {
        let mut cams = Vec::with_capacity(cameras.len());
        for cfg in cameras {
            cfg.spec.validate()?;
            let live = driver.open(cfg, &opts)?;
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
        Ok(CameraSource {
            driver,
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

    /// Whether each camera's stream is open now.
    pub fn open_cameras(&self) -> Vec<bool> {
        self.cams.iter().map(|c| c.live.is_some()).collect()
    }

    /// Grabs camera `c`'s next frame into `slot`. A stream error closes the camera (it is then
    /// reopened with back-off); a bad or stale frame leaves the slot absent and is counted.
    fn grab(&mut self, c: usize, slot: &mut FrameSlot, dropped: &mut u32) {
        let cam = &mut self.cams[c];
        if cam.live.is_none() && Instant::now() >= cam.retry_at {
            cam.reopens += 1;
            match self.driver.open(&cam.cfg, &self.opts) {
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
        match live.next_frame() {
            Ok(frame) => {
                if let Err(e) = self.sync.accept(c, &cam.cfg.spec.camera, frame.stamp_ns) {
                    log::warn!("{e}: frame dropped");
                    *dropped += 1;
                    slot.mark_missing();
                } else if let Err(e) = slot.fill(frame.bytes, frame.stamp_ns, frame.sequence) {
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

impl<D: CameraDriver> FrameSource for CameraSource<D> {
    fn streams(&self) -> &[StreamSpec] {
        &self.streams
    }

    fn next_set(&mut self, set: &mut FrameSet) -> Result<bool, CaptureError> {
        if set.slots.len() != self.cams.len() {
            return Err(CaptureError::CameraCount {
                what: "camera frame set".into(),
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
