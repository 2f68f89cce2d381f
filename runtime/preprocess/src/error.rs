//! Errors of preprocessing: a spec that does not fit its source, or buffers of the wrong size.

use bevloc_core::ErrorKind;

/// What is wrong with a preprocessing spec or its buffers. Each names the field or buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PreprocessError {
    /// A crop or output size is zero.
    #[error("preprocess spec: `{field}` must be positive")]
    Zero {
        /// The spec field at fault.
        field: &'static str,
    },

    /// The crop reaches past the source image.
    #[error(
        "preprocess spec: `{field}` + `{size_field}` = {end} exceeds the source {axis} {source_size}"
    )]
    CropOutside {
        /// The offset field (`crop_x` or `crop_y`).
        field: &'static str,
        /// The size field added to it (`crop_w` or `crop_h`).
        size_field: &'static str,
        /// Where the crop ends, px.
        end: u64,
        /// `width` or `height`.
        axis: &'static str,
        /// The source image's size along that axis, px.
        source_size: u32,
    },

    /// The output is larger than the crop: area averaging only shrinks.
    #[error(
        "preprocess spec: `{field}` = {out} exceeds the crop's {crop} px; area resizing only shrinks"
    )]
    Upscale {
        /// `out_w` or `out_h`.
        field: &'static str,
        /// The requested output size, px.
        out: u32,
        /// The crop size along that axis, px.
        crop: u32,
    },

    /// The crop/output ratios are so awkward (nearly coprime sizes) that the exact weights no
    /// longer fit 32-bit accumulators: their common denominator exceeds 2^24.
    #[error(
        "preprocess spec: the resize {crop_w}x{crop_h} -> {out_w}x{out_h} needs a weight denominator of {denominator} (> 2^24); pick sizes with a larger common divisor"
    )]
    RatioTooFine {
        /// `crop_w`.
        crop_w: u32,
        /// `crop_h`.
        crop_h: u32,
        /// `out_w`.
        out_w: u32,
        /// `out_h`.
        out_h: u32,
        /// `crop_w / gcd(crop_w, out_w) * crop_h / gcd(crop_h, out_h)`.
        denominator: u64,
    },

    /// The image's byte length does not fit `usize` on this target.
    #[error("{buffer} image {width}x{height} RGB is too large for this target")]
    TooLarge {
        /// `source` or `output`.
        buffer: &'static str,
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },

    /// A buffer passed to [`crate::Resizer::run`] has the wrong length.
    #[error("{buffer} buffer holds {actual} bytes, expected {expected} (width x height x 3, RGB)")]
    BufferLength {
        /// `source` or `output`.
        buffer: &'static str,
        /// Bytes it must hold.
        expected: usize,
        /// Bytes it holds.
        actual: usize,
    },
}

impl PreprocessError {
    /// The kind of failure: a crop or resize that does not fit the camera, or a buffer of the
    /// wrong length, is the caller's input.
    pub fn kind(&self) -> ErrorKind {
        ErrorKind::Input
    }
}
