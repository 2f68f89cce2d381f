//! The checks every rig passes before anything projects with it, and the pose builder loaders
//! share so that a bad quaternion is reported under the file's own field name.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::camera::{Camera, Distortion};
use crate::error::CalibError;
use crate::rig::Rig;

/// Largest accepted `| |q| - 1 |` for a rotation quaternion read from a file. Files print a
/// handful of digits, so their quaternions are unit only to rounding; anything within this
/// tolerance is normalized, anything beyond is most likely a typo or a wrong field order.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

impl Camera {
    /// Checks one camera: positive size and focal lengths, finite numbers, the principal point
    /// inside the image, a unit rotation. Errors carry no file (see [`CalibError::in_file`]).
    pub fn validate(&self) -> Result<(), CalibError> {
        let camera = self.name.as_str();
        positive(camera, "width", self.width as f64)?;
        positive(camera, "height", self.height as f64)?;
        let k = &self.intrinsics;
        for (field, value) in [("fx", k.fx), ("fy", k.fy)] {
            finite(camera, field, value)?;
            positive(camera, field, value)?;
        }
        for (field, value, size) in [("cx", k.cx, self.width), ("cy", k.cy, self.height)] {
            finite(camera, field, value)?;
            let max = size as f64 - 0.5;
            if !(-0.5..=max).contains(&value) {
                return Err(CalibError::PrincipalPointOutside {
                    file: None,
                    camera: camera.to_string(),
                    field: field.to_string(),
                    value,
                    max,
                });
            }
        }
        if let Distortion::RadTan { k1, k2, p1, p2, k3 } = self.distortion {
            for (field, value) in [("k1", k1), ("k2", k2), ("p1", p1), ("p2", p2), ("k3", k3)] {
                finite(camera, &format!("distortion.{field}"), value)?;
            }
        }
        let t = &self.vehicle_from_camera.translation.vector;
        for (i, value) in t.iter().enumerate() {
            finite(
                camera,
                &format!("vehicle_from_camera.translation[{i}]"),
                *value,
            )?;
        }
        // A `UnitQuaternion` is only unit if it was built through a normalizing constructor;
        // deserialized or `new_unchecked` ones are checked here.
        let q = self.vehicle_from_camera.rotation.quaternion();
        let wxyz = [q.w, q.i, q.j, q.k];
        unit_quaternion(camera, "vehicle_from_camera.rotation", wxyz)?;
        Ok(())
    }
}

impl Rig {
    /// Runs every check: at least one camera, each named and unique, each camera valid
    /// ([`Camera::validate`]), none below the ground, no two at the same place. Every loader
    /// calls it before returning a rig.
    pub fn validate(&self) -> Result<(), CalibError> {
        if self.cameras.is_empty() {
            return Err(CalibError::EmptyRig { file: None });
        }
        for (index, cam) in self.cameras.iter().enumerate() {
            if cam.name.trim().is_empty() {
                return Err(CalibError::MissingName { file: None, index });
            }
            if let Some(first) = self.cameras[..index]
                .iter()
                .position(|c| c.name == cam.name)
            {
                return Err(CalibError::DuplicateCamera {
                    file: None,
                    camera: cam.name.clone(),
                    first,
                    second: index,
                });
            }
            cam.validate()?;
        }
        // Placement, once every camera is valid on its own: under the ground, or on top of
        // another camera.
        for (index, cam) in self.cameras.iter().enumerate() {
            let here = cam.vehicle_from_camera.translation.vector;
            if here.z < 0.0 {
                return Err(CalibError::CameraBelowGround {
                    file: None,
                    camera: cam.name.clone(),
                    z_m: here.z,
                });
            }
            for other in &self.cameras[..index] {
                let distance_m = (other.vehicle_from_camera.translation.vector - here).norm();
                if distance_m < SAME_PLACE_M {
                    return Err(CalibError::CamerasAtSamePlace {
                        file: None,
                        first: other.name.clone(),
                        second: cam.name.clone(),
                        distance_m,
                    });
                }
            }
        }
        Ok(())
    }

    /// What is possible but unlikely in a car's rig, one line per camera at fault: mounted
    /// higher than [`MAX_PLAUSIBLE_HEIGHT_M`], or an optical axis more than
    /// [`MAX_AXIS_ELEVATION_DEG`] above the horizon (it sees little road). Loaders log these
    /// as warnings; they are not errors, since a test rig or a truck may do either on purpose.
    pub fn implausible(&self) -> Vec<String> {
        let mut found = Vec::new();
        for cam in &self.cameras {
            let z_m = cam.vehicle_from_camera.translation.vector.z;
            if z_m > MAX_PLAUSIBLE_HEIGHT_M {
                found.push(format!(
                    "camera `{}`: mounted {z_m} m above the ground (more than {MAX_PLAUSIBLE_HEIGHT_M} m)",
                    cam.name
                ));
            }
            // The optical axis is the camera's +z (OpenCV), seen in the vehicle frame.
            let axis = cam.vehicle_from_camera.rotation * Vector3::z();
            let elevation_deg = axis.z.clamp(-1.0, 1.0).asin().to_degrees();
            if elevation_deg > MAX_AXIS_ELEVATION_DEG {
                found.push(format!(
                    "camera `{}`: optical axis {elevation_deg:.1} deg above the horizon (more than {MAX_AXIS_ELEVATION_DEG} deg): it sees little of the road",
                    cam.name
                ));
            }
        }
        found
    }
}

/// Two camera centres closer than this are the same place (a copied extrinsic): real rigs,
/// stereo pairs included, put centres centimetres apart at least.
pub const SAME_PLACE_M: f64 = 1e-3;

/// Higher than this above the ground is not a car's camera (a truck cab is about 3 m).
pub const MAX_PLAUSIBLE_HEIGHT_M: f64 = 4.0;

/// An optical axis this far above the horizon leaves little road in view; the paper's
/// cameras look within a few degrees of it.
pub const MAX_AXIS_ELEVATION_DEG: f64 = 15.0;

/// Builds `vehicle_from_camera` from a translation and a `[w, x, y, z]` quaternion as a file
/// spells them, checking finiteness and unit norm under the file's field names. A near-unit
/// quaternion is normalized.
pub(crate) fn pose_from_parts(
    camera: &str,
    translation_field: &str,
    translation: [f64; 3],
    rotation_field: &str,
    wxyz: [f64; 4],
) -> Result<Isometry3<f64>, CalibError> {
    for (i, value) in translation.iter().enumerate() {
        finite(camera, &format!("{translation_field}[{i}]"), *value)?;
    }
    let rotation = unit_quaternion(camera, rotation_field, wxyz)?;
    let [x, y, z] = translation;
    Ok(Isometry3::from_parts(Translation3::new(x, y, z), rotation))
}

/// Checks a `[w, x, y, z]` quaternion and returns it normalized.
fn unit_quaternion(
    camera: &str,
    field: &str,
    wxyz: [f64; 4],
) -> Result<UnitQuaternion<f64>, CalibError> {
    for (i, value) in wxyz.iter().enumerate() {
        finite(camera, &format!("{field}[{i}]"), *value)?;
    }
    let [w, x, y, z] = wxyz;
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    // The values are finite (checked above), so the norm is too.
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(CalibError::NonUnitQuaternion {
            file: None,
            camera: camera.to_string(),
            field: field.to_string(),
            norm,
        });
    }
    // Normalized by one fixed formula (the squares summed in w, x, y, z order, one sqrt, four
    // divisions) rather than nalgebra's, whose summation order differs: the Python reference
    // (model/bevloc_model/rig.py) normalizes the same way, so the warp tables of any rig file
    // are computed from the same bits on both sides (model/scripts/check_warp_random.py).
    let n = (w * w + x * x + y * y + z * z).sqrt();
    Ok(UnitQuaternion::new_unchecked(Quaternion::new(
        w / n,
        x / n,
        y / n,
        z / n,
    )))
}

/// Rejects NaN and infinities.
pub(crate) fn finite(camera: &str, field: &str, value: f64) -> Result<(), CalibError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(CalibError::NonFinite {
            file: None,
            camera: camera.to_string(),
            field: field.to_string(),
            value,
        })
    }
}

/// Rejects zero and negative values (NaN is rejected by [`finite`] first).
fn positive(camera: &str, field: &str, value: f64) -> Result<(), CalibError> {
    if value > 0.0 {
        Ok(())
    } else {
        Err(CalibError::NonPositive {
            file: None,
            camera: camera.to_string(),
            field: field.to_string(),
            value,
        })
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Point3, Vector3};

    use super::*;
    use crate::camera::Intrinsics;

    fn camera(name: &str) -> Camera {
        Camera {
            name: name.to_string(),
            width: 1600,
            height: 900,
            intrinsics: Intrinsics {
                fx: 1266.0,
                fy: 1266.0,
                cx: 816.0,
                cy: 491.0,
            },
            distortion: Distortion::None,
            vehicle_from_camera: Isometry3::identity(),
        }
    }

    fn rig(cameras: Vec<Camera>) -> Rig {
        Rig {
            name: "test".into(),
            cameras,
        }
    }

    /// `camera(name)` moved to `xyz` and turned by `rotation`.
    fn mounted(name: &str, xyz: [f64; 3], rotation: UnitQuaternion<f64>) -> Camera {
        let mut c = camera(name);
        c.vehicle_from_camera =
            Isometry3::from_parts(Translation3::new(xyz[0], xyz[1], xyz[2]), rotation);
        c
    }

    /// Looking along vehicle +x, `down_deg` below the horizon (OpenCV camera: z forward,
    /// x right, y down).
    fn forward(down_deg: f64) -> UnitQuaternion<f64> {
        let level =
            UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
                nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0),
            ));
        // Pitch down about vehicle y (positive pitch turns +x towards -z).
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), down_deg.to_radians()) * level
    }

    #[test]
    fn valid_camera_passes() {
        let b = mounted("B", [0.5, 0.0, 0.0], UnitQuaternion::identity());
        assert!(rig(vec![camera("A"), b]).validate().is_ok());
    }

    #[test]
    fn a_camera_below_the_ground_is_refused_by_name() {
        let c = mounted("CAM_BACK", [-1.0, 0.0, -1.5], forward(5.0));
        let err = rig(vec![camera("A"), c]).validate().unwrap_err();
        assert!(
            matches!(&err, CalibError::CameraBelowGround { camera, .. } if camera == "CAM_BACK"),
            "{err}"
        );
        assert_eq!(
            err.to_string(),
            "rig: camera `CAM_BACK`: mounted 1.5 m below the ground (vehicle z < 0: check the sign and the units of the translation)"
        );
        // On the ground itself is allowed (z = 0: a bumper camera rounded down).
        assert!(
            rig(vec![mounted("A", [3.9, 0.0, 0.0], forward(5.0))])
                .validate()
                .is_ok()
        );
    }

    #[test]
    fn two_cameras_at_the_same_place_are_refused_naming_both() {
        let a = mounted("CAM_FRONT", [1.7, 0.0, 1.5], forward(0.0));
        let b = mounted(
            "CAM_FRONT_LEFT",
            [1.7, 0.0, 1.5],
            forward(0.0) * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.9),
        );
        let err = rig(vec![a.clone(), b]).validate().unwrap_err();
        assert!(
            matches!(&err, CalibError::CamerasAtSamePlace { first, second, .. } if first == "CAM_FRONT" && second == "CAM_FRONT_LEFT"),
            "{err}"
        );
        // A stereo pair 12 cm apart is not the same place.
        let right = mounted("CAM_FRONT_RIGHT", [1.7, -0.12, 1.5], forward(0.0));
        assert!(rig(vec![a, right]).validate().is_ok());
    }

    #[test]
    fn high_or_sky_facing_cameras_are_named_as_implausible() {
        let ok = mounted("CAM_FRONT", [1.7, 0.0, 1.5], forward(2.0));
        assert!(rig(vec![ok.clone()]).implausible().is_empty());
        let high = mounted("CAM_MAST", [0.0, 0.0, 6.0], forward(2.0));
        let sky = mounted("CAM_SKY", [1.0, 0.5, 1.5], forward(-40.0));
        let found = rig(vec![ok, high, sky]).implausible();
        assert_eq!(found.len(), 2, "{found:?}");
        assert!(
            found[0].starts_with("camera `CAM_MAST`: mounted 6 m above the ground"),
            "{}",
            found[0]
        );
        assert!(
            found[1].starts_with("camera `CAM_SKY`: optical axis 40.0 deg above the horizon"),
            "{}",
            found[1]
        );
        // Implausible is not invalid: both still pass validate().
        assert!(
            rig(vec![mounted("CAM_SKY", [1.0, 0.5, 1.5], forward(-40.0))])
                .validate()
                .is_ok()
        );
    }

    #[test]
    fn the_shipped_rig_is_plausible() {
        let rig = Rig::default_six();
        assert!(rig.validate().is_ok());
        assert_eq!(rig.implausible(), Vec::<String>::new());
    }

    #[test]
    fn empty_rig_is_rejected() {
        let err = rig(vec![]).validate().unwrap_err();
        assert!(matches!(err, CalibError::EmptyRig { file: None }), "{err}");
        assert_eq!(err.to_string(), "rig: rig has no cameras");
    }

    #[test]
    fn duplicate_names_are_rejected_with_both_indices() {
        let err = rig(vec![camera("A"), camera("B"), camera("A")])
            .validate()
            .unwrap_err();
        assert!(
            matches!(&err, CalibError::DuplicateCamera { camera, first: 0, second: 2, .. } if camera == "A")
        );
        assert!(err.to_string().contains("`A` appears twice"), "{err}");
    }

    #[test]
    fn blank_name_is_rejected() {
        let err = rig(vec![camera("A"), camera(" ")]).validate().unwrap_err();
        assert!(
            matches!(err, CalibError::MissingName { index: 1, .. }),
            "{err}"
        );
    }

    #[test]
    fn non_positive_focal_and_size_are_rejected() {
        let mut c = camera("CAM_X");
        c.intrinsics.fy = 0.0;
        let err = c.validate().unwrap_err();
        assert!(
            matches!(&err, CalibError::NonPositive { field, .. } if field == "fy"),
            "{err}"
        );
        assert!(
            err.to_string().contains("CAM_X") && err.to_string().contains("`fy`"),
            "{err}"
        );

        let mut c = camera("CAM_X");
        c.height = 0;
        let err = c.validate().unwrap_err();
        assert!(
            matches!(&err, CalibError::NonPositive { field, .. } if field == "height"),
            "{err}"
        );
    }

    #[test]
    fn non_finite_values_are_rejected() {
        let mut c = camera("CAM_X");
        c.intrinsics.fx = f64::NAN;
        assert!(matches!(c.validate(), Err(CalibError::NonFinite { field, .. }) if field == "fx"));

        let mut c = camera("CAM_X");
        c.distortion = Distortion::RadTan {
            k1: 0.0,
            k2: f64::INFINITY,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        assert!(
            matches!(c.validate(), Err(CalibError::NonFinite { field, .. }) if field == "distortion.k2")
        );

        let mut c = camera("CAM_X");
        c.vehicle_from_camera.translation.vector = Vector3::new(0.0, f64::NAN, 0.0);
        let err = c.validate().unwrap_err();
        assert!(
            matches!(&err, CalibError::NonFinite { field, .. } if field == "vehicle_from_camera.translation[1]"),
            "{err}"
        );
    }

    #[test]
    fn principal_point_outside_image_is_rejected() {
        let mut c = camera("CAM_X");
        c.intrinsics.cx = 1600.0;
        let err = c.validate().unwrap_err();
        assert!(
            matches!(&err, CalibError::PrincipalPointOutside { field, max, .. } if field == "cx" && *max == 1599.5)
        );
        let mut c = camera("CAM_X");
        c.intrinsics.cy = -1.0;
        assert!(
            matches!(c.validate(), Err(CalibError::PrincipalPointOutside { field, .. }) if field == "cy")
        );
        // The image edges themselves are inside.
        let mut c = camera("CAM_X");
        c.intrinsics.cx = -0.5;
        c.intrinsics.cy = 899.5;
        assert!(c.validate().is_ok());
    }

    #[test]
    fn unchecked_non_unit_rotation_is_rejected() {
        let mut c = camera("CAM_X");
        c.vehicle_from_camera.rotation =
            UnitQuaternion::new_unchecked(Quaternion::new(1.01, 0.0, 0.0, 0.0));
        let err = c.validate().unwrap_err();
        assert!(
            matches!(&err, CalibError::NonUnitQuaternion { norm, .. } if (*norm - 1.01).abs() < 1e-12)
        );
        assert!(err.to_string().contains("<= 0.001"), "{err}");
    }

    #[test]
    fn near_unit_quaternion_is_normalized_and_far_one_rejected() {
        let pose =
            pose_from_parts("C", "t", [1.0, 2.0, 3.0], "q", [1.0005, 0.0, 0.0, 0.0]).unwrap();
        assert!((pose.rotation.quaternion().norm() - 1.0).abs() < 1e-15);
        assert_eq!(pose * Point3::origin(), Point3::new(1.0, 2.0, 3.0));

        let err =
            pose_from_parts("C", "t", [0.0; 3], "rotation", [0.0, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(
            matches!(&err, CalibError::NonUnitQuaternion { field, .. } if field == "rotation"),
            "{err}"
        );
        let err =
            pose_from_parts("C", "t", [0.0; 3], "rotation", [1.002, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(matches!(err, CalibError::NonUnitQuaternion { .. }));
        let err = pose_from_parts(
            "C",
            "translation",
            [0.0, 0.0, f64::NAN],
            "q",
            [1.0, 0.0, 0.0, 0.0],
        )
        .unwrap_err();
        assert!(
            matches!(&err, CalibError::NonFinite { field, .. } if field == "translation[2]"),
            "{err}"
        );
    }

    #[test]
    fn in_file_names_the_file() {
        let err = rig(vec![])
            .validate()
            .unwrap_err()
            .in_file(std::path::Path::new("rigs/x.json"));
        assert_eq!(err.to_string(), "rigs/x.json: rig has no cameras");
    }
}
