//! Camera images in a shard: each model-input RGB image compressed on its own, so a reader
//! decodes one camera of one sample without touching the rest.

use image::ImageEncoder;
use serde::{Deserialize, Serialize};

/// How the images of a dataset are compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "codec", rename_all = "snake_case")]
pub enum ImageCodec {
    /// Baseline JPEG (the `image` crate's encoder, 4:2:0 chroma subsampling) at `quality`.
    Jpeg { quality: u8 },
    /// Lossless PNG (the `image` crate's encoder, fast compression, adaptive filter).
    Png,
}

impl ImageCodec {
    /// The default: JPEG at quality 95 (see `sim/README.md`, "Datasets", for the size
    /// and error figures that chose it over PNG).
    pub const DEFAULT: ImageCodec = ImageCodec::Jpeg { quality: 95 };

    /// True if the quality is one the encoder takes (1..=100).
    pub fn is_valid(&self) -> bool {
        match *self {
            ImageCodec::Jpeg { quality } => (1..=100).contains(&quality),
            ImageCodec::Png => true,
        }
    }

    /// The shard tensor holding the concatenated encoded images.
    pub fn tensor_name(&self) -> &'static str {
        match self {
            ImageCodec::Jpeg { .. } => "images_jpeg",
            ImageCodec::Png => "images_png",
        }
    }

    /// Compresses one `w x h` RGB8 image (row-major, `w * h * 3` bytes).
    pub fn encode(&self, rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, image::ImageError> {
        let mut out = Vec::with_capacity(rgb.len() / 8);
        match *self {
            ImageCodec::Jpeg { quality } => image::codecs::jpeg::JpegEncoder::new_with_quality(
                &mut out, quality,
            )
            .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)?,
            ImageCodec::Png => image::codecs::png::PngEncoder::new_with_quality(
                &mut out,
                image::codecs::png::CompressionType::Fast,
                image::codecs::png::FilterType::Adaptive,
            )
            .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)?,
        }
        Ok(out)
    }
}

impl Default for ImageCodec {
    fn default() -> Self {
        ImageCodec::DEFAULT
    }
}

/// Decodes an encoded image back to RGB8 (tests and measurements; the loader uses Pillow).
pub fn decode_rgb(bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), image::ImageError> {
    let img = image::load_from_memory(bytes)?.to_rgb8();
    Ok((img.width(), img.height(), img.into_raw()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: u32, h: u32) -> Vec<u8> {
        (0..w * h)
            .flat_map(|i| {
                let (x, y) = (i % w, i / w);
                [(x * 255 / w) as u8, (y * 255 / h) as u8, 128]
            })
            .collect()
    }

    #[test]
    fn png_is_lossless_and_jpeg_is_close() {
        let rgb = gradient(64, 32);
        let png = ImageCodec::Png.encode(&rgb, 64, 32).unwrap();
        assert_eq!(decode_rgb(&png).unwrap(), (64, 32, rgb.clone()));
        let jpeg = ImageCodec::DEFAULT.encode(&rgb, 64, 32).unwrap();
        let (w, h, back) = decode_rgb(&jpeg).unwrap();
        assert_eq!((w, h), (64, 32));
        let mad = back
            .iter()
            .zip(&rgb)
            .map(|(a, b)| (*a as f64 - *b as f64).abs())
            .sum::<f64>()
            / rgb.len() as f64;
        assert!(mad < 2.0, "mean abs difference {mad}");
        assert!(!ImageCodec::Jpeg { quality: 0 }.is_valid());
    }
}
