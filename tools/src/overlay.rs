//! The map reprojected onto a camera image at a pose, as in the paper's figures: map elements
//! are ground polylines (z = 0) drawn in the camera through the rig's calibration.

use bevloc_calib::Camera;
use bevloc_map::HdMap;
use nalgebra::{Isometry2, Point2, Point3};

/// Draws every map element within `range_m` of the vehicle onto `rgb` (`camera`'s size) as
/// seen from `world_from_vehicle`, in `color`.
pub fn draw_map(
    rgb: &mut [u8],
    camera: &Camera,
    map: &HdMap,
    world_from_vehicle: &Isometry2<f64>,
    color: [u8; 3],
    range_m: f64,
) {
    let vehicle_from_world = world_from_vehicle.inverse();
    let (w, h) = (camera.width as i64, camera.height as i64);
    for part in map.elements.iter().flat_map(|e| e.parts.iter()) {
        let pts: Vec<Option<Point2<f64>>> = part
            .iter()
            .map(|p| {
                let v = vehicle_from_world * p;
                if v.coords.norm() > range_m {
                    return None;
                }
                camera.project_vehicle(&Point3::new(v.x, v.y, 0.0))
            })
            .collect();
        for pair in pts.windows(2) {
            if let [Some(a), Some(b)] = pair {
                line(rgb, w, h, a, b, color);
            }
        }
    }
}

fn line(rgb: &mut [u8], w: i64, h: i64, a: &Point2<f64>, b: &Point2<f64>, color: [u8; 3]) {
    let n = ((b - a).norm().ceil() as usize).clamp(1, 4000);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let p = a + (b - a) * t;
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let (x, y) = (p.x as i64 + dx, p.y as i64 + dy);
            if (0..w).contains(&x) && (0..h).contains(&y) {
                let o = ((y * w + x) * 3) as usize;
                rgb[o..o + 3].copy_from_slice(&color);
            }
        }
    }
}
