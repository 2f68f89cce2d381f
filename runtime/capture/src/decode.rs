//! Frame bytes to interleaved RGB8, the preprocessor's input, into a buffer allocated once.
//!
//! RGB frames are used in place. YUYV is converted with BT.601 limited-range integer
//! arithmetic (the usual camera encoding; 8-bit fixed-point coefficients, exact and
//! deterministic). MJPEG is decoded by `image`'s JPEG decoder straight into the buffer; the
//! decoder keeps its own scratch per frame, the one allocation of the capture path, which is
//! why the allocation-bounded pipeline is specified for raw formats.

use std::io::Cursor;

use image::ImageDecoder;
use image::codecs::jpeg::JpegDecoder;

use crate::error::CaptureError;
use crate::format::PixelFormat;
use crate::frame::{FrameSlot, StreamSpec};

/// One camera's decoder with its RGB buffer.
#[derive(Debug, Clone)]
pub struct Decoder {
    spec: StreamSpec,
    rgb: Vec<u8>,
}

impl Decoder {
    /// A decoder for frames of `spec`; allocates the RGB buffer unless frames are RGB already.
    pub fn new(spec: &StreamSpec) -> Result<Decoder, CaptureError> {
        spec.validate()?;
        let rgb = match spec.format {
            PixelFormat::Rgb24 => Vec::new(),
            _ => vec![0; spec.width as usize * spec.height as usize * 3],
        };
        Ok(Decoder {
            spec: spec.clone(),
            rgb,
        })
    }

    /// The slot's frame as RGB8 (`width * height * 3` bytes).
    pub fn decode<'a>(&'a mut self, slot: &'a FrameSlot) -> Result<&'a [u8], CaptureError> {
        if slot.spec != self.spec {
            return Err(CaptureError::FrameShape {
                camera: self.spec.camera.clone(),
                expected: describe(&self.spec),
                found: describe(&slot.spec),
            });
        }
        let bytes = slot.bytes();
        let s = &self.spec;
        if let Some(n) = s.format.frame_len(s.width, s.height)
            && bytes.len() != n
        {
            return Err(CaptureError::FrameLength {
                camera: s.camera.clone(),
                format: s.format,
                width: s.width,
                height: s.height,
                expected: n,
                actual: bytes.len(),
            });
        }
        match s.format {
            PixelFormat::Rgb24 => Ok(bytes),
            PixelFormat::Yuyv => {
                yuyv_to_rgb(bytes, &mut self.rgb);
                Ok(&self.rgb)
            }
            PixelFormat::Mjpeg => {
                decode_jpeg(&s.camera, s.width, s.height, bytes, &mut self.rgb)?;
                Ok(&self.rgb)
            }
        }
    }
}

fn describe(s: &StreamSpec) -> String {
    format!("{} {}x{}", s.format, s.width, s.height)
}

fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// BT.601 limited range: `C = Y - 16`, `D = U - 128`, `E = V - 128`,
/// `R = (298 C + 409 E + 128) >> 8`, `G = (298 C - 100 D - 208 E + 128) >> 8`,
/// `B = (298 C + 516 D + 128) >> 8`, clamped. `rgb` must hold 3/2 of `yuyv`'s bytes.
pub fn yuyv_to_rgb(yuyv: &[u8], rgb: &mut [u8]) {
    for (src, dst) in yuyv.chunks_exact(4).zip(rgb.chunks_exact_mut(6)) {
        let d = i32::from(src[1]) - 128;
        let e = i32::from(src[3]) - 128;
        for (k, y) in [src[0], src[2]].into_iter().enumerate() {
            let c = 298 * (i32::from(y) - 16);
            dst[3 * k] = clamp_u8((c + 409 * e + 128) >> 8);
            dst[3 * k + 1] = clamp_u8((c - 100 * d - 208 * e + 128) >> 8);
            dst[3 * k + 2] = clamp_u8((c + 516 * d + 128) >> 8);
        }
    }
}

/// Decodes one JPEG into `rgb`, which must be `width * height * 3` bytes.
fn decode_jpeg(
    camera: &str,
    width: u32,
    height: u32,
    jpeg: &[u8],
    rgb: &mut [u8],
) -> Result<(), CaptureError> {
    let err = |reason: String| CaptureError::Jpeg {
        camera: camera.to_string(),
        reason,
    };
    // The decoder fills a truncated scan with grey rather than failing, so completeness is
    // checked first: SOI at the start, EOI at the end (drivers may pad with zero bytes).
    let end = jpeg.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    if !jpeg.starts_with(&[0xFF, 0xD8]) {
        return Err(err("no JPEG start-of-image marker".into()));
    }
    if end < 4 || jpeg[end - 2..end] != [0xFF, 0xD9] {
        return Err(err(format!(
            "truncated: no end-of-image marker ({} bytes)",
            jpeg.len()
        )));
    }
    let dec = JpegDecoder::new(Cursor::new(&jpeg[..end])).map_err(|e| err(e.to_string()))?;
    let (w, h) = dec.dimensions();
    if (w, h) != (width, height) {
        return Err(CaptureError::FrameShape {
            camera: camera.to_string(),
            expected: format!("mjpeg {width}x{height}"),
            found: format!("mjpeg {w}x{h}"),
        });
    }
    if dec.color_type() != image::ColorType::Rgb8 {
        return Err(err(format!(
            "colour type {:?}, expected 8-bit RGB",
            dec.color_type()
        )));
    }
    dec.read_image(rgb).map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(format: PixelFormat, w: u32, h: u32) -> StreamSpec {
        StreamSpec {
            camera: "CAM_TEST".into(),
            width: w,
            height: h,
            format,
        }
    }

    #[test]
    fn yuyv_grey_levels_and_primaries_convert_as_bt601() {
        // Y=16 is black, Y=235 white; U=V=128 no chroma.
        let mut rgb = [0u8; 6];
        yuyv_to_rgb(&[16, 128, 235, 128], &mut rgb);
        assert_eq!(rgb, [0, 0, 0, 255, 255, 255]);
        // BT.601 red (Y=81, U=90, V=240) comes back near (255, 0, 0).
        yuyv_to_rgb(&[81, 90, 81, 240], &mut rgb);
        assert!(rgb[0] >= 250 && rgb[1] <= 3 && rgb[2] <= 3, "{rgb:?}");
    }

    #[test]
    fn a_jpeg_round_trips_and_a_truncated_one_is_a_named_error() {
        let (w, h) = (64u32, 32u32);
        let img: Vec<u8> = (0..w * h * 3).map(|i| (i % 251) as u8).collect();
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode(&img, w, h, image::ExtendedColorType::Rgb8)
            .unwrap();
        let s = spec(PixelFormat::Mjpeg, w, h);
        let mut slot = FrameSlot::new(s.clone()).unwrap();
        let mut dec = Decoder::new(&s).unwrap();
        slot.fill(&jpeg, 1, 1).unwrap();
        let rgb = dec.decode(&slot).unwrap();
        assert_eq!(rgb.len(), img.len());
        slot.fill(&jpeg[..jpeg.len() / 2], 2, 2).unwrap();
        let Err(err) = dec.decode(&slot) else {
            panic!("a truncated JPEG decoded");
        };
        assert!(matches!(err, CaptureError::Jpeg { .. }), "{err}");
        assert!(err.to_string().contains("truncated"), "{err}");
        assert!(err.to_string().contains("CAM_TEST"), "{err}");
        // A JPEG of another size is a shape error, not a silent resize.
        let mut other = Vec::new();
        image::codecs::jpeg::JpegEncoder::new(&mut other)
            .encode(
                &img[..(32 * 32 * 3)],
                32,
                32,
                image::ExtendedColorType::Rgb8,
            )
            .unwrap();
        slot.fill(&other, 3, 3).unwrap();
        assert!(matches!(
            dec.decode(&slot),
            Err(CaptureError::FrameShape { .. })
        ));
    }

    #[test]
    fn raw_frames_of_the_wrong_length_are_refused_by_the_slot() {
        let s = spec(PixelFormat::Yuyv, 4, 2);
        let mut slot = FrameSlot::new(s).unwrap();
        let err = slot.fill(&[0; 15], 1, 1).unwrap_err();
        assert!(err.to_string().contains("expected 16"), "{err}");
        assert!(!slot.present);
        let odd = spec(PixelFormat::Yuyv, 5, 2);
        assert!(FrameSlot::new(odd).is_err());
    }
}
