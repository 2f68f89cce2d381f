//! The generator of `rigs/nuscenes_like.json`, kept as a test so that the shipped file and its
//! recipe cannot drift apart. Regenerate after editing [`LAYOUT`] with
//! `BEVLOC_WRITE_DEFAULT_RIG=1 cargo test -p bevloc-calib default_rig`.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::camera::{Camera, Distortion, Intrinsics};
use crate::rig::{DEFAULT_RIG_JSON, Rig, default_rig_path};

/// One camera of the layout: position in the vehicle frame, heading, tilt and lens.
struct Mount {
    name: &'static str,
    position_m: [f64; 3],
    /// Heading of the optical axis, counter-clockwise from vehicle +x.
    yaw_deg: f64,
    /// Angle of the optical axis above the horizontal; negative looks down.
    elevation_deg: f64,
    /// fx = fy.
    focal_px: f64,
}

/// Modelled on nuScenes' published layout, rounded: the back camera has the wider lens.
const LAYOUT: [Mount; 6] = [
    Mount {
        name: "CAM_FRONT_LEFT",
        position_m: [1.50, 0.50, 1.52],
        yaw_deg: 55.0,
        elevation_deg: -0.1,
        focal_px: 1266.0,
    },
    Mount {
        name: "CAM_FRONT",
        position_m: [1.70, 0.02, 1.51],
        yaw_deg: 0.0,
        elevation_deg: -0.3,
        focal_px: 1266.0,
    },
    Mount {
        name: "CAM_FRONT_RIGHT",
        position_m: [1.50, -0.50, 1.52],
        yaw_deg: -55.0,
        elevation_deg: -0.8,
        focal_px: 1266.0,
    },
    Mount {
        name: "CAM_BACK_LEFT",
        position_m: [1.00, 0.50, 1.56],
        yaw_deg: 110.0,
        elevation_deg: -0.9,
        focal_px: 1266.0,
    },
    Mount {
        name: "CAM_BACK",
        position_m: [0.00, 0.00, 1.56],
        yaw_deg: 180.0,
        elevation_deg: -0.5,
        focal_px: 800.0,
    },
    Mount {
        name: "CAM_BACK_RIGHT",
        position_m: [1.00, -0.50, 1.56],
        yaw_deg: -110.0,
        elevation_deg: -0.9,
        focal_px: 1266.0,
    },
];

/// Principal point of every camera (nuScenes' front camera, rounded).
const CX_PX: f64 = 816.0;
const CY_PX: f64 = 491.0;

/// `vehicle_from_camera` rotation of a camera with this heading and elevation and no roll.
pub(crate) fn mount_rotation(yaw_rad: f64, elevation_rad: f64) -> UnitQuaternion<f64> {
    // Columns: where camera x (right), y (down), z (optical axis) point for a camera that looks
    // along vehicle +x.
    let looking_forward = Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    // Rotating about +y (left) by a positive angle tips +x downwards, hence the minus.
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -elevation_rad);
    let heading = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad);
    let q = heading * tilt * UnitQuaternion::from_rotation_matrix(&looking_forward);
    // q and -q are the same rotation; w >= 0 keeps the file readable.
    if q.w < 0.0 {
        UnitQuaternion::new_unchecked(-q.into_inner())
    } else {
        q
    }
}

/// The rig [`LAYOUT`] describes.
fn generate() -> Rig {
    let cameras = LAYOUT
        .iter()
        .map(|m| {
            let [x, y, z] = m.position_m;
            Camera {
                name: m.name.to_string(),
                width: 1600,
                height: 900,
                intrinsics: Intrinsics {
                    fx: m.focal_px,
                    fy: m.focal_px,
                    cx: CX_PX,
                    cy: CY_PX,
                },
                distortion: Distortion::None,
                vehicle_from_camera: Isometry3::from_parts(
                    Translation3::new(x, y, z),
                    mount_rotation(m.yaw_deg.to_radians(), m.elevation_deg.to_radians()),
                ),
            }
        })
        .collect();
    Rig {
        name: "nuscenes_like".to_string(),
        cameras,
    }
}

#[test]
fn default_rig_file_matches_its_generator() {
    let generated = generate();
    if std::env::var_os("BEVLOC_WRITE_DEFAULT_RIG").is_some() {
        generated.save(default_rig_path()).unwrap();
        return;
    }
    let shipped = Rig::default_six();
    assert_eq!(shipped.name, generated.name);
    assert_eq!(shipped.cameras.len(), generated.cameras.len());
    for (s, g) in shipped.cameras.iter().zip(&generated.cameras) {
        assert_eq!(
            (&s.name, s.width, s.height, s.intrinsics, s.distortion),
            (&g.name, g.width, g.height, g.intrinsics, g.distortion)
        );
        let d = (s.vehicle_from_camera.to_homogeneous() - g.vehicle_from_camera.to_homogeneous())
            .abs()
            .max();
        assert!(
            d < 1e-12,
            "{}: pose differs by {d}; regenerate the file",
            s.name
        );
    }
}

#[test]
fn default_rig_order_and_headings() {
    let rig = Rig::default_six();
    let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "CAM_FRONT_LEFT",
            "CAM_FRONT",
            "CAM_FRONT_RIGHT",
            "CAM_BACK_LEFT",
            "CAM_BACK",
            "CAM_BACK_RIGHT"
        ]
    );
    for (cam, want_yaw) in rig
        .cameras
        .iter()
        .zip([55.0, 0.0, -55.0, 110.0, 180.0, -110.0])
    {
        let axis = cam.vehicle_from_camera.rotation * Vector3::z();
        let yaw = axis.y.atan2(axis.x).to_degrees();
        let wrapped = (yaw - want_yaw + 540.0).rem_euclid(360.0) - 180.0;
        assert!(wrapped.abs() < 1e-9, "{}: yaw {yaw}", cam.name);
        // Looks at most a degree down, never up; no roll: camera x stays horizontal.
        let elevation = axis.z.asin().to_degrees();
        assert!(
            (-1.0..=0.0).contains(&elevation),
            "{}: elevation {elevation}",
            cam.name
        );
        let right = cam.vehicle_from_camera.rotation * Vector3::x();
        assert!(right.z.abs() < 1e-12, "{}: roll", cam.name);
    }
}

#[test]
fn default_rig_loads_from_its_path_like_the_embedded_copy() {
    assert_eq!(Rig::load(default_rig_path()).unwrap(), Rig::default_six());
    assert_eq!(
        DEFAULT_RIG_JSON,
        std::fs::read_to_string(default_rig_path()).unwrap()
    );
}
