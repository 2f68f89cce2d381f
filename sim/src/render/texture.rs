//! World-space value noise and counter-based per-pixel noise.
//!
//! The value noise is one fixed 256x256 tile of lattice values, bilinearly interpolated and
//! sampled at several scales and offsets (the offsets come from the look's seed), so a
//! lookup costs four reads. Sensor noise hashes `(seed, camera, pixel, channel)`, so it does
//! not depend on the order in which pixels are rendered.

use crate::scene::ground::floor_fast;
use crate::scene::hash64;

const TILE: usize = 256;
const MASK: i32 = TILE as i32 - 1;

/// A wrapping tile of lattice values in `[-1, 1]`.
#[derive(Debug, Clone)]
pub(crate) struct NoiseTile {
    values: Vec<f32>,
}

impl NoiseTile {
    /// The tile; fixed for all renders (seeds only move and scale the lookups).
    pub fn new() -> NoiseTile {
        let values = (0..TILE * TILE)
            .map(|i| {
                let h = hash64(0x7E57_0000 ^ i as u64);
                (h >> 40) as f32 / (1u64 << 23) as f32 - 1.0
            })
            .collect();
        NoiseTile { values }
    }

    /// Value noise at `(x, y)` in lattice units: about 0 mean, features one unit across.
    #[inline(always)]
    pub fn at(&self, x: f32, y: f32) -> f32 {
        let (fx, fy) = (floor_fast(x), floor_fast(y));
        let (tx, ty) = (x - fx, y - fy);
        // Wrap before converting: far coordinates must not saturate the integer cast.
        let ix = (fx as i64 & MASK as i64) as i32;
        let iy = (fy as i64 & MASK as i64) as i32;
        let (ix1, iy1) = ((ix + 1) & MASK, (iy + 1) & MASK);
        let v = |x: i32, y: i32| -> f32 {
            // In range by the masks above.
            self.values
                .get((y as usize) * TILE + x as usize)
                .copied()
                .unwrap_or(0.0)
        };
        let a = v(ix, iy) + (v(ix1, iy) - v(ix, iy)) * tx;
        let b = v(ix, iy1) + (v(ix1, iy1) - v(ix, iy1)) * tx;
        a + (b - a) * ty
    }
}

/// An approximately standard-normal value from a hash (Irwin-Hall sum of four 16-bit
/// uniforms, rescaled: unit variance, tails cut at +-3.46).
#[inline(always)]
pub(crate) fn gaussian(h: u64) -> f32 {
    let s = (h & 0xFFFF) + ((h >> 16) & 0xFFFF) + ((h >> 32) & 0xFFFF) + (h >> 48);
    (s as f32 / 65536.0 - 2.0) * 3.0f32.sqrt()
}

/// A uniform value in `[0, 1)` from the top bits of a hash.
#[inline(always)]
pub(crate) fn unit(h: u64) -> f32 {
    (h >> 40) as f32 / (1u64 << 24) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_noise_is_continuous_bounded_and_centred() {
        let t = NoiseTile::new();
        let mut sum = 0.0f64;
        let n = 20_000;
        for i in 0..n {
            let (x, y) = (i as f32 * 0.37, i as f32 * 0.11 - 500.0);
            let v = t.at(x, y);
            assert!((-1.0..=1.0).contains(&v));
            assert!((t.at(x + 1e-3, y) - v).abs() < 0.01, "continuous");
            sum += v as f64;
        }
        assert!((sum / n as f64).abs() < 0.03, "mean {}", sum / n as f64);
        // Periodic with the tile, and finite far away.
        assert!((t.at(3.3, 4.4) - t.at(3.3 + 256.0, 4.4)).abs() < 1e-4);
        assert!(t.at(1.0e12, -1.0e12).is_finite());
    }

    #[test]
    fn gaussian_has_unit_variance() {
        let n = 100_000;
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for i in 0..n {
            let g = gaussian(hash64(i)) as f64;
            s += g;
            s2 += g * g;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(
            mean.abs() < 0.02 && (var - 1.0).abs() < 0.03,
            "mean {mean} var {var}"
        );
    }
}
