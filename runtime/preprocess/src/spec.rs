//! What part of a camera image the model sees, and at what size.

use serde::{Deserialize, Serialize};

use crate::error::PreprocessError;

/// A crop of the source image, `[crop_x, crop_x + crop_w) x [crop_y, crop_y + crop_h)` in
/// pixels, area-resized to `out_w x out_h`. Output pixel `i` covers source pixels
/// `[crop_x + i * crop_w / out_w, crop_x + (i + 1) * crop_w / out_w)` (the same convention as
/// `bevloc_calib::Camera::cropped_resized`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreprocessSpec {
    /// Left edge of the crop, px.
    pub crop_x: u32,
    /// Top edge of the crop, px.
    pub crop_y: u32,
    /// Crop width, px.
    pub crop_w: u32,
    /// Crop height, px.
    pub crop_h: u32,
    /// Output width, px.
    pub out_w: u32,
    /// Output height, px.
    pub out_h: u32,
}

impl PreprocessSpec {
    /// The edge model's input from a 1600x900 nuScenes-like camera: rows 260..900 (the sky and
    /// the top of the image carry no map features) shrunk by exactly 5 in both axes to 320x128.
    pub const EDGE_1600X900: PreprocessSpec = PreprocessSpec {
        crop_x: 0,
        crop_y: 260,
        crop_w: 1600,
        crop_h: 640,
        out_w: 320,
        out_h: 128,
    };

    /// Checks that the spec fits a `src_w x src_h` image: positive sizes, the crop inside the
    /// image, the output no larger than the crop.
    pub fn validate(&self, src_w: u32, src_h: u32) -> Result<(), PreprocessError> {
        for (field, value) in [
            ("crop_w", self.crop_w),
            ("crop_h", self.crop_h),
            ("out_w", self.out_w),
            ("out_h", self.out_h),
        ] {
            if value == 0 {
                return Err(PreprocessError::Zero { field });
            }
        }
        let axes = [
            ("crop_x", self.crop_x, "crop_w", self.crop_w, "width", src_w),
            (
                "crop_y",
                self.crop_y,
                "crop_h",
                self.crop_h,
                "height",
                src_h,
            ),
        ];
        for (field, start, size_field, size, axis, source_size) in axes {
            let end = u64::from(start) + u64::from(size);
            if end > u64::from(source_size) {
                return Err(PreprocessError::CropOutside {
                    field,
                    size_field,
                    end,
                    axis,
                    source_size,
                });
            }
        }
        for (field, out, crop) in [
            ("out_w", self.out_w, self.crop_w),
            ("out_h", self.out_h, self.crop_h),
        ] {
            if out > crop {
                return Err(PreprocessError::Upscale { field, out, crop });
            }
        }
        Ok(())
    }

    /// Source pixels per output pixel, horizontally.
    pub fn scale_x(&self) -> f64 {
        f64::from(self.crop_w) / f64::from(self.out_w)
    }

    /// Source pixels per output pixel, vertically.
    pub fn scale_y(&self) -> f64 {
        f64::from(self.crop_h) / f64::from(self.out_h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_spec_is_an_exact_factor_of_five() {
        let s = PreprocessSpec::EDGE_1600X900;
        assert_eq!(s.validate(1600, 900), Ok(()));
        assert_eq!((s.scale_x(), s.scale_y()), (5.0, 5.0));
        assert_eq!(s.crop_y + s.crop_h, 900);
    }

    #[test]
    fn zero_sizes_are_named() {
        let s = PreprocessSpec {
            out_h: 0,
            ..PreprocessSpec::EDGE_1600X900
        };
        assert_eq!(
            s.validate(1600, 900),
            Err(PreprocessError::Zero { field: "out_h" })
        );
    }

    #[test]
    fn crop_outside_the_source_is_named() {
        let s = PreprocessSpec::EDGE_1600X900;
        let err = s.validate(1600, 720).unwrap_err();
        assert_eq!(
            err,
            PreprocessError::CropOutside {
                field: "crop_y",
                size_field: "crop_h",
                end: 900,
                axis: "height",
                source_size: 720
            }
        );
        let s = PreprocessSpec {
            crop_x: u32::MAX,
            ..PreprocessSpec::EDGE_1600X900
        };
        assert!(matches!(
            s.validate(1600, 900),
            Err(PreprocessError::CropOutside {
                field: "crop_x",
                ..
            })
        ));
    }

    #[test]
    fn upscaling_is_refused() {
        let s = PreprocessSpec {
            out_w: 1601,
            ..PreprocessSpec::EDGE_1600X900
        };
        assert_eq!(
            s.validate(1600, 900),
            Err(PreprocessError::Upscale {
                field: "out_w",
                out: 1601,
                crop: 1600
            })
        );
    }
}
