//! Frame decoding: YUYV and MJPEG bytes (and RGB24) of a small camera into RGB. The first
//! byte picks the format; the rest is the frame. A frame of the wrong length or a broken JPEG
//! is a `CaptureError`, never a panic or an overrun.
#![no_main]

use bevloc_capture::{Decoder, FrameSlot, PixelFormat, StreamSpec};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&which, frame)) = data.split_first() else {
        return;
    };
    let format = match which % 3 {
        0 => PixelFormat::Yuyv,
        1 => PixelFormat::Mjpeg,
        _ => PixelFormat::Rgb24,
    };
    let spec = StreamSpec {
        camera: "CAM_FRONT".into(),
        width: 32,
        height: 16,
        format,
    };
    let mut slot = FrameSlot::new(spec.clone()).expect("a small stream is valid");
    let mut decoder = Decoder::new(&spec).expect("a small stream is valid");
    if slot.fill(frame, 1, 1).is_err() {
        return;
    }
    if let Ok(rgb) = decoder.decode(&slot) {
        assert_eq!(rgb.len(), 32 * 16 * 3);
    }
});
