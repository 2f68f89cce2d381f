//! Crop and area-average resize of interleaved RGB8 images in exact integer arithmetic.
//!
//! Along one axis, a crop of `n` source pixels shrinks to `m` output pixels. In units of
//! `1 / (n * m)` of the crop, source pixel `j` covers `[j*m, (j+1)*m)` and output pixel `i`
//! covers `[i*n, (i+1)*n)`; the weight of `j` in `i` is their overlap, divided by
//! `g = gcd(n, m)` to keep the numbers small. Every output pixel's weights then sum to exactly
//! `n / g`, so an output value is the exact area average
//! `sum(wx * wy * p) / ((n_x / g_x) * (n_y / g_y))`, rounded half up. No floating point and no
//! per-axis rounding: x86 and aarch64 give the same bytes, and an integer factor is an exact box
//! average (factor 5: every weight is 1 and the denominator 25).

use alloc::vec::Vec;

use crate::error::PreprocessError;
use crate::spec::PreprocessSpec;

/// Largest common weight denominator: `255 * 2^24 + 2^23` still fits a `u32` accumulator.
const MAX_DENOMINATOR: u64 = 1 << 24;

/// Bytes per pixel: interleaved R, G, B.
const CHANNELS: usize = 3;

/// The weights of one axis, as a compressed row per output pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Axis {
    /// First source pixel (absolute, crop offset included) of each output pixel.
    first: Vec<u32>,
    /// `weights[offsets[i]..offsets[i + 1]]` are output pixel `i`'s weights.
    offsets: Vec<u32>,
    /// Overlaps divided by `gcd(n, m)`; each output's sum to [`Axis::denominator`].
    weights: Vec<u32>,
    /// `n / gcd(n, m)`.
    denominator: u32,
}

impl Axis {
    /// Weights for `n` source pixels from `start` shrunk to `m` (`1 <= m <= n`, checked by
    /// [`PreprocessSpec::validate`]).
    fn new(start: u32, n: u32, m: u32) -> Axis {
        let (n64, m64) = (u64::from(n), u64::from(m));
        let g = gcd(n64, m64);
        let mut first = Vec::with_capacity(m as usize);
        let mut offsets = Vec::with_capacity(m as usize + 1);
        let mut weights = Vec::with_capacity(m as usize * (n.div_ceil(m) as usize + 1));
        offsets.push(0);
        for i in 0..m64 {
            let (lo, hi) = (i * n64, (i + 1) * n64);
            let (j0, j1) = (lo / m64, hi.div_ceil(m64));
            // Fits u32: j0 < n and start + n <= source size (validated).
            first.push(start + j0 as u32);
            for j in j0..j1 {
                let overlap = hi.min((j + 1) * m64) - lo.max(j * m64);
                weights.push((overlap / g) as u32);
            }
            offsets.push(weights.len() as u32);
        }
        Axis {
            first,
            offsets,
            weights,
            denominator: (n64 / g) as u32,
        }
    }

    /// First source pixel and weights of output pixel `i`.
    #[inline]
    fn taps(&self, i: usize) -> (usize, &[u32]) {
        let (a, b) = (self.offsets[i] as usize, self.offsets[i + 1] as usize);
        (self.first[i] as usize, &self.weights[a..b])
    }
}

/// Greatest common divisor (Euclid).
fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// A crop-and-resize of one source size, with its weight tables built once. [`Resizer::run`]
/// then allocates nothing, so one `Resizer` serves every frame of every camera of that size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resizer {
    spec: PreprocessSpec,
    src_w: u32,
    src_h: u32,
    src_len: usize,
    dst_len: usize,
    x: Axis,
    y: Axis,
    /// `x.denominator * y.denominator`: the sum of every output pixel's 2-D weights.
    denominator: u32,
}

impl Resizer {
    /// Validates `spec` against a `src_w x src_h` source and builds the weight tables.
    pub fn new(spec: PreprocessSpec, src_w: u32, src_h: u32) -> Result<Resizer, PreprocessError> {
        spec.validate(src_w, src_h)?;
        let rgb_len = |buffer, width: u32, height: u32| {
            (width as usize)
                .checked_mul(height as usize)
                .and_then(|p| p.checked_mul(CHANNELS))
                .ok_or(PreprocessError::TooLarge {
                    buffer,
                    width,
                    height,
                })
        };
        let src_len = rgb_len("source", src_w, src_h)?;
        let dst_len = rgb_len("output", spec.out_w, spec.out_h)?;
        let dx = u64::from(spec.crop_w) / gcd(u64::from(spec.crop_w), u64::from(spec.out_w));
        let dy = u64::from(spec.crop_h) / gcd(u64::from(spec.crop_h), u64::from(spec.out_h));
        if dx * dy > MAX_DENOMINATOR {
            return Err(PreprocessError::RatioTooFine {
                crop_w: spec.crop_w,
                crop_h: spec.crop_h,
                out_w: spec.out_w,
                out_h: spec.out_h,
                denominator: dx * dy,
            });
        }
        let x = Axis::new(spec.crop_x, spec.crop_w, spec.out_w);
        let y = Axis::new(spec.crop_y, spec.crop_h, spec.out_h);
        Ok(Resizer {
            spec,
            src_w,
            src_h,
            src_len,
            dst_len,
            x,
            y,
            denominator: (dx * dy) as u32,
        })
    }

    /// The spec this resizer applies.
    pub fn spec(&self) -> &PreprocessSpec {
        &self.spec
    }

    /// Bytes of the source buffer: `src_w * src_h * 3`.
    pub fn src_len(&self) -> usize {
        self.src_len
    }

    /// Bytes of the output buffer: `out_w * out_h * 3`.
    pub fn dst_len(&self) -> usize {
        self.dst_len
    }

    /// Crops and resizes `src_rgb8` (`src_w x src_h`, interleaved RGB, rows top to bottom,
    /// no padding) into `dst_rgb8` (`out_w x out_h`, same layout). Each output byte is the
    /// exact area average of its source footprint, rounded half up. Allocates nothing.
    pub fn run(&self, src_rgb8: &[u8], dst_rgb8: &mut [u8]) -> Result<(), PreprocessError> {
        if src_rgb8.len() != self.src_len {
            return Err(PreprocessError::BufferLength {
                buffer: "source",
                expected: self.src_len,
                actual: src_rgb8.len(),
            });
        }
        if dst_rgb8.len() != self.dst_len {
            return Err(PreprocessError::BufferLength {
                buffer: "output",
                expected: self.dst_len,
                actual: dst_rgb8.len(),
            });
        }
        let stride = self.src_w as usize * CHANNELS;
        let out_w = self.spec.out_w as usize;
        let half = self.denominator / 2;
        // The tables only address pixels inside the validated crop, and the buffer lengths
        // were checked above, so the slicing below stays in bounds.
        for (oy, dst_row) in dst_rgb8.chunks_exact_mut(out_w * CHANNELS).enumerate() {
            let (row0, wy) = self.y.taps(oy);
            for (ox, dst_px) in dst_row.chunks_exact_mut(CHANNELS).enumerate() {
                let (col0, wx) = self.x.taps(ox);
                let mut acc = [0u32; CHANNELS];
                for (dy, &w_row) in wy.iter().enumerate() {
                    let start = (row0 + dy) * stride + col0 * CHANNELS;
                    let src = &src_rgb8[start..start + wx.len() * CHANNELS];
                    // At most 255 * x.denominator; times w_row summed, at most 255 * 2^24.
                    let mut row = [0u32; CHANNELS];
                    for (px, &w) in src.chunks_exact(CHANNELS).zip(wx) {
                        row[0] += w * u32::from(px[0]);
                        row[1] += w * u32::from(px[1]);
                        row[2] += w * u32::from(px[2]);
                    }
                    for c in 0..CHANNELS {
                        acc[c] += w_row * row[c];
                    }
                }
                for c in 0..CHANNELS {
                    // floor(acc / d + 1/2): for odd d no value lies exactly halfway, and for
                    // even d, d / 2 is exact, so integer (acc + d/2) / d rounds half up.
                    dst_px[c] = ((acc[c] + half) / self.denominator) as u8;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use alloc::string::ToString;
    use alloc::vec;
    use alloc::vec::Vec;

    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn spec(
        crop_x: u32,
        crop_y: u32,
        crop_w: u32,
        crop_h: u32,
        out_w: u32,
        out_h: u32,
    ) -> PreprocessSpec {
        PreprocessSpec {
            crop_x,
            crop_y,
            crop_w,
            crop_h,
            out_w,
            out_h,
        }
    }

    /// A reproducible noise image.
    fn noise(w: u32, h: u32, seed: u64) -> Vec<u8> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..w as usize * h as usize * CHANNELS)
            .map(|_| rng.random())
            .collect()
    }

    fn resize(s: PreprocessSpec, w: u32, h: u32, src: &[u8]) -> Vec<u8> {
        let r = Resizer::new(s, w, h).unwrap();
        let mut dst = vec![0u8; r.dst_len()];
        r.run(src, &mut dst).unwrap();
        dst
    }

    /// Area average computed the obvious way in floating point: integrate each output pixel's
    /// footprint over the source pixels, then round half up.
    fn float_area_average(s: PreprocessSpec, w: u32, src: &[u8]) -> Vec<u8> {
        let (sx, sy) = (s.scale_x(), s.scale_y());
        let mut out = Vec::new();
        for oy in 0..s.out_h {
            for ox in 0..s.out_w {
                let (x0, x1) = (ox as f64 * sx, (ox + 1) as f64 * sx);
                let (y0, y1) = (oy as f64 * sy, (oy + 1) as f64 * sy);
                let mut sum = [0.0f64; CHANNELS];
                for j in (y0.floor() as u32)..(y1.ceil() as u32) {
                    let wy = y1.min(j as f64 + 1.0) - y0.max(j as f64);
                    for i in (x0.floor() as u32)..(x1.ceil() as u32) {
                        let wx = x1.min(i as f64 + 1.0) - x0.max(i as f64);
                        let at = (((s.crop_y + j) * w + s.crop_x + i) as usize) * CHANNELS;
                        for c in 0..CHANNELS {
                            sum[c] += wx * wy * src[at + c] as f64;
                        }
                    }
                }
                for v in sum {
                    out.push((v / (sx * sy) + 0.5).floor() as u8);
                }
            }
        }
        out
    }

    #[test]
    fn constant_image_stays_constant() {
        for s in [
            PreprocessSpec::EDGE_1600X900,
            spec(3, 7, 1597, 889, 333, 200),
            spec(0, 0, 1600, 900, 1600, 900),
        ] {
            for value in [0u8, 1, 128, 254, 255] {
                let src = vec![value; 1600 * 900 * 3];
                let dst = resize(s, 1600, 900, &src);
                assert!(dst.iter().all(|&v| v == value), "{s:?} value {value}");
            }
        }
    }

    #[test]
    fn integer_factor_equals_the_float_box_average_exactly() {
        // The brief allows +-1; the integer path is the exact average, so it matches a float
        // box average (whose ties are exactly representable) byte for byte.
        let src = noise(1600, 900, 1);
        let s = PreprocessSpec::EDGE_1600X900;
        let fast = resize(s, 1600, 900, &src);
        let mut naive = Vec::with_capacity(fast.len());
        for oy in 0..128usize {
            for ox in 0..320usize {
                for c in 0..CHANNELS {
                    let mut sum = 0u32;
                    for dy in 0..5 {
                        for dx in 0..5 {
                            sum += src[((260 + oy * 5 + dy) * 1600 + ox * 5 + dx) * 3 + c] as u32;
                        }
                    }
                    naive.push((sum as f64 / 25.0 + 0.5).floor() as u8);
                }
            }
        }
        assert_eq!(fast, naive);
    }

    #[test]
    fn non_integer_ratio_is_within_one_of_the_float_area_average() {
        let src = noise(640, 480, 2);
        for s in [
            spec(10, 20, 600, 450, 250, 190),
            spec(0, 0, 640, 480, 427, 321),
            spec(1, 1, 7, 5, 3, 2),
        ] {
            let fast = resize(s, 640, 480, &src);
            let float = float_area_average(s, 640, &src);
            let worst = fast
                .iter()
                .zip(&float)
                .map(|(&a, &b)| (a as i32 - b as i32).abs())
                .max()
                .unwrap();
            assert!(worst <= 1, "{s:?}: {worst}");
            // Off by one only where float rounding meets a tie; almost every byte is equal.
            let differ = fast.iter().zip(&float).filter(|(a, b)| a != b).count();
            assert!(
                differ * 1000 <= fast.len(),
                "{s:?}: {differ} of {} differ",
                fast.len()
            );
        }
    }

    #[test]
    fn gradient_known_values() {
        // Red = column, green = row, blue = 200 - column, over an 8x4 image.
        let (w, h) = (8u32, 4u32);
        let mut src = Vec::new();
        for y in 0..h {
            for x in 0..w {
                src.extend_from_slice(&[x as u8, y as u8 * 10, 200 - x as u8]);
            }
        }
        // Factor 2: columns (0, 1) -> 0.5 -> 1 (half up), (2, 3) -> 2.5 -> 3; rows (0, 10) -> 5.
        let dst = resize(spec(0, 0, 8, 4, 4, 2), w, h, &src);
        assert_eq!(&dst[..12], &[1, 5, 200, 3, 5, 198, 5, 5, 196, 7, 5, 194]);
        assert_eq!(&dst[12..15], &[1, 25, 200]);

        // Ratio 3 -> 2 on columns 1..4 (values 1, 2, 3): output 0 = (1 + 2/2) / 1.5 = 4/3 -> 1,
        // output 1 = (2/2 + 3) / 1.5 = 8/3 -> 3. Rows 2..3 only (one row kept: 20).
        let dst = resize(spec(1, 2, 3, 1, 2, 1), w, h, &src);
        assert_eq!(dst, [1, 20, 199, 3, 20, 197]);

        // A crop without resize copies the pixels.
        let dst = resize(spec(5, 3, 2, 1, 2, 1), w, h, &src);
        assert_eq!(dst, [5, 30, 195, 6, 30, 194]);
    }

    #[test]
    fn weights_of_an_integer_factor_are_uniform() {
        let r = Resizer::new(PreprocessSpec::EDGE_1600X900, 1600, 900).unwrap();
        assert_eq!(r.denominator, 25);
        assert!(r.x.weights.iter().chain(&r.y.weights).all(|&w| w == 1));
        assert_eq!(r.y.taps(0), (260, &[1, 1, 1, 1, 1][..]));
        assert_eq!(r.x.taps(319), (1595, &[1, 1, 1, 1, 1][..]));
    }

    #[test]
    fn weights_of_a_fractional_ratio_sum_to_the_denominator() {
        let a = Axis::new(4, 7, 3);
        assert_eq!(a.denominator, 7);
        // Output 0 covers [0, 7/3): pixels 0, 1 fully (3/3 each), 2 one third.
        assert_eq!(a.taps(0), (4, &[3, 3, 1][..]));
        assert_eq!(a.taps(1), (6, &[2, 3, 2][..]));
        assert_eq!(a.taps(2), (8, &[1, 3, 3][..]));
    }

    #[test]
    fn buffer_length_errors_name_expected_and_actual() {
        let r = Resizer::new(PreprocessSpec::EDGE_1600X900, 1600, 900).unwrap();
        assert_eq!((r.src_len(), r.dst_len()), (1600 * 900 * 3, 320 * 128 * 3));
        let src = vec![0u8; r.src_len()];
        let mut dst = vec![0u8; r.dst_len()];
        let err = r.run(&src[1..], &mut dst).unwrap_err();
        assert_eq!(
            err,
            PreprocessError::BufferLength {
                buffer: "source",
                expected: 4_320_000,
                actual: 4_319_999
            }
        );
        assert_eq!(
            err.to_string(),
            "source buffer holds 4319999 bytes, expected 4320000 (width x height x 3, RGB)"
        );
        let mut short = vec![0u8; 10];
        let err = r.run(&src, &mut short).unwrap_err();
        assert_eq!(
            err,
            PreprocessError::BufferLength {
                buffer: "output",
                expected: 122_880,
                actual: 10
            }
        );
    }

    #[test]
    fn bad_specs_are_refused_at_construction() {
        let err = Resizer::new(PreprocessSpec::EDGE_1600X900, 1280, 720).unwrap_err();
        assert!(
            matches!(
                err,
                PreprocessError::CropOutside {
                    field: "crop_x",
                    ..
                }
            ),
            "{err}"
        );
        assert!(
            err.to_string()
                .contains("`crop_x` + `crop_w` = 1600 exceeds the source width 1280"),
            "{err}"
        );
        // Nearly coprime sizes need a common denominator beyond 32-bit accumulators.
        let err = Resizer::new(spec(0, 0, 4099, 4097, 4098, 4096), 4099, 4097).unwrap_err();
        assert!(
            matches!(err, PreprocessError::RatioTooFine { denominator, .. } if denominator == 4099 * 4097),
            "{err}"
        );
    }

    #[test]
    fn same_input_gives_identical_bytes() {
        // Knuth's multiplicative hash as the source: independent of any RNG crate's stream.
        let src: Vec<u8> = (0..1600u32 * 900 * 3)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
            .collect();
        let r = Resizer::new(PreprocessSpec::EDGE_1600X900, 1600, 900).unwrap();
        let (mut a, mut b) = (vec![0u8; r.dst_len()], vec![0xAAu8; r.dst_len()]);
        r.run(&src, &mut a).unwrap();
        r.run(&src, &mut b).unwrap();
        assert_eq!(a, b);
        // A fixed fingerprint of the output: guards against arithmetic changes that would make
        // the runtime and the datasets written before them disagree.
        let fnv = a.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &v| {
            (h ^ v as u64).wrapping_mul(0x0100_0000_01b3)
        });
        assert_eq!(fnv, FINGERPRINT);
    }

    /// FNV-1a of the EDGE_1600X900 output of the hash image above. Computed independently with
    /// numpy (5x5 block sums, `(2 * sum + 25) // 50`); a change here means datasets written
    /// before it no longer match the runtime.
    const FINGERPRINT: u64 = 7_335_967_543_587_681_780;

    #[test]
    fn largest_accumulators_do_not_overflow() {
        // All-255 with the largest allowed denominator, 4096 * 4096 = 2^24.
        let s = spec(0, 0, 4096, 4096, 4095, 1);
        let r = Resizer::new(s, 4096, 4096).unwrap();
        assert_eq!(r.denominator, 1 << 24);
        let src = vec![255u8; r.src_len()];
        let mut dst = vec![0u8; r.dst_len()];
        r.run(&src, &mut dst).unwrap();
        assert!(dst.iter().all(|&v| v == 255));
    }
}
