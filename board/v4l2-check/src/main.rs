//! `bevloc-v4l2-check`: captures synchronized frame sets from N V4L2 devices through
//! bevloc's `v4l2` source and preprocesses every frame as the localizer does (decode, crop,
//! resize), printing one JSON line per set. It exits 0 once `--sets` complete, synchronized
//! sets are in, 1 if they are not within `--max-sets` tries, 2 on bad arguments.
//!
//! With `--disconnect K`, it presses camera K's vivid "Disconnect" control (a simulated USB
//! unplug) after the first complete set: the source must then report sets with that camera
//! missing, reopen it with back-off once its handles are closed, and deliver complete sets
//! again, all within `--max-sets`.
//!
//! It is the payload of the vivid harness (board/vivid/): a static binary small enough for an
//! initramfs, with no model or map.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use bevloc_capture::{
    CameraConfig, CameraOptions, Decoder, FrameSet, FrameSource, PixelFormat, StreamSpec,
    V4l2Source,
};
use bevloc_preprocess::{PreprocessSpec, Resizer};
use clap::Parser;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "Capture synchronized frame sets from V4L2 devices and preprocess them"
)]
struct Args {
    /// Device nodes, comma-separated, in rig order.
    #[arg(long, value_delimiter = ',', required = true)]
    devices: Vec<PathBuf>,
    #[arg(long, default_value_t = 1280)]
    width: u32,
    #[arg(long, default_value_t = 720)]
    height: u32,
    /// yuyv, rgb24 or mjpeg.
    #[arg(long, default_value = "yuyv")]
    format: String,
    /// Frame rate to request (absent: the device's).
    #[arg(long)]
    fps: Option<u32>,
    /// Complete, synchronized sets to capture.
    #[arg(long, default_value_t = 5)]
    sets: usize,
    /// Sets to try before giving up.
    #[arg(long, default_value_t = 50)]
    max_sets: usize,
    /// Largest stamp spread within a set, milliseconds.
    #[arg(long, default_value_t = 5.0)]
    tolerance_ms: f64,
    /// Wait per frame, milliseconds.
    #[arg(long, default_value_t = 2000)]
    timeout_ms: u64,
    /// Unplug this camera (index) through vivid's Disconnect control after the first
    /// complete set, and require it back.
    #[arg(long)]
    disconnect: Option<usize>,
}

/// Presses the device's "Disconnect" button control (vivid's simulated unplug).
fn press_disconnect(device: &std::path::Path) -> Result<(), String> {
    let dev = v4l::Device::with_path(device).map_err(|e| format!("{}: {e}", device.display()))?;
    let ctrl = dev
        .query_controls()
        .map_err(|e| format!("{}: controls: {e}", device.display()))?
        .into_iter()
        .find(|c| c.name == "Disconnect")
        .ok_or_else(|| format!("{}: no Disconnect control (not vivid?)", device.display()))?;
    dev.set_control(v4l::control::Control {
        id: ctrl.id,
        value: v4l::control::Value::None,
    })
    .map_err(|e| format!("{}: press Disconnect: {e}", device.display()))
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info"))
        .format_timestamp(None)
        .init();
    let args = Args::parse();
    match run(&args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// The edge model's crop and resize (1600x900 -> 320x128), scaled to a same-aspect source.
fn spec_for(width: u32, height: u32) -> Result<PreprocessSpec, String> {
    let e = PreprocessSpec::EDGE_1600X900;
    if u64::from(width) * 900 != u64::from(height) * 1600 {
        return Err(format!(
            "{width}x{height} is not 16:9, as the edge model's crop assumes"
        ));
    }
    let k = |v: u32| (u64::from(v) * u64::from(width) / 1600) as u32;
    Ok(PreprocessSpec {
        crop_x: k(e.crop_x),
        crop_y: k(e.crop_y),
        crop_w: k(e.crop_w),
        crop_h: k(e.crop_h),
        ..e
    })
}

fn run(a: &Args) -> Result<bool, String> {
    let format = PixelFormat::ALL
        .into_iter()
        .find(|f| f.key() == a.format)
        .ok_or_else(|| format!("--format {:?}: expected yuyv, rgb24 or mjpeg", a.format))?;
    let cams: Vec<CameraConfig> = a
        .devices
        .iter()
        .enumerate()
        .map(|(i, d)| CameraConfig {
            device: d.clone(),
            spec: StreamSpec {
                camera: format!("CAM_{i}"),
                width: a.width,
                height: a.height,
                format,
            },
            fps: a.fps,
        })
        .collect();
    let opts = CameraOptions {
        tolerance_ns: (a.tolerance_ms * 1e6) as u64,
        timeout: Duration::from_millis(a.timeout_ms),
        ..CameraOptions::default()
    };
    let resizer =
        Resizer::new(spec_for(a.width, a.height)?, a.width, a.height).map_err(|e| e.to_string())?;
    let mut source = V4l2Source::open(&cams, opts).map_err(|e| e.to_string())?;
    let mut set = FrameSet::new(source.streams()).map_err(|e| e.to_string())?;
    let mut decoders = source
        .streams()
        .iter()
        .map(Decoder::new)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.to_string())?;
    let mut out = vec![0u8; resizer.dst_len()];
    if let Some(k) = a.disconnect
        && k >= cams.len()
    {
        return Err(format!(
            "--disconnect {k}: there are {} cameras",
            cams.len()
        ));
    }
    let (mut good, started) = (0, Instant::now());
    // The unplug's phases: pressed at set `at`, camera seen missing, seen back complete.
    let (mut unplugged_at, mut seen_missing, mut seen_back) = (None, false, false);
    for i in 0..a.max_sets {
        source.next_set(&mut set).map_err(|e| e.to_string())?;
        let stamps: Vec<u64> = set
            .slots
            .iter()
            .filter(|s| s.present)
            .map(|s| s.stamp_ns)
            .collect();
        let spread_ms = match (stamps.iter().min(), stamps.iter().max()) {
            (Some(lo), Some(hi)) => (hi - lo) as f64 / 1e6,
            _ => f64::NAN,
        };
        // Preprocess every present frame; its mean is printed so a blank frame shows.
        let mut means = Vec::with_capacity(set.slots.len());
        for (slot, dec) in set.slots.iter().zip(decoders.iter_mut()) {
            if !slot.present {
                means.push(f64::NAN);
                continue;
            }
            let rgb = dec.decode(slot).map_err(|e| e.to_string())?;
            resizer.run(rgb, &mut out).map_err(|e| e.to_string())?;
            means.push(out.iter().map(|&v| f64::from(v)).sum::<f64>() / out.len() as f64);
        }
        let complete = set.present() == set.slots.len() && !set.unsynchronized;
        if let Some(k) = a.disconnect {
            match unplugged_at {
                None if complete => {
                    press_disconnect(&cams[k].device)?;
                    println!(
                        "v4l2-check: pressed Disconnect on {} after set {i}",
                        cams[k].device.display()
                    );
                    unplugged_at = Some(i);
                }
                Some(_) if !set.slots[k].present => seen_missing = true,
                Some(_) if seen_missing && complete => seen_back = true,
                _ => {}
            }
        }
        println!(
            "{}",
            serde_json::json!({
                "set": i, "stamp_ns": set.stamp_ns, "present": set.present(),
                "spread_ms": spread_ms, "unsynchronized": set.unsynchronized,
                "dropped": set.dropped, "preprocessed_mean": means,
                "sequences": set.slots.iter().map(|s| s.sequence).collect::<Vec<_>>(),
            })
        );
        if complete {
            good += 1;
            let unplug_done = a.disconnect.is_none() || seen_back;
            if good >= a.sets && unplug_done {
                println!(
                    "v4l2-check: ok: {good} synchronized sets of {} cameras ({}x{} {}) in {} tries, {:.1} s; reopens {:?}",
                    cams.len(),
                    a.width,
                    a.height,
                    format,
                    i + 1,
                    started.elapsed().as_secs_f64(),
                    source.reopens()
                );
                return Ok(true);
            }
        }
    }
    println!(
        "v4l2-check: FAILED: {good} of {} synchronized sets in {} tries",
        a.sets, a.max_sets
    );
    Ok(false)
}
