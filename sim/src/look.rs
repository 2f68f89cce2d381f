//! The seeded randomisation of one sample: light, exposure, texture, wear, shadows, occluders,
//! sensor noise, blur and extrinsic jitter.
//!
//! A [`Look`] is plain data: [`Look::sample`] draws every field from one `ChaCha8Rng` seed in
//! a fixed order, and the renderer derives everything per pixel by hashing world positions,
//! element ids or `(seed, camera, pixel)` with that seed. So the same seed gives the same
//! images on any machine and thread count.
//!
//! Noise and blur are specified at a reference focal length of [`REFERENCE_FOCAL_PX`] pixels
//! (the model's input cameras: 1600x900 nuScenes-like cameras cropped and resized to 320x128
//! have fx ~ 253) and scale with the rendered camera's focal length, so that a native render
//! area-resized to the model's resolution has the same noise and blur statistics as a direct
//! model-resolution render.

// `!(x > 0.0)` is deliberate throughout: it rejects NaN, which `x <= 0.0` would let through.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use bevloc_calib::Rig;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::scene::hash64;

/// Focal length (pixels) at which [`Look::sensor_noise_sigma`] and [`Look::blur_sigma_px`] are
/// given.
pub const REFERENCE_FOCAL_PX: f32 = 256.0;

/// Largest extrinsic jitter that [`Look::sample`] draws: rotation about each axis, in radians
/// (0.3 degrees), and translation along each axis, in metres.
pub const MAX_JITTER_ROTATION_RAD: f32 = 0.3 * std::f32::consts::PI / 180.0;
pub const MAX_JITTER_TRANSLATION_M: f32 = 0.02;

/// The appearance of one sample. Colours are display-referred in `[0, 1]` before exposure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Look {
    /// Seeds every per-pixel and per-element choice of the render.
    pub seed: u64,
    /// Sun direction: azimuth counter-clockwise from map x (east), elevation above the horizon.
    pub sun_azimuth_rad: f32,
    pub sun_elevation_rad: f32,
    /// Direct light on a surface facing the sun, and the light every surface gets.
    pub sun_intensity: f32,
    pub ambient: f32,
    /// White balance of the light: below 6500 K warmer (redder), above colder (bluer).
    pub colour_temperature_k: f32,
    /// Gain applied to every colour.
    pub exposure: f32,
    /// Base grey of asphalt.
    pub asphalt_grey: f32,
    /// Amplitude of the world-space value-noise texture on every surface (0: flat colours).
    pub texture_contrast: f32,
    /// Brightness of paint.
    pub paint_brightness: f32,
    /// Share of paint area worn away (noise-thresholded per world position); 0: fresh paint.
    pub paint_wear: f32,
    /// Share of painted elements missing entirely (chosen by element id hash).
    pub dropped_paint_share: f32,
    /// Share of 10 m ground cells holding a soft shadow blob (trees, buildings out of view).
    pub shadow_blob_share: f32,
    /// Share of the direct sunlight a shadow's core blocks (0: none, 1: ambient light only).
    pub shadow_strength: f32,
    /// Other vehicles placed on road lanelets near the ego vehicle.
    pub vehicles: u32,
    /// Gaussian sensor noise, in 8-bit grey levels, at [`REFERENCE_FOCAL_PX`].
    pub sensor_noise_sigma: f32,
    /// Gaussian blur sigma in pixels at [`REFERENCE_FOCAL_PX`]; 0: sharp.
    pub blur_sigma_px: f32,
    /// Bounds of the extrinsic jitter of [`Look::jitter_rig`], per axis.
    pub jitter_rotation_rad: f32,
    pub jitter_translation_m: f32,
    /// Distance at which haze has covered 63 % of a surface; 0: no haze.
    pub fog_distance_m: f32,
}

impl Look {
    /// A clean look for geometry tests: high sun, neutral light, flat colours, no shadows,
    /// wear, occluders, noise, blur, haze or jitter.
    pub fn plain() -> Look {
        Look {
            seed: 0,
            sun_azimuth_rad: 0.8,
            sun_elevation_rad: 1.0,
            sun_intensity: 0.55,
            ambient: 0.5,
            colour_temperature_k: 6500.0,
            exposure: 1.0,
            asphalt_grey: 0.35,
            texture_contrast: 0.0,
            paint_brightness: 0.9,
            paint_wear: 0.0,
            dropped_paint_share: 0.0,
            shadow_blob_share: 0.0,
            shadow_strength: 0.0,
            vehicles: 0,
            sensor_noise_sigma: 0.0,
            blur_sigma_px: 0.0,
            jitter_rotation_rad: 0.0,
            jitter_translation_m: 0.0,
            fog_distance_m: 0.0,
        }
    }

    /// Draws a daytime look from `seed`.
    pub fn sample(seed: u64) -> Look {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let chance = |p: f32, rng: &mut ChaCha8Rng| rng.random::<f32>() < p;
        let sun_azimuth_rad = rng.random_range(0.0..std::f32::consts::TAU);
        let sun_elevation_rad = rng.random_range(12.0f32..70.0).to_radians();
        let sun_intensity = rng.random_range(0.35..0.65);
        let ambient = rng.random_range(0.35..0.6);
        let colour_temperature_k = rng.random_range(4500.0..8000.0);
        let exposure = rng.random_range(0.8..1.2);
        let asphalt_grey = rng.random_range(0.25..0.45);
        let texture_contrast = rng.random_range(0.04..0.14);
        let paint_brightness = rng.random_range(0.7..0.95);
        let paint_wear = if chance(0.5, &mut rng) {
            rng.random_range(0.05..0.4)
        } else {
            0.0
        };
        let dropped_paint_share = if chance(0.3, &mut rng) {
            rng.random_range(0.03..0.15)
        } else {
            0.0
        };
        let shadow_blob_share = if chance(0.6, &mut rng) {
            rng.random_range(0.1..0.6)
        } else {
            0.0
        };
        let shadow_strength = rng.random_range(0.5..0.9);
        let vehicles = rng.random_range(0..=6);
        let sensor_noise_sigma = rng.random_range(0.5..4.0);
        let blur_sigma_px = if chance(0.3, &mut rng) {
            rng.random_range(0.3..0.9)
        } else {
            0.0
        };
        let fog_distance_m = rng.random_range(250.0..900.0);
        Look {
            seed,
            sun_azimuth_rad,
            sun_elevation_rad,
            sun_intensity,
            ambient,
            colour_temperature_k,
            exposure,
            asphalt_grey,
            texture_contrast,
            paint_brightness,
            paint_wear,
            dropped_paint_share,
            shadow_blob_share,
            shadow_strength,
            vehicles,
            sensor_noise_sigma,
            blur_sigma_px,
            jitter_rotation_rad: MAX_JITTER_ROTATION_RAD,
            jitter_translation_m: MAX_JITTER_TRANSLATION_M,
            fog_distance_m,
        }
    }

    /// The rig the images of this look are made with: each camera's `vehicle_from_camera`
    /// turned by up to [`Look::jitter_rotation_rad`] about each vehicle axis (about the camera
    /// centre) and shifted by up to [`Look::jitter_translation_m`] along each. Camera `i`'s
    /// jitter depends only on the seed and `i`. Record this rig with the images.
    pub fn jitter_rig(&self, rig: &Rig) -> Rig {
        let mut out = rig.clone();
        for (i, cam) in out.cameras.iter_mut().enumerate() {
            let mut rng =
                ChaCha8Rng::seed_from_u64(hash64(self.seed ^ 0x0717_7E55) ^ hash64(i as u64));
            let r = self.jitter_rotation_rad.abs() as f64;
            let t = self.jitter_translation_m.abs() as f64;
            let mut draw = |m: f64| {
                if m > 0.0 {
                    rng.random_range(-m..=m)
                } else {
                    0.0
                }
            };
            let rot = Vector3::new(draw(r), draw(r), draw(r));
            let shift = Vector3::new(draw(t), draw(t), draw(t));
            let v = cam.vehicle_from_camera;
            cam.vehicle_from_camera = Isometry3::from_parts(
                Translation3::from(v.translation.vector + shift),
                UnitQuaternion::from_scaled_axis(rot) * v.rotation,
            );
        }
        out
    }

    /// True if the painted item with this id is missing in this look.
    pub fn paint_dropped(&self, id: u64) -> bool {
        if !(self.dropped_paint_share > 0.0) {
            return false;
        }
        let h = hash64(id ^ hash64(self.seed ^ 0xD50B));
        (h >> 40) as f32 / (1u64 << 24) as f32 <= self.dropped_paint_share
    }

    /// Linear RGB multipliers of the light's colour temperature (green = 1).
    pub fn white_balance(&self) -> [f32; 3] {
        kelvin_to_rgb(self.colour_temperature_k)
    }
}

/// Approximate colour of a black body (Tanner Helland's fit), normalised to green = 1, so a
/// 6500 K light is near neutral.
fn kelvin_to_rgb(k: f32) -> [f32; 3] {
    let t = (k.clamp(1500.0, 15000.0)) / 100.0;
    let r = if t <= 66.0 {
        255.0
    } else {
        329.7 * (t - 60.0).powf(-0.1332)
    };
    let g = if t <= 66.0 {
        99.47 * t.ln() - 161.12
    } else {
        288.12 * (t - 60.0).powf(-0.0755)
    };
    let b = if t >= 66.0 {
        255.0
    } else if t <= 19.0 {
        0.0
    } else {
        138.52 * (t - 10.0).ln() - 305.04
    };
    let g = g.clamp(1.0, 255.0);
    let reference = [255.0f32, 254.0, 250.0]; // the fit's value at 6500 K
    [
        (r.clamp(0.0, 255.0) / g) * (reference[1] / reference[0]),
        1.0,
        (b.clamp(0.0, 255.0) / g) * (reference[1] / reference[2]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevloc_calib::{Camera, Intrinsics};

    fn rig() -> Rig {
        let cam = |name: &str| Camera {
            name: name.into(),
            width: 16,
            height: 9,
            intrinsics: Intrinsics {
                fx: 10.0,
                fy: 10.0,
                cx: 8.0,
                cy: 4.5,
            },
            distortion: Default::default(),
            vehicle_from_camera: Isometry3::translation(1.0, 0.0, 1.5),
        };
        Rig {
            name: "r".into(),
            cameras: vec![cam("A"), cam("B")],
        }
    }

    #[test]
    fn same_seed_same_look_other_seed_other_look() {
        assert_eq!(Look::sample(7), Look::sample(7));
        assert_ne!(Look::sample(7), Look::sample(8));
        let l = Look::sample(7);
        assert!(l.sun_elevation_rad > 0.2 && l.sun_elevation_rad < 1.23);
        assert!(l.vehicles <= 6);
    }

    #[test]
    fn jitter_stays_within_bounds_and_is_per_camera() {
        let look = Look::sample(3);
        let base = rig();
        let j = look.jitter_rig(&base);
        assert_eq!(j, look.jitter_rig(&base));
        for (a, b) in base.cameras.iter().zip(&j.cameras) {
            let d = a.vehicle_from_camera.inverse() * b.vehicle_from_camera;
            assert!(d.rotation.angle() as f32 <= MAX_JITTER_ROTATION_RAD * 3f32.sqrt() + 1e-6);
            assert!(d.rotation.angle() > 0.0);
            let dt =
                b.vehicle_from_camera.translation.vector - a.vehicle_from_camera.translation.vector;
            assert!(dt.amax() <= MAX_JITTER_TRANSLATION_M as f64 + 1e-12 && dt.amax() > 0.0);
        }
        assert_ne!(
            j.cameras[0].vehicle_from_camera,
            j.cameras[1].vehicle_from_camera
        );
        assert_eq!(Look::plain().jitter_rig(&base), base);
    }

    #[test]
    fn dropped_paint_share_is_respected() {
        let mut look = Look::plain();
        assert!(!(0..1000).any(|id| look.paint_dropped(id)));
        look.dropped_paint_share = 0.1;
        let n = (0..10_000).filter(|&id| look.paint_dropped(id)).count();
        assert!((800..1200).contains(&n), "{n}");
    }

    #[test]
    fn colour_temperature_warms_and_cools() {
        let neutral = kelvin_to_rgb(6500.0);
        assert!(
            (neutral[0] - 1.0).abs() < 0.03 && (neutral[2] - 1.0).abs() < 0.03,
            "{neutral:?}"
        );
        let warm = kelvin_to_rgb(4000.0);
        let cold = kelvin_to_rgb(9000.0);
        assert!(warm[0] > warm[2] && cold[2] > cold[0]);
    }

    #[test]
    fn plain_look_round_trips_through_json() {
        let l = Look::sample(11);
        let s = serde_json::to_string(&l).unwrap();
        assert_eq!(serde_json::from_str::<Look>(&s).unwrap(), l);
    }
}
