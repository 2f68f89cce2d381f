//! V4L2 capture through the `v4l` crate: the driver of [`CameraSource`] on the car. mmap
//! streaming, the devices' own buffer timestamps; what happens when a camera stops or sends a
//! bad frame is the camera source's (`camera.rs`), the same for every driver.

use v4l::buffer::Type;
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, Format, FourCC};

use crate::camera::{
    CameraConfig, CameraDriver, CameraOptions, CameraSource, CameraStream, DriverFrame,
};
use crate::error::CaptureError;

/// N V4L2 devices as one frame source.
pub type V4l2Source = CameraSource<V4l2Driver>;

/// Opens V4L2 devices.
#[derive(Debug, Clone, Copy, Default)]
pub struct V4l2Driver;

/// One open device: its mmap stream (the device stays open while it is mapped).
pub struct V4l2Stream {
    stream: MmapStream<'static>,
    _device: Device,
}

impl CameraStream for V4l2Stream {
    fn next_frame(&mut self) -> std::io::Result<DriverFrame<'_>> {
        let (buf, meta) = self.stream.next()?;
        let used = (meta.bytesused as usize).min(buf.len());
        Ok(DriverFrame {
            bytes: &buf[..used],
            stamp_ns: meta.timestamp.sec as u64 * 1_000_000_000
                + meta.timestamp.usec as u64 * 1_000,
            sequence: u64::from(meta.sequence),
        })
    }
}

fn device_err(cfg: &CameraConfig, reason: impl Into<String>) -> CaptureError {
    CaptureError::Device {
        camera: cfg.spec.camera.clone(),
        device: cfg.device.display().to_string(),
        reason: reason.into(),
    }
}

impl CameraDriver for V4l2Driver {
    type Stream = V4l2Stream;

    fn open(
        &mut self,
        cfg: &CameraConfig,
        opts: &CameraOptions,
    ) -> Result<V4l2Stream, CaptureError> {
        open(cfg, opts)
    }
}

/// Opens and configures one device and maps its buffers; the device must accept the exact
/// size and format (a driver that substitutes another is an error, not a silent rescale).
fn open(cfg: &CameraConfig, opts: &CameraOptions) -> Result<V4l2Stream, CaptureError> {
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
    Ok(V4l2Stream {
        stream,
        _device: dev,
    })
}

impl V4l2Source {
    /// Opens every camera's device; at start a camera that cannot be opened is an error
    /// naming it.
    pub fn open(cameras: &[CameraConfig], opts: CameraOptions) -> Result<V4l2Source, CaptureError> {
        CameraSource::with_driver(V4l2Driver, cameras, opts)
    }
}
