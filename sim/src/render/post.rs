//! From summed samples to 8-bit pixels: average, blur, sensor noise, quantisation.
//!
//! Blur and noise act on output pixels, with sizes scaled by the camera's focal length over
//! [`REFERENCE_FOCAL_PX`]: a camera with five times the focal length gets five times the blur
//! sigma and noise sigma, which an area resize by five brings back to the reference.

use crate::look::{Look, REFERENCE_FOCAL_PX};
use crate::scene::hash64;

use super::texture::gaussian;

/// Turns `acc` (RGB per pixel, `[0, 1]`) into `out` (RGB8).
pub(crate) fn finish(
    acc: &mut [f32],
    width: usize,
    height: usize,
    focal_px: f32,
    look: &Look,
    camera_index: usize,
    out: &mut [u8],
) {
    let scale = focal_px / REFERENCE_FOCAL_PX;
    let blur = look.blur_sigma_px * scale;
    if blur > 0.05 {
        gaussian_blur(acc, width, height, blur);
    }
    let sigma = look.sensor_noise_sigma * scale;
    let stream = hash64(look.seed ^ 0x5E_2503) ^ hash64(0xCA3E_0000 + camera_index as u64);
    for (i, (o, v)) in out.iter_mut().zip(acc.iter()).enumerate() {
        let mut g = *v * 255.0;
        if sigma > 0.0 {
            g += sigma * gaussian(hash64(stream ^ i as u64));
        }
        // Round half up (the value is non-negative after the clamp); `as` truncates.
        *o = (g.clamp(0.0, 255.0) + 0.5) as u8;
    }
}

/// Separable Gaussian blur of an RGB float image, edges clamped.
fn gaussian_blur(img: &mut [f32], width: usize, height: usize, sigma: f32) {
    let radius = (3.0 * sigma).ceil() as isize;
    let mut kernel: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = kernel.iter().sum();
    for k in kernel.iter_mut() {
        *k /= sum;
    }
    let mut tmp = vec![0.0f32; img.len()];
    let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    for y in 0..height {
        for x in 0..width {
            let mut a = [0.0f32; 3];
            for (j, kv) in kernel.iter().enumerate() {
                let sx = clamp(x as isize + j as isize - radius, width);
                let s = (y * width + sx) * 3;
                for c in 0..3 {
                    a[c] += kv * img[s + c];
                }
            }
            tmp[(y * width + x) * 3..(y * width + x) * 3 + 3].copy_from_slice(&a);
        }
    }
    for y in 0..height {
        for x in 0..width {
            let mut a = [0.0f32; 3];
            for (j, kv) in kernel.iter().enumerate() {
                let sy = clamp(y as isize + j as isize - radius, height);
                let s = (sy * width + x) * 3;
                for c in 0..3 {
                    a[c] += kv * tmp[s + c];
                }
            }
            img[(y * width + x) * 3..(y * width + x) * 3 + 3].copy_from_slice(&a);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_and_clamping() {
        let mut acc = vec![0.5, 0.25, 2.0];
        let mut out = [0u8; 3];
        finish(&mut acc, 1, 1, 256.0, &Look::plain(), 0, &mut out);
        assert_eq!(out, [128, 64, 255]);
    }

    #[test]
    fn blur_keeps_the_mean_and_spreads_an_impulse() {
        let (w, h) = (21, 21);
        let mut img = vec![0.0f32; w * h * 3];
        img[(10 * w + 10) * 3] = 1.0;
        gaussian_blur(&mut img, w, h, 1.5);
        let total: f32 = img.iter().step_by(3).sum();
        assert!((total - 1.0).abs() < 1e-4);
        assert!(img[(10 * w + 10) * 3] < 0.2 && img[(10 * w + 12) * 3] > 0.01);
        assert_eq!(img[(10 * w + 10) * 3 + 1], 0.0, "channels stay apart");
    }

    #[test]
    fn noise_scales_with_focal_length_and_is_repeatable() {
        let mut look = Look::plain();
        look.sensor_noise_sigma = 2.0;
        let n = 20_000;
        let run = |focal: f32, cam: usize| {
            let mut acc = vec![0.5f32; n * 3];
            let mut out = vec![0u8; n * 3];
            finish(&mut acc, n, 1, focal, &look, cam, &mut out);
            out
        };
        let sd = |v: &[u8]| {
            let m = v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
            (v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        let a = run(256.0, 0);
        assert_eq!(a, run(256.0, 0));
        assert_ne!(a, run(256.0, 1), "cameras get their own noise");
        let (s1, s5) = (sd(&a), sd(&run(1280.0, 0)));
        assert!((s1 - 2.0).abs() < 0.2, "{s1}");
        assert!((s5 - 10.0).abs() < 0.6, "{s5}");
    }
}
