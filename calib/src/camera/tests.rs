//! Projection tests: known values, vehicle -> pixel -> ground round trips, distortion, crops.

use nalgebra::{Point2, Point3, Vector3};

use super::*;
use crate::rig::Rig;

/// Pixels on a regular grid over the image, `n` per side, edges included.
fn grid(cam: &Camera, n: u32) -> impl Iterator<Item = Point2<f64>> + '_ {
    let (w, h) = (cam.width as f64 - 1.0, cam.height as f64 - 1.0);
    (0..n).flat_map(move |i| {
        (0..n)
            .map(move |j| Point2::new(w * i as f64 / (n - 1) as f64, h * j as f64 / (n - 1) as f64))
    })
}

/// Pixel -> ground -> pixel for every grid pixel whose ray meets the ground within 200 m;
/// returns how many pixels were checked.
fn assert_ground_round_trip(cam: &Camera, tolerance_px: f64) -> usize {
    let mut checked = 0;
    for pixel in grid(cam, 41) {
        let Some(ground) = cam.pixel_to_ground(&pixel, 0.0) else {
            continue;
        };
        if ground.coords.xy().norm() > 200.0 {
            continue;
        }
        assert!(
            ground.z.abs() < 1e-12,
            "{}: {ground} not on the ground",
            cam.name
        );
        let back = cam.project_vehicle(&ground).unwrap();
        let err = (back - pixel).norm();
        assert!(
            err < tolerance_px,
            "{}: {pixel} -> {ground} -> {back}: {err} px",
            cam.name
        );
        checked += 1;
    }
    checked
}

#[test]
fn every_default_camera_round_trips_ground_pixels() {
    for cam in &Rig::default_six().cameras {
        // The lower half of the image sees the ground; the upper half (sky) must be skipped.
        let checked = assert_ground_round_trip(cam, 1e-6);
        assert!(
            checked > 41 * 41 / 3,
            "{}: only {checked} ground pixels",
            cam.name
        );
    }
}

#[test]
fn pixels_above_the_horizon_do_not_reach_the_ground() {
    let rig = Rig::default_six();
    let front = rig.camera("CAM_FRONT").unwrap();
    assert!(
        front
            .pixel_to_ground(&Point2::new(816.0, 0.0), 0.0)
            .is_none()
    );
    // The principal point looks 0.3 deg down: it meets the ground, 1.51 / tan(0.3 deg) ahead.
    let p = front
        .pixel_to_ground(&Point2::new(front.intrinsics.cx, front.intrinsics.cy), 0.0)
        .unwrap();
    let expected_x = 1.70 + 1.51 / 0.3_f64.to_radians().tan();
    assert!((p.x - expected_x).abs() < 1e-6, "{p}");
}

#[test]
fn point_ten_metres_ahead_projects_where_geometry_says() {
    let rig = Rig::default_six();
    let cam = rig.camera("CAM_FRONT").unwrap();
    let pixel = cam.project_vehicle(&Point3::new(10.0, 0.0, 0.0)).unwrap();

    // Independent of nalgebra's rotations: build the camera axes from the mount by hand.
    let e = (-0.3_f64).to_radians();
    let axis_z = Vector3::new(e.cos(), 0.0, e.sin());
    let axis_x = Vector3::new(0.0, -1.0, 0.0);
    let axis_y = axis_z.cross(&axis_x);
    let d = Vector3::new(10.0 - 1.70, 0.0 - 0.02, 0.0 - 1.51);
    let (k, depth) = (&cam.intrinsics, d.dot(&axis_z));
    let u = k.cx + k.fx * d.dot(&axis_x) / depth;
    let v = k.cy + k.fy * d.dot(&axis_y) / depth;
    assert!(
        (pixel.x - u).abs() < 1e-9 && (pixel.y - v).abs() < 1e-9,
        "{pixel} vs ({u}, {v})"
    );

    // Without the tilt this is the textbook v = cy + fy * h / d; the 0.3 deg tilt moves the
    // point up by about fy * (tan(10.31 deg) - tan(10.01 deg)) = 6.8 px.
    let level = k.cy + k.fy * 1.51 / (10.0 - 1.70);
    assert!(
        (6.0..7.5).contains(&(level - pixel.y)),
        "level {level} vs {}",
        pixel.y
    );
    // Slightly right of centre: the camera sits 2 cm left of the axis.
    assert!(pixel.x > k.cx && pixel.x < k.cx + 4.0, "{pixel}");
}

#[test]
fn back_camera_sees_behind_and_front_camera_does_not() {
    let rig = Rig::default_six();
    let behind = Point3::new(-10.0, 0.0, 0.0);
    let back = rig.camera("CAM_BACK").unwrap();
    let px = back.project_vehicle(&behind).unwrap();
    assert!(back.contains(&px), "{px}");
    // Straight behind lands on the back camera's centre column and below its principal point.
    assert!((px.x - back.intrinsics.cx).abs() < 1e-9, "{px}");
    assert!(px.y > back.intrinsics.cy, "{px}");
    assert!(
        rig.camera("CAM_FRONT")
            .unwrap()
            .project_vehicle(&behind)
            .is_none()
    );
}

#[test]
fn side_cameras_see_their_own_side() {
    let rig = Rig::default_six();
    let left = Point3::new(4.0, 6.0, 0.0);
    let fl = rig.camera("CAM_FRONT_LEFT").unwrap();
    assert!(fl.project_vehicle(&left).is_some_and(|p| fl.contains(&p)));
    assert!(
        rig.camera("CAM_FRONT_RIGHT")
            .unwrap()
            .project_vehicle(&left)
            .is_none()
    );
}

#[test]
fn points_behind_or_too_close_have_no_pixel() {
    let cam = &Rig::default_six().cameras[1];
    assert!(cam.project_camera(&Point3::new(0.0, 0.0, -1.0)).is_none());
    assert!(
        cam.project_camera(&Point3::new(0.0, 0.0, MIN_DEPTH_M))
            .is_none()
    );
    assert!(
        cam.project_camera(&Point3::new(0.0, 0.0, f64::NAN))
            .is_none()
    );
    assert!(
        cam.project_camera(&Point3::new(0.0, 0.0, 2.0 * MIN_DEPTH_M))
            .is_some()
    );
}

/// A strongly distorting lens, like an uncorrected automotive wide camera.
fn distorted() -> Camera {
    let mut cam = Rig::default_six().cameras[1].clone();
    cam.distortion = Distortion::RadTan {
        k1: -0.3,
        k2: 0.1,
        p1: 0.001,
        p2: -0.0015,
        k3: -0.02,
    };
    cam
}

#[test]
fn undistort_inverts_distort_to_machine_precision() {
    let d = distorted().distortion;
    // The corners of a 1600x900 image at fx = 1266 sit at about (0.64, 0.39).
    for &(x, y) in &[
        (0.0, 0.0),
        (0.3, -0.2),
        (0.64, 0.39),
        (-0.64, -0.39),
        (0.5, 0.0),
        (0.0, -0.38),
    ] {
        let (xd, yd) = d.distort(x, y);
        let (ux, uy) = d.undistort(xd, yd);
        assert!(
            (ux - x).abs() < 1e-13 && (uy - y).abs() < 1e-13,
            "({x}, {y}) -> ({ux}, {uy})"
        );
    }
    assert_eq!(Distortion::None.undistort(0.25, -0.5), (0.25, -0.5));
}

#[test]
fn undistort_converges_at_corners_with_strong_barrel_distortion() {
    // Regression: fixed-point iteration left 2e-3 px (k1 = -0.4) and 0.04 px (k1 = -0.45) here.
    for k1 in [-0.3, -0.4, -0.45] {
        let d = Distortion::RadTan {
            k1,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        let (x, y) = (0.64, 0.39);
        let (xd, yd) = d.distort(x, y);
        let (ux, uy) = d.undistort(xd, yd);
        assert!(
            (ux - x).abs() * 1266.0 < 1e-9 && (uy - y).abs() * 1266.0 < 1e-9,
            "k1 {k1}: ({ux}, {uy})"
        );
    }
}

#[test]
fn distorted_camera_round_trips_ground_pixels() {
    let cam = distorted();
    assert!(assert_ground_round_trip(&cam, 1e-6) > 41 * 41 / 3);
    // And the distortion does move pixels: the same ground point lands elsewhere without it.
    let ground = Point3::new(6.0, 3.0, 0.0);
    let mut ideal = cam.clone();
    ideal.distortion = Distortion::None;
    let shift =
        (cam.project_vehicle(&ground).unwrap() - ideal.project_vehicle(&ground).unwrap()).norm();
    assert!(shift > 10.0, "{shift}");
}

#[test]
fn vehicle_point_round_trips_through_its_pixel() {
    let cam = distorted();
    let p = Point3::new(12.0, -1.5, 0.0);
    let pixel = cam.project_vehicle(&p).unwrap();
    let (origin, dir) = cam.ray_vehicle(&pixel);
    assert!((dir.norm() - 1.0).abs() < 1e-12);
    let to_p = (p - origin).normalize();
    assert!((to_p - dir).norm() < 1e-12, "{to_p} vs {dir}");
    let g = cam.pixel_to_ground(&pixel, 0.0).unwrap();
    assert!((g - p).norm() < 1e-9, "{g}");
}

#[test]
fn cropped_resized_camera_matches_crop_then_scale() {
    for base in [Rig::default_six().cameras[1].clone(), distorted()] {
        // The preprocessing crop of the edge model and an awkward non-integer one.
        for (x0, y0, w, h, ow, oh) in [
            (0, 260, 1600, 640, 320, 128),
            (37, 101, 1500, 700, 448, 211),
        ] {
            let small = base.cropped_resized(x0, y0, w, h, ow, oh);
            assert_eq!((small.width, small.height), (ow, oh));
            let (sx, sy) = (w as f64 / ow as f64, h as f64 / oh as f64);
            for p in [
                Point3::new(10.0, 0.0, 0.0),
                Point3::new(5.0, 2.0, 0.0),
                Point3::new(20.0, -4.0, 1.0),
            ] {
                let big = base.project_vehicle(&p).unwrap();
                // Source pixel centre u covers [u - 0.5, u + 0.5); the crop's left edge is
                // x0 - 0.5, and each output pixel spans sx source pixels.
                let mapped = Point2::new(
                    (big.x - x0 as f64 + 0.5) / sx - 0.5,
                    (big.y - y0 as f64 + 0.5) / sy - 0.5,
                );
                let direct = small.project_vehicle(&p).unwrap();
                assert!((mapped - direct).norm() < 1e-9, "{p}: {mapped} vs {direct}");
            }
        }
    }
}

#[test]
fn cropped_resized_maps_pixel_edges_exactly() {
    let cam = Rig::default_six().cameras[1].clone();
    let small = cam.cropped_resized(0, 260, 1600, 640, 320, 128);
    // Output pixel 0 averages source columns 0..5, whose centre is 2; so the source pixel
    // centre (2, 262) is the output pixel centre (0, 0), and the crop's corner edge maps to
    // the output's corner edge.
    let ray_big = cam.ray_camera(&Point2::new(2.0, 262.0));
    let ray_small = small.ray_camera(&Point2::new(0.0, 0.0));
    assert!((ray_big - ray_small).norm() < 1e-12);
    let ray_big = cam.ray_camera(&Point2::new(-0.5, 259.5));
    let ray_small = small.ray_camera(&Point2::new(-0.5, -0.5));
    assert!((ray_big - ray_small).norm() < 1e-12);
}

#[test]
fn contains_uses_pixel_edges() {
    let cam = &Rig::default_six().cameras[1];
    assert!(cam.contains(&Point2::new(-0.5, -0.5)));
    assert!(cam.contains(&Point2::new(1599.49, 899.49)));
    assert!(!cam.contains(&Point2::new(1599.5, 10.0)));
    assert!(!cam.contains(&Point2::new(10.0, -0.51)));
}
