//! The checks every rig passes before anything projects with it, and the pose builder loaders
//! share so that a bad quaternion is reported under the file's own field name.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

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
    /// ([`Camera::validate`]). Every loader calls it before returning a rig.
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
        Ok(())
    }
}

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
    Ok(UnitQuaternion::from_quaternion(q))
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

    #[test]
    fn valid_camera_passes() {
        assert!(rig(vec![camera("A"), camera("B")]).validate().is_ok());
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
