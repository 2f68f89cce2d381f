//! One camera: pinhole intrinsics, optional distortion, extrinsics, and projection.

use nalgebra::{Isometry3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Nearest depth along the optical axis that still projects, in metres. Points closer than
/// this (or behind the camera) have no pixel.
pub const MIN_DEPTH_M: f64 = 0.05;

#[cfg(test)]
mod tests;

/// Pinhole intrinsics in pixels (OpenCV convention: pixel centres at integer coordinates).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Horizontal focal length, px.
    pub fx: f64,
    /// Vertical focal length, px.
    pub fy: f64,
    /// Principal point column, px.
    pub cx: f64,
    /// Principal point row, px.
    pub cy: f64,
}

/// Lens distortion applied to normalized image coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum Distortion {
    /// An ideal pinhole.
    #[default]
    None,
    /// OpenCV's five-parameter radial-tangential ("plumb_bob") model.
    RadTan {
        /// Radial, r^2 term.
        k1: f64,
        /// Radial, r^4 term.
        k2: f64,
        /// Tangential, first.
        p1: f64,
        /// Tangential, second.
        p2: f64,
        /// Radial, r^6 term.
        k3: f64,
    },
}

/// One camera of a rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Unique name within the rig, for example `CAM_FRONT`.
    pub name: String,
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Pinhole intrinsics of the (distorted) image.
    pub intrinsics: Intrinsics,
    /// Lens distortion; [`Distortion::None`] for rectified images.
    #[serde(default)]
    pub distortion: Distortion,
    /// Camera pose in the vehicle frame (camera coordinates to vehicle coordinates).
    pub vehicle_from_camera: Isometry3<f64>,
}

impl Distortion {
    /// Distorts normalized coordinates `(x, y) = (X/Z, Y/Z)`.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        match *self {
            Distortion::None => (x, y),
            Distortion::RadTan { k1, k2, p1, p2, k3 } => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
                let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
                (xd, yd)
            }
        }
    }

    /// Inverts [`Distortion::distort`] by Newton's method on the 2x2 Jacobian, starting from
    /// the distorted point. Converges to machine precision within a few steps for the mild
    /// distortion of automotive perspective lenses (|k1| < 0.5 inside the image); where the
    /// model folds over (Jacobian singular) it returns the last finite estimate.
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        match *self {
            Distortion::None => (xd, yd),
            Distortion::RadTan { k1, k2, p1, p2, k3 } => {
                // Plain fixed-point iteration contracts only linearly: with k1 = -0.4 (k2 = 0)
                // it leaves 2e-3 px at the corner of a 1600x900 image (fx = 1266) after 20
                // steps, 0.04 px with k1 = -0.45. Newton converges quadratically.
                let (mut x, mut y) = (xd, yd);
                for _ in 0..UNDISTORT_MAX_STEPS {
                    let (fx, fy) = self.distort(x, y);
                    let (ex, ey) = (fx - xd, fy - yd);
                    if ex.abs() <= UNDISTORT_TOLERANCE && ey.abs() <= UNDISTORT_TOLERANCE {
                        break;
                    }
                    let r2 = x * x + y * y;
                    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                    let dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3);
                    let jxx = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x;
                    let jyy = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x;
                    let jxy = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y;
                    let det = jxx * jyy - jxy * jxy;
                    if det.is_nan() || det.abs() <= 1e-12 {
                        break;
                    }
                    let nx = x - (jyy * ex - jxy * ey) / det;
                    let ny = y - (jxx * ey - jxy * ex) / det;
                    if !(nx.is_finite() && ny.is_finite()) {
                        break;
                    }
                    (x, y) = (nx, ny);
                }
                (x, y)
            }
        }
    }
}

/// Newton steps [`Distortion::undistort`] takes at most.
const UNDISTORT_MAX_STEPS: usize = 20;

/// Residual in normalized coordinates at which [`Distortion::undistort`] stops: 1e-14 is about
/// 1e-11 px at a focal length of 1000 px.
const UNDISTORT_TOLERANCE: f64 = 1e-14;

impl Camera {
    /// Projects a point in camera coordinates to a pixel. `None` if it lies closer than
    /// [`MIN_DEPTH_M`] in front of the camera. The pixel may lie outside the image.
    pub fn project_camera(&self, p_camera: &Point3<f64>) -> Option<Point2<f64>> {
        // NaN depth fails the comparison and is refused too.
        if p_camera.z.partial_cmp(&MIN_DEPTH_M) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let (xd, yd) = self
            .distortion
            .distort(p_camera.x / p_camera.z, p_camera.y / p_camera.z);
        let k = &self.intrinsics;
        Some(Point2::new(k.fx * xd + k.cx, k.fy * yd + k.cy))
    }

    /// Projects a point in vehicle coordinates to a pixel (see [`Camera::project_camera`]).
    pub fn project_vehicle(&self, p_vehicle: &Point3<f64>) -> Option<Point2<f64>> {
        self.project_camera(&self.vehicle_from_camera.inverse_transform_point(p_vehicle))
    }

    /// True if the pixel lies inside the image (pixel centres span `[-0.5, size - 0.5)`).
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x < self.width as f64 - 0.5
            && pixel.y < self.height as f64 - 0.5
    }

    /// The viewing ray of a pixel in camera coordinates, with z = 1 (not normalized).
    pub fn ray_camera(&self, pixel: &Point2<f64>) -> Vector3<f64> {
        let k = &self.intrinsics;
        let (x, y) = self
            .distortion
            .undistort((pixel.x - k.cx) / k.fx, (pixel.y - k.cy) / k.fy);
        Vector3::new(x, y, 1.0)
    }

    /// The viewing ray of a pixel in vehicle coordinates: its origin (the camera centre) and its
    /// unit direction.
    pub fn ray_vehicle(&self, pixel: &Point2<f64>) -> (Point3<f64>, Vector3<f64>) {
        let origin = Point3::from(self.vehicle_from_camera.translation.vector);
        let dir = self.vehicle_from_camera.rotation * self.ray_camera(pixel);
        (origin, dir.normalize())
    }

    /// Back-projects a pixel onto the horizontal plane `z = ground_z_m` of the vehicle frame.
    /// `None` if the ray does not reach that plane in front of the camera.
    pub fn pixel_to_ground(&self, pixel: &Point2<f64>, ground_z_m: f64) -> Option<Point3<f64>> {
        let (origin, dir) = self.ray_vehicle(pixel);
        if dir.z.abs() < 1e-12 {
            return None;
        }
        let t = (ground_z_m - origin.z) / dir.z;
        if t.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        Some(origin + dir * t)
    }

    /// The camera that sees the crop `[x0, x0 + crop_w) x [y0, y0 + crop_h)` of this one,
    /// resized to `out_w x out_h` by area averaging. Pixel-centre conventions are kept exact:
    /// output pixel `i` covers source pixels `[x0 + i*s, x0 + (i+1)*s)`.
    /// Distortion is kept in normalized coordinates, so it carries over unchanged.
    pub fn cropped_resized(
        &self,
        x0: u32,
        y0: u32,
        crop_w: u32,
        crop_h: u32,
        out_w: u32,
        out_h: u32,
    ) -> Camera {
        let sx = crop_w as f64 / out_w as f64;
        let sy = crop_h as f64 / out_h as f64;
        let k = &self.intrinsics;
        Camera {
            name: self.name.clone(),
            width: out_w,
            height: out_h,
            intrinsics: Intrinsics {
                fx: k.fx / sx,
                fy: k.fy / sy,
                cx: (k.cx - x0 as f64 + 0.5) / sx - 0.5,
                cy: (k.cy - y0 as f64 + 0.5) / sy - 0.5,
            },
            distortion: self.distortion,
            vehicle_from_camera: self.vehicle_from_camera,
        }
    }
}
