//! Rig file formats: native JSON, nuScenes `calibrated_sensor`, ROS `camera_info`.
//!
//! Each loader parses, converts to [`Rig`], and runs [`Rig::validate`]; errors name the file.

pub mod native;
pub mod nuscenes;
pub mod ros;

use std::path::Path;

use crate::error::CalibError;
use crate::rig::Rig;

/// A supported rig file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// bevloc's own JSON (see [`native`]).
    Native,
    /// nuScenes `calibrated_sensor` JSON: one record or an array (see [`nuscenes`]).
    NuScenes,
    /// A ROS extrinsics YAML that refers to `camera_info` YAML files (see [`ros`]).
    RosExtrinsics,
}

/// Reads a whole text file, mapping a missing file to [`CalibError::NotFound`].
pub(crate) fn read(path: &Path) -> Result<String, CalibError> {
    std::fs::read_to_string(path).map_err(|e| CalibError::read(path, e))
}

/// Decides the format of `text`, read from `path`. JSON (by extension `.json`, or content that
/// starts with `{` or `[`) is native when its top-level object has `cameras`, nuScenes when it
/// is an array or an object with `camera_intrinsic`. YAML is a ROS extrinsics file when it has
/// `cameras`; a lone `camera_info` file is refused, since it carries no extrinsics.
pub fn detect(path: &Path, text: &str) -> Result<Format, CalibError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let starts_json = matches!(text.trim_start().chars().next(), Some('{' | '['));
    let is_json = match ext.as_deref() {
        Some("json") => true,
        Some("yaml" | "yml") => false,
        _ => starts_json,
    };
    let unknown = |reason: &str| CalibError::UnknownFormat {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    };
    if is_json {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| CalibError::json(path, &e))?;
        match &value {
            serde_json::Value::Array(_) => Ok(Format::NuScenes),
            serde_json::Value::Object(map) if map.contains_key("cameras") => Ok(Format::Native),
            serde_json::Value::Object(map) if map.contains_key("camera_intrinsic") => {
                Ok(Format::NuScenes)
            }
            _ => Err(unknown(
                "JSON with neither `cameras` (native rig) nor `camera_intrinsic` (nuScenes calibrated_sensor)",
            )),
        }
    } else {
        let value: serde_yaml_ng::Value =
            serde_yaml_ng::from_str(text).map_err(|e| CalibError::yaml(path, &e))?;
        let has = |key: &str| value.as_mapping().is_some_and(|m| m.contains_key(key));
        if has("cameras") {
            Ok(Format::RosExtrinsics)
        } else if has("image_width") || has("camera_matrix") {
            Err(unknown(
                "a lone ROS camera_info file has no extrinsics; load the extrinsics YAML that lists it under `cameras`",
            ))
        } else {
            Err(unknown("YAML without `cameras` (ROS extrinsics file)"))
        }
    }
}

/// Loads any supported rig file (see [`detect`]).
/// What the rig holds that is possible but unlikely ([`Rig::implausible`]) is logged as a
/// warning naming the file and the camera.
pub fn load(path: &Path) -> Result<Rig, CalibError> {
    let text = read(path)?;
    let rig = match detect(path, &text)? {
        Format::Native => native::parse(&text, path),
        Format::NuScenes => nuscenes::parse(&text, path, &nuscenes::NuScenesOptions::default()),
        Format::RosExtrinsics => ros::parse_extrinsics(&text, path),
    }?;
    for line in rig.implausible() {
        log::warn!("{}: {line}", path.display());
    }
    Ok(rig)
}

#[cfg(test)]
mod tests {
    use super::*;

    const NUSCENES: &str = r#"[{"channel": "CAM_FRONT", "translation": [1.7, 0.0, 1.5], "rotation": [0.5, -0.5, 0.5, -0.5],
        "camera_intrinsic": [[1266.0, 0.0, 816.0], [0.0, 1266.0, 491.0], [0.0, 0.0, 1.0]]}]"#;

    #[test]
    fn detects_by_extension_and_content() {
        let native = crate::DEFAULT_RIG_JSON;
        assert_eq!(detect(Path::new("a.json"), native).unwrap(), Format::Native);
        assert_eq!(detect(Path::new("a.rig"), native).unwrap(), Format::Native);
        assert_eq!(
            detect(Path::new("a.json"), NUSCENES).unwrap(),
            Format::NuScenes
        );
        let single = NUSCENES.trim_start_matches('[').trim_end_matches(']');
        assert_eq!(detect(Path::new("cs"), single).unwrap(), Format::NuScenes);
        assert_eq!(
            detect(Path::new("r.yml"), "cameras: {}").unwrap(),
            Format::RosExtrinsics
        );
        assert_eq!(
            detect(Path::new("r"), "cameras: {}").unwrap(),
            Format::RosExtrinsics
        );
    }

    #[test]
    fn unknown_content_is_refused_by_name() {
        let err = detect(Path::new("x.json"), r#"{"lanes": []}"#).unwrap_err();
        assert!(matches!(err, CalibError::UnknownFormat { .. }), "{err}");
        assert!(
            err.to_string().starts_with("x.json: not a rig file"),
            "{err}"
        );
        let err = detect(Path::new("x.yaml"), "foo: 1").unwrap_err();
        assert!(matches!(err, CalibError::UnknownFormat { .. }), "{err}");
        let err = detect(Path::new("x.json"), "{\n  \"cameras\": [,]\n}").unwrap_err();
        assert!(matches!(err, CalibError::Json { line: 2, .. }), "{err}");
    }

    #[test]
    fn rig_load_dispatches_to_nuscenes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("calibrated_sensor.json");
        std::fs::write(&path, NUSCENES).unwrap();
        let rig = Rig::load(&path).unwrap();
        assert_eq!(rig.cameras[0].name, "CAM_FRONT");
        assert_eq!(rig.cameras[0].width, 1600);
    }

    #[test]
    fn missing_file_is_not_found() {
        let err = Rig::load("/nonexistent/bevloc/rig.json").unwrap_err();
        assert!(matches!(err, CalibError::NotFound { .. }), "{err}");
        assert_eq!(
            err.to_string(),
            "/nonexistent/bevloc/rig.json: file not found"
        );
    }

    #[test]
    fn unreadable_file_is_io() {
        // A directory exists but cannot be read as a file.
        let dir = tempfile::tempdir().unwrap();
        let err = Rig::load(dir.path()).unwrap_err();
        assert!(matches!(err, CalibError::Io { .. }), "{err}");
    }

    #[test]
    fn rigs_round_trip_through_the_native_writer() {
        let mut rig = Rig::default_six();
        rig.cameras[2].distortion = crate::Distortion::RadTan {
            k1: -0.31,
            k2: 0.12,
            p1: 1e-4,
            p2: -3e-4,
            k3: -0.017,
        };
        rig.cameras[4].intrinsics.cx = 829.2237419985698;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rig.json");
        rig.save(&path).unwrap();
        let again = Rig::load(&path).unwrap();
        assert_eq!(again.name, rig.name);
        for (a, b) in again.cameras.iter().zip(&rig.cameras) {
            assert_eq!(
                (&a.name, a.width, a.height, a.intrinsics, a.distortion),
                (&b.name, b.width, b.height, b.intrinsics, b.distortion)
            );
            let d = (a.vehicle_from_camera.to_homogeneous()
                - b.vehicle_from_camera.to_homogeneous())
            .abs()
            .max();
            assert!(d < 1e-12, "{}: {d}", a.name);
        }
        assert_eq!(again.to_native_json(), rig.to_native_json());
    }
}
