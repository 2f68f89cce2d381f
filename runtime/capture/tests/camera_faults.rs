//! Live camera faults through the camera source (the V4L2 source's loop) with a scripted
//! driver: a camera that stops and returns, one that goes silent, frames of the wrong length
//! and stamps that jump back. Every call gives a set; the faulty camera's slot is absent while
//! the others are present; the camera comes back by itself; no set waits longer than the
//! source promises (`CameraOptions::longest_wait`).

mod scripted;

use std::time::{Duration, Instant};

use bevloc_capture::{CameraSource, FrameSet, FrameSource, PixelFormat, StreamSpec};
use scripted::{Event, Scripted, configs, present, quick_options};

const W: u32 = 32;
const H: u32 = 16;

fn streams(n: usize) -> Vec<StreamSpec> {
    (0..n)
        .map(|i| StreamSpec {
            camera: format!("CAM_{i}"),
            width: W,
            height: H,
            format: PixelFormat::Rgb24,
        })
        .collect()
}

fn source(n: usize) -> (Scripted, CameraSource<Scripted>, FrameSet) {
    let streams = streams(n);
    let driver = Scripted::new(
        streams
            .iter()
            .map(|s| (s.camera.clone(), vec![7u8; (W * H * 3) as usize]))
            .collect(),
    );
    let src = CameraSource::with_driver(driver.clone(), &configs(&streams), quick_options())
        .expect("scripted cameras open");
    let set = FrameSet::new(&streams).unwrap();
    (driver, src, set)
}

/// Takes `n` sets, `gap` apart; returns each set's presence, dropped count and wait.
fn take(
    src: &mut CameraSource<Scripted>,
    set: &mut FrameSet,
    n: usize,
    gap: Duration,
) -> Vec<(Vec<bool>, u32, Duration)> {
    (0..n)
        .map(|_| {
            std::thread::sleep(gap);
            let t = Instant::now();
            assert!(src.next_set(set).unwrap(), "a live source never ends");
            (present(set), set.dropped, t.elapsed())
        })
        .collect()
}

#[test]
fn a_camera_that_stops_is_absent_until_its_reopen_succeeds() {
    let (driver, mut src, mut set) = source(3);
    driver.then(1, [Event::Frame, Event::Frame, Event::Unplug(2)]);
    // 5 ms between sets, back-off 1, 2, 4 ms: one reopen attempt per set.
    let sets = take(&mut src, &mut set, 8, Duration::from_millis(5));
    let cam1: Vec<bool> = sets.iter().map(|(p, _, _)| p[1]).collect();
    // Set 2: the stream fails; sets 3 and 4: the reopen fails; set 5: reopened.
    assert_eq!(
        cam1,
        [true, true, false, false, false, true, true, true],
        "{sets:?}"
    );
    assert!(
        sets.iter().all(|(p, _, _)| p[0] && p[2]),
        "the others stay: {sets:?}"
    );
    assert_eq!(src.reopens(), [0, 3, 0]);
    assert_eq!(driver.opens(1), 2, "opened at start and once again");
    assert_eq!(src.open_cameras(), [true, true, true]);
}

#[test]
fn a_silent_camera_costs_one_timeout_then_is_reopened() {
    let (driver, mut src, mut set) = source(3);
    let opts = quick_options();
    driver.then(0, [Event::Frame, Event::Silent]);
    let sets = take(&mut src, &mut set, 4, Duration::from_millis(5));
    let cam0: Vec<bool> = sets.iter().map(|(p, _, _)| p[0]).collect();
    assert_eq!(cam0, [true, false, true, true], "{sets:?}");
    let waited = sets[1].2;
    assert!(waited >= opts.timeout, "the silent set waited {waited:?}");
    for (_, _, wait) in &sets {
        assert!(
            *wait <= opts.longest_wait(3) + Duration::from_millis(100),
            "a set waited {wait:?}, promised at most {:?}",
            opts.longest_wait(3)
        );
    }
    assert_eq!(src.reopens(), [1, 0, 0]);
}

#[test]
fn every_camera_silent_still_gives_each_set_within_the_promised_wait() {
    let (driver, mut src, mut set) = source(4);
    let opts = quick_options();
    for cam in 0..4 {
        driver.then(cam, [Event::Silent, Event::Unplug(1000)]);
    }
    let sets = take(&mut src, &mut set, 5, Duration::ZERO);
    // Set 0 waits one timeout per camera; later sets find the cameras closed and return at
    // once while the reopens fail.
    assert_eq!(sets[0].0, [false; 4]);
    assert!(sets.iter().all(|(p, _, _)| p == &[false; 4]), "{sets:?}");
    for (_, _, wait) in &sets {
        assert!(
            *wait <= opts.longest_wait(4) + Duration::from_millis(100),
            "{wait:?}"
        );
    }
}

#[test]
fn bad_frames_are_dropped_and_counted_and_the_stream_stays_open() {
    let (driver, mut src, mut set) = source(3);
    driver.then(
        2,
        [
            Event::Frame,
            Event::Bytes(vec![7u8; (W * H * 3) as usize - 3]),
            Event::StampBack,
            Event::Frame,
        ],
    );
    let sets = take(&mut src, &mut set, 4, Duration::from_millis(1));
    let cam2: Vec<(bool, u32)> = sets.iter().map(|(p, d, _)| (p[2], *d)).collect();
    assert_eq!(
        cam2,
        [(true, 0), (false, 1), (false, 1), (true, 0)],
        "wrong length, then a stamp 50 ms back: {sets:?}"
    );
    assert_eq!(
        src.reopens(),
        [0, 0, 0],
        "a bad frame does not close the stream"
    );
}

#[test]
fn a_truncated_jpeg_passes_capture_and_its_decoder_names_the_camera() {
    // An MJPEG frame's length varies: capture cannot tell a truncated one, the decoder does
    // (the localizer then reports that camera's fault as `decode`).
    let spec = StreamSpec {
        camera: "CAM_0".into(),
        width: W,
        height: H,
        format: PixelFormat::Mjpeg,
    };
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
        .encode(
            &[90u8; (W * H * 3) as usize],
            W,
            H,
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
    let driver = Scripted::new(vec![("CAM_0".into(), jpeg.clone())]);
    driver.then(
        0,
        [Event::Frame, Event::Bytes(jpeg[..jpeg.len() / 2].to_vec())],
    );
    let mut src = CameraSource::with_driver(
        driver,
        &configs(std::slice::from_ref(&spec)),
        quick_options(),
    )
    .unwrap();
    let mut set = FrameSet::new(std::slice::from_ref(&spec)).unwrap();
    let mut dec = bevloc_capture::Decoder::new(&spec).unwrap();
    src.next_set(&mut set).unwrap();
    assert_eq!(
        dec.decode(&set.slots[0]).unwrap().len(),
        (W * H * 3) as usize
    );
    src.next_set(&mut set).unwrap();
    assert!(set.slots[0].present);
    let err = dec.decode(&set.slots[0]).unwrap_err();
    assert!(err.to_string().contains("CAM_0"), "{err}");
}
