//! Which ground points the cameras resolve, and how finely.
//!
//! A ground point counts as seen when some model-input camera images it at
//! [`MIN_PX_PER_M`] or better in *both* ground directions. The coarser direction is the one
//! that matters for position: a stop line 20 m ahead of the front camera at the model's 256 px
//! focal length is about 1 px/m along the road, a third of a pixel for its 0.3 m of paint, and
//! no method can place it from that image.

use bevloc_calib::Camera;
use nalgebra::{Point2, Point3};

/// The coarsest ground sampling that still counts as seen, pixels per metre.
pub const MIN_PX_PER_M: f64 = 3.0;

/// Step of the finite differences on the ground, metres.
const PROBE_M: f64 = 0.05;

/// The cameras, as the network sees them (model-input intrinsics).
#[derive(Debug, Clone)]
pub struct Visibility {
    cameras: Vec<Camera>,
}

impl Visibility {
    /// `cameras` at model-input resolution (see `dataset::model_camera`).
    pub fn new(cameras: Vec<Camera>) -> Visibility {
        Visibility { cameras }
    }

    /// The best sampling of the ground point `v` (vehicle frame, z = 0) over the cameras that
    /// see it, pixels per metre in the coarser ground direction; 0 when none sees it.
    pub fn px_per_m(&self, v: &Point2<f64>) -> f64 {
        let mut best: f64 = 0.0;
        for cam in &self.cameras {
            let Some(p) = cam.project_vehicle(&Point3::new(v.x, v.y, 0.0)) else {
                continue;
            };
            if !cam.contains(&p) {
                continue;
            }
            let along = |dx: f64, dy: f64| {
                cam.project_vehicle(&Point3::new(v.x + dx, v.y + dy, 0.0))
                    .map_or(0.0, |q| (q - p).norm() / PROBE_M)
            };
            best = best.max(along(PROBE_M, 0.0).min(along(0.0, PROBE_M)));
        }
        best
    }

    /// True if some camera resolves `v` at [`MIN_PX_PER_M`] or better.
    pub fn resolves(&self, v: &Point2<f64>) -> bool {
        self.px_per_m(v) >= MIN_PX_PER_M
    }
}
