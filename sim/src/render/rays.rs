//! Per-camera ray setup: where the camera stands in the scene frame and the viewing ray of
//! every sample of a `k x k`-supersampled sample grid.
//!
//! Sample `(sx, sy)` of a camera rendered with `k` samples per pixel side sits at pixel
//! `((sx + 0.5) / k - 0.5, (sy + 0.5) / k - 0.5)`: the grid is the camera's own
//! [`Camera::cropped_resized`] to `k` times its size, so that with an odd `k` the middle sample
//! of each pixel is its centre.

use std::sync::{Arc, Mutex};

use bevloc_calib::{Camera, Distortion};
use nalgebra::{Isometry2, Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};

/// A camera placed in the scene frame, with its sample grid.
pub(crate) struct CameraRays {
    /// The sample grid as a camera (`k` times the size of the rendered camera).
    pub grid: Camera,
    pub width: usize,
    pub height: usize,
    /// Camera centre in the scene frame.
    pub origin: [f32; 3],
    /// Scene-frame direction of a sample: `d0 + sx * du + sy * dv` (pinhole cameras), or the
    /// rotation applied to tabled camera-frame rays (distorted cameras).
    d0: [f32; 3],
    du: [f32; 3],
    dv: [f32; 3],
    rot: [[f32; 3]; 3],
    table: Option<Arc<Vec<[f32; 2]>>>,
    /// Camera-from-scene transform, for projecting primitives.
    camera_from_scene: Isometry3<f64>,
}

impl CameraRays {
    /// Sets up `camera` (with `k` samples per pixel side) at `world_from_vehicle`, in a scene
    /// frame whose origin is the map point `origin`.
    pub fn new(
        camera: &Camera,
        k: u32,
        world_from_vehicle: &Isometry2<f64>,
        origin: [f64; 2],
        cache: &RayCache,
    ) -> CameraRays {
        let grid = camera.cropped_resized(
            0,
            0,
            camera.width,
            camera.height,
            camera.width * k,
            camera.height * k,
        );
        let world_from_vehicle3 = Isometry3::from_parts(
            Translation3::new(
                world_from_vehicle.translation.x,
                world_from_vehicle.translation.y,
                0.0,
            ),
            UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                world_from_vehicle.rotation.angle(),
            ),
        );
        let scene_from_world = Isometry3::translation(-origin[0], -origin[1], 0.0);
        let scene_from_camera = scene_from_world * world_from_vehicle3 * camera.vehicle_from_camera;
        let r = scene_from_camera.rotation.to_rotation_matrix();
        let m = r.matrix();
        let rot = [
            [m[(0, 0)] as f32, m[(0, 1)] as f32, m[(0, 2)] as f32],
            [m[(1, 0)] as f32, m[(1, 1)] as f32, m[(1, 2)] as f32],
            [m[(2, 0)] as f32, m[(2, 1)] as f32, m[(2, 2)] as f32],
        ];
        let t = scene_from_camera.translation.vector;
        let k_ = &grid.intrinsics;
        let apply = |v: Vector3<f64>| -> [f32; 3] {
            let w = r * v;
            [w.x as f32, w.y as f32, w.z as f32]
        };
        let d0 = apply(Vector3::new(-k_.cx / k_.fx, -k_.cy / k_.fy, 1.0));
        let du = apply(Vector3::new(1.0 / k_.fx, 0.0, 0.0));
        let dv = apply(Vector3::new(0.0, 1.0 / k_.fy, 0.0));
        let table = match grid.distortion {
            Distortion::None => None,
            _ => Some(cache.rays(&grid)),
        };
        CameraRays {
            width: grid.width as usize,
            height: grid.height as usize,
            grid,
            origin: [t.x as f32, t.y as f32, t.z as f32],
            d0,
            du,
            dv,
            rot,
            table,
            camera_from_scene: scene_from_camera.inverse(),
        }
    }

    /// The (not normalised) scene-frame viewing direction of sample `(sx, sy)`.
    #[inline(always)]
    pub fn dir(&self, sx: usize, sy: usize) -> [f32; 3] {
        match &self.table {
            None => {
                let (x, y) = (sx as f32, sy as f32);
                [
                    self.d0[0] + x * self.du[0] + y * self.dv[0],
                    self.d0[1] + x * self.du[1] + y * self.dv[1],
                    self.d0[2] + x * self.du[2] + y * self.dv[2],
                ]
            }
            Some(t) => {
                let c = t.get(sy * self.width + sx).copied().unwrap_or([0.0, 0.0]);
                let r = &self.rot;
                [
                    r[0][0] * c[0] + r[0][1] * c[1] + r[0][2],
                    r[1][0] * c[0] + r[1][1] * c[1] + r[1][2],
                    r[2][0] * c[0] + r[2][1] * c[1] + r[2][2],
                ]
            }
        }
    }

    /// The (not normalised) scene-frame viewing direction through the fractional sample
    /// coordinates `(u, v)` (sample `(sx, sy)` is `(sx as f32, sy as f32)`).
    #[inline(always)]
    pub fn dir_at(&self, u: f32, v: f32) -> [f32; 3] {
        match &self.table {
            None => [
                self.d0[0] + u * self.du[0] + v * self.dv[0],
                self.d0[1] + u * self.du[1] + v * self.dv[1],
                self.d0[2] + u * self.du[2] + v * self.dv[2],
            ],
            Some(_) => {
                // Distorted cameras: undistort on the spot (only refined samples come here).
                let c = self.grid.ray_camera(&Point2::new(u as f64, v as f64));
                let r = &self.rot;
                let (x, y) = (c.x as f32, c.y as f32);
                [
                    r[0][0] * x + r[0][1] * y + r[0][2],
                    r[1][0] * x + r[1][1] * y + r[1][2],
                    r[2][0] * x + r[2][1] * y + r[2][2],
                ]
            }
        }
    }

    /// Screen bounds `(x0, y0, x1, y1)` (inclusive sample indices) of a convex hull of up to
    /// 8 scene-frame points, clipped to the near plane; `None` if behind or off-screen.
    pub fn screen_bounds(&self, hull: &[[f32; 3]]) -> Option<(usize, usize, usize, usize)> {
        const NEAR_M: f64 = 0.06;
        let mut buf = [Point3::origin(); 8];
        let n = hull.len().min(8);
        for (q, p) in buf.iter_mut().zip(hull) {
            *q = self.camera_from_scene * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        }
        let cam = &buf[..n];
        let (mut x0, mut y0, mut x1, mut y1) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        let mut add = |q: Point3<f64>| {
            if let Some(px) = self.grid.project_camera(&q) {
                x0 = x0.min(px.x);
                y0 = y0.min(px.y);
                x1 = x1.max(px.x);
                y1 = y1.max(px.y);
            }
        };
        let distorted = !matches!(self.grid.distortion, Distortion::None);
        for (i, a) in cam.iter().enumerate() {
            if a.z > NEAR_M {
                add(*a);
            }
            // Edges of the hull's points taken pairwise: with at most 8 points this is cheap
            // and covers every edge of any convex hull of them.
            for b in cam.iter().skip(i + 1) {
                let (za, zb) = (a.z - NEAR_M, b.z - NEAR_M);
                if (za > 0.0) != (zb > 0.0) {
                    let f = za / (za - zb);
                    let mut q = a + (b - a) * f;
                    q.z = NEAR_M * 1.0001;
                    add(q);
                }
                if distorted && a.z > NEAR_M && b.z > NEAR_M {
                    // Distortion bends straight edges: sample them.
                    for s in 1..4 {
                        add(a + (b - a) * (s as f64 / 4.0));
                    }
                }
            }
        }
        if !(x0 <= x1 && y0 <= y1) {
            return None;
        }
        let margin = if distorted { 2.0 } else { 1.0 };
        let (w, h) = (self.width as f64, self.height as f64);
        let (x0, y0, x1, y1) = (
            (x0 - margin).floor(),
            (y0 - margin).floor(),
            (x1 + margin).ceil(),
            (y1 + margin).ceil(),
        );
        if x1 < 0.0 || y1 < 0.0 || x0 >= w || y0 >= h {
            return None;
        }
        Some((
            x0.max(0.0) as usize,
            y0.max(0.0) as usize,
            x1.min(w - 1.0) as usize,
            y1.min(h - 1.0) as usize,
        ))
    }
}

/// Camera-frame rays of distorted sample grids, kept between renders (undistorting every
/// sample is costly, and jitter does not change intrinsics).
#[derive(Debug, Default)]
pub(crate) struct RayCache {
    entries: Mutex<Vec<(CacheKey, CameraFrameRays)>>,
}

/// Image size, intrinsics and distortion, as bits.
type CacheKey = (u32, u32, [u64; 4], [u64; 5]);
/// Camera-frame `(x, y)` (with `z = 1`) of every sample, row-major.
type CameraFrameRays = Arc<Vec<[f32; 2]>>;

/// Distinct intrinsics kept; a rig has a handful of cameras at two or three resolutions.
const CACHE_CAPACITY: usize = 24;

impl RayCache {
    fn rays(&self, grid: &Camera) -> Arc<Vec<[f32; 2]>> {
        let k = &grid.intrinsics;
        let d = match grid.distortion {
            Distortion::None => [0.0; 5],
            Distortion::RadTan { k1, k2, p1, p2, k3 } => [k1, k2, p1, p2, k3],
        };
        let key: CacheKey = (
            grid.width,
            grid.height,
            [k.fx, k.fy, k.cx, k.cy].map(f64::to_bits),
            d.map(f64::to_bits),
        );
        if let Ok(entries) = self.entries.lock()
            && let Some((_, rays)) = entries.iter().find(|(k2, _)| *k2 == key)
        {
            return rays.clone();
        }
        let mut rays = Vec::with_capacity(grid.width as usize * grid.height as usize);
        for y in 0..grid.height {
            for x in 0..grid.width {
                let r = grid.ray_camera(&Point2::new(x as f64, y as f64));
                rays.push([r.x as f32, r.y as f32]);
            }
        }
        let rays = Arc::new(rays);
        if let Ok(mut entries) = self.entries.lock() {
            if entries.len() >= CACHE_CAPACITY {
                entries.remove(0);
            }
            entries.push((key, rays.clone()));
        }
        rays
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevloc_calib::Intrinsics;

    fn camera(distortion: Distortion) -> Camera {
        // Looking along vehicle +x from 1.5 m: camera z = vehicle x, camera x = -vehicle y,
        // camera y = -vehicle z.
        let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        Camera {
            name: "F".into(),
            width: 40,
            height: 20,
            intrinsics: Intrinsics {
                fx: 30.0,
                fy: 30.0,
                cx: 19.5,
                cy: 9.5,
            },
            distortion,
            vehicle_from_camera: Isometry3::from_parts(
                Translation3::new(1.0, 0.0, 1.5),
                UnitQuaternion::from_rotation_matrix(&r),
            ),
        }
    }

    #[test]
    fn sample_rays_match_the_camera_model() {
        let pose = Isometry2::new(nalgebra::Vector2::new(105.0, 52.0), 0.7);
        for distortion in [
            Distortion::None,
            Distortion::RadTan {
                k1: -0.1,
                k2: 0.01,
                p1: 0.001,
                p2: -0.001,
                k3: 0.0,
            },
        ] {
            let cam = camera(distortion);
            for k in [1u32, 2, 3] {
                let rays = CameraRays::new(&cam, k, &pose, [100.0, 50.0], &RayCache::default());
                assert_eq!(
                    (rays.width, rays.height),
                    (40 * k as usize, 20 * k as usize)
                );
                for (sx, sy) in [(0usize, 0usize), (7, 3), (rays.width - 1, rays.height - 1)] {
                    let px = Point2::new(
                        (sx as f64 + 0.5) / k as f64 - 0.5,
                        (sy as f64 + 0.5) / k as f64 - 0.5,
                    );
                    let (o, d) = cam.ray_vehicle(&px);
                    let pose3 = Isometry3::from_parts(
                        Translation3::new(105.0, 52.0, 0.0),
                        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7),
                    );
                    let (ow, dw) = (pose3 * o, pose3 * d);
                    let got = rays.dir(sx, sy);
                    let at = rays.dir_at(sx as f32, sy as f32);
                    for i in 0..3 {
                        assert!((got[i] - at[i]).abs() < 1e-5, "dir_at agrees with dir");
                    }
                    let n = (got[0] * got[0] + got[1] * got[1] + got[2] * got[2]).sqrt();
                    for i in 0..3 {
                        assert!(
                            (got[i] / n - dw[i] as f32).abs() < 1e-5,
                            "k {k} sample {sx},{sy}"
                        );
                    }
                    assert!((rays.origin[0] - (ow.x - 100.0) as f32).abs() < 1e-4);
                    assert!((rays.origin[2] - 1.5).abs() < 1e-6);
                }
            }
        }
    }

    #[test]
    fn screen_bounds_hold_the_projection_and_clip_behind() {
        let cam = camera(Distortion::None);
        let rays = CameraRays::new(
            &cam,
            1,
            &Isometry2::identity(),
            [0.0, 0.0],
            &RayCache::default(),
        );
        // A post 10 m ahead: a thin tall box in view.
        let hull = [
            [11.0, -0.1, 0.0],
            [11.2, -0.1, 0.0],
            [11.2, 0.1, 0.0],
            [11.0, 0.1, 0.0],
            [11.0, -0.1, 3.0],
            [11.2, -0.1, 3.0],
            [11.2, 0.1, 3.0],
            [11.0, 0.1, 3.0],
        ];
        let (x0, y0, x1, y1) = rays.screen_bounds(&hull).unwrap();
        assert!(
            x0 <= 19 && x1 >= 20 && y0 <= 5 && y1 >= 13,
            "{x0} {y0} {x1} {y1}"
        );
        // Entirely behind the camera.
        let behind: Vec<[f32; 3]> = hull.iter().map(|p| [-p[0], p[1], p[2]]).collect();
        assert!(rays.screen_bounds(&behind).is_none());
        // Straddling the camera: a wall from 5 m behind to 5 m ahead, to the left.
        let wall = [
            [-4.0, 2.0, 0.0],
            [6.0, 2.0, 0.0],
            [6.0, 2.0, 2.0],
            [-4.0, 2.0, 2.0],
        ];
        let (x0, _, x1, _) = rays.screen_bounds(&wall).unwrap();
        assert_eq!(x0, 0, "runs off the left edge");
        // Its near end 5 m ahead and 2 m left projects to u = 19.5 - 30 * 2 / 5 = 7.5.
        assert!((8..=10).contains(&x1), "{x1}");
    }
}
