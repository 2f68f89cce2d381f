//! A scripted camera driver for the fault tests: each camera plays a list of events (a good
//! frame, a frame of the wrong length, a stamp that jumps back, silence until the timeout, an
//! unplug whose reopen fails a number of times), then good frames. Stamps are the wall clock
//! since the driver started (plus a second, so a jump back stays positive), as a device's
//! buffer stamps are.

#![allow(dead_code)]

use std::cell::RefCell;
use std::collections::VecDeque;
use std::io;
use std::rc::Rc;
use std::time::{Duration, Instant};

use bevloc_capture::{
    CameraConfig, CameraDriver, CameraOptions, CameraStream, CaptureError, DriverFrame, FrameSet,
    StreamSpec,
};

/// What a camera does at its next grab.
#[derive(Clone)]
pub enum Event {
    /// The camera's frame (the bytes given to [`Scripted::new`]).
    Frame,
    /// Other bytes, as they are (a truncated JPEG, a frame of another size).
    Bytes(Vec<u8>),
    /// The right frame with a stamp 50 ms before the previous one.
    StampBack,
    /// Nothing until the timeout: the stream errors (`TimedOut`) after `timeout`.
    Silent,
    /// The stream fails (`ENODEV`) and the next `n` opens fail too.
    Unplug(u32),
    /// Calls the closure, then plays the next event (a signal arriving as a fault starts).
    Then(Rc<dyn Fn()>),
}

struct Camera {
    name: String,
    frame: Vec<u8>,
    events: VecDeque<Event>,
    last_stamp: u64,
    sequence: u64,
    failing_opens: u32,
    opens: u32,
}

/// The shared state of every camera; the driver and its streams hold it.
#[derive(Clone)]
pub struct Scripted {
    cams: Rc<RefCell<Vec<Camera>>>,
    epoch: Instant,
}

impl Scripted {
    /// One camera per `(name, frame bytes)`.
    pub fn new(cams: Vec<(String, Vec<u8>)>) -> Scripted {
        Scripted {
            cams: Rc::new(RefCell::new(
                cams.into_iter()
                    .map(|(name, frame)| Camera {
                        name,
                        frame,
                        events: VecDeque::new(),
                        last_stamp: 0,
                        sequence: 0,
                        failing_opens: 0,
                        opens: 0,
                    })
                    .collect(),
            )),
            epoch: Instant::now(),
        }
    }

    /// Appends events to camera `cam`'s script.
    pub fn then(&self, cam: usize, events: impl IntoIterator<Item = Event>) {
        self.cams.borrow_mut()[cam].events.extend(events);
    }

    /// Successful opens of camera `cam` so far.
    pub fn opens(&self, cam: usize) -> u32 {
        self.cams.borrow()[cam].opens
    }

    fn index(&self, name: &str) -> usize {
        let cams = self.cams.borrow();
        cams.iter()
            .position(|c| c.name == name)
            .unwrap_or_else(|| panic!("no scripted camera {name}"))
    }
}

impl CameraDriver for Scripted {
    type Stream = ScriptedStream;

    fn open(
        &mut self,
        cfg: &CameraConfig,
        opts: &CameraOptions,
    ) -> Result<ScriptedStream, CaptureError> {
        let cam = self.index(&cfg.spec.camera);
        let mut cams = self.cams.borrow_mut();
        let c = &mut cams[cam];
        if c.failing_opens > 0 {
            c.failing_opens -= 1;
            return Err(CaptureError::Device {
                camera: cfg.spec.camera.clone(),
                device: cfg.device.display().to_string(),
                reason: "cannot open: No such device".into(),
            });
        }
        c.opens += 1;
        Ok(ScriptedStream {
            driver: self.clone(),
            cam,
            timeout: opts.timeout,
            out: Vec::new(),
        })
    }
}

pub struct ScriptedStream {
    driver: Scripted,
    cam: usize,
    timeout: Duration,
    out: Vec<u8>,
}

impl CameraStream for ScriptedStream {
    fn next_frame(&mut self) -> io::Result<DriverFrame<'_>> {
        let now = self.driver.epoch.elapsed().as_nanos() as u64 + 1_000_000_000;
        let event = self.driver.cams.borrow_mut()[self.cam].events.pop_front();
        let mut cams = self.driver.cams.borrow_mut();
        let c = &mut cams[self.cam];
        let (bytes, stamp) = match event.unwrap_or(Event::Frame) {
            Event::Frame => (c.frame.clone(), now),
            Event::Bytes(b) => (b, now),
            Event::StampBack => (c.frame.clone(), c.last_stamp - 50_000_000),
            Event::Silent => {
                drop(cams);
                std::thread::sleep(self.timeout);
                return Err(io::Error::new(io::ErrorKind::TimedOut, "select timeout"));
            }
            Event::Unplug(n) => {
                c.failing_opens = n;
                return Err(io::Error::from_raw_os_error(19)); // ENODEV
            }
            Event::Then(f) => {
                drop(cams);
                f();
                return self.next_frame();
            }
        };
        let c = &mut cams[self.cam];
        c.last_stamp = c.last_stamp.max(stamp);
        c.sequence += 1;
        self.out = bytes;
        Ok(DriverFrame {
            bytes: &self.out,
            stamp_ns: stamp,
            sequence: c.sequence,
        })
    }
}

/// Camera configs for `streams` (device paths are names only: the driver is scripted).
pub fn configs(streams: &[StreamSpec]) -> Vec<CameraConfig> {
    streams
        .iter()
        .enumerate()
        .map(|(i, spec)| CameraConfig {
            device: format!("/dev/scripted{i}").into(),
            spec: spec.clone(),
            fps: None,
        })
        .collect()
}

/// Options for the tests: a short timeout and back-off, so faults pass in milliseconds.
pub fn quick_options() -> CameraOptions {
    CameraOptions {
        // Wide: the scripted stamps are wall clock, and a silent camera delays the others.
        tolerance_ns: 1_000_000_000,
        timeout: Duration::from_millis(20),
        buffers: 2,
        max_resync: 4,
        reopen_min: Duration::from_millis(1),
        reopen_max: Duration::from_millis(4),
    }
}

/// Whether each camera of the last set was present.
pub fn present(set: &FrameSet) -> Vec<bool> {
    set.slots.iter().map(|s| s.present).collect()
}
