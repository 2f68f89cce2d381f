//! ROS: `camera_info` YAML files (the `camera_calibration_parsers` format) for intrinsics, plus
//! one extrinsics YAML that lists the rig's cameras in order.
//!
//! The extrinsics file is what [`crate::Rig::load`] takes:
//!
//! ```yaml
//! name: my_rig                      # optional; default: the file's stem
//! cameras:                          # in rig order
//!   CAM_FRONT:
//!     camera_info: front.yaml       # optional, relative to this file; default CAM_FRONT.yaml
//!     translation: [1.70, 0.02, 1.51]          # vehicle_from_camera, metres
//!     rotation_wxyz: [0.5, -0.5, 0.5, -0.5]    # vehicle_from_camera
//! ```
//!
//! Each `camera_info` file:
//!
//! ```yaml
//! image_width: 1600
//! image_height: 900
//! camera_name: CAM_FRONT
//! camera_matrix: {rows: 3, cols: 3, data: [1266, 0, 816, 0, 1266, 491, 0, 0, 1]}
//! distortion_model: plumb_bob
//! distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
//! ```
//!
//! The rig's camera name is the key in the extrinsics file; `camera_name` is not used (ROS names
//! are often driver names). `camera_matrix` and the distortion describe the raw image;
//! `rectification_matrix` and `projection_matrix` are ignored. Distortion models: `plumb_bob`
//! (4 or 5 coefficients), `rational_polynomial` when k4..k6 are zero; a missing model, an empty
//! list or all-zero coefficients mean none.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde::de::{Deserializer, MapAccess, Visitor};

use crate::camera::{Camera, Distortion, Intrinsics};
use crate::error::CalibError;
use crate::rig::Rig;
use crate::validate::pose_from_parts;

/// The intrinsic part of one `camera_info` file, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// `camera_name`, if the file has one.
    pub camera_name: Option<String>,
    /// `image_width`, px.
    pub width: u32,
    /// `image_height`, px.
    pub height: u32,
    /// From `camera_matrix`.
    pub intrinsics: Intrinsics,
    /// From `distortion_model` and `distortion_coefficients`.
    pub distortion: Distortion,
}

/// A `{rows, cols, data}` matrix as `camera_calibration_parsers` writes it.
#[derive(Debug, Deserialize)]
struct RosMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

/// The raw `camera_info` file; fields not listed are ignored.
#[derive(Debug, Deserialize)]
struct RawCameraInfo {
    image_width: u32,
    image_height: u32,
    #[serde(default)]
    camera_name: Option<String>,
    camera_matrix: RosMatrix,
    #[serde(default)]
    distortion_model: Option<String>,
    #[serde(default)]
    distortion_coefficients: Option<RosMatrix>,
}

/// One camera's entry in the extrinsics file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Extrinsic {
    #[serde(default)]
    camera_info: Option<PathBuf>,
    translation: [f64; 3],
    rotation_wxyz: [f64; 4],
}

/// The extrinsics file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExtrinsicsFile {
    #[serde(default)]
    name: Option<String>,
    cameras: OrderedCameras,
}

/// The `cameras` mapping in file order (a `HashMap` would lose the rig order).
#[derive(Debug)]
struct OrderedCameras(Vec<(String, Extrinsic)>);

impl<'de> Deserialize<'de> for OrderedCameras {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct OrderedVisitor;
        impl<'de> Visitor<'de> for OrderedVisitor {
            type Value = OrderedCameras;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a mapping from camera name to {translation, rotation_wxyz}")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some(entry) = map.next_entry::<String, Extrinsic>()? {
                    out.push(entry);
                }
                Ok(OrderedCameras(out))
            }
        }
        deserializer.deserialize_map(OrderedVisitor)
    }
}

/// Parses and checks a `camera_info` file. `camera` (the rig's name for it) and `path` name
/// the culprit in errors.
pub fn parse_camera_info(text: &str, path: &Path, camera: &str) -> Result<CameraInfo, CalibError> {
    let raw: RawCameraInfo =
        serde_yaml_ng::from_str(text).map_err(|e| CalibError::yaml(path, &e))?;
    info_from_raw(raw, camera).map_err(|e| e.in_file(path))
}

/// Reads and parses a `camera_info` file.
pub fn load_camera_info(path: &Path, camera: &str) -> Result<CameraInfo, CalibError> {
    parse_camera_info(&super::read(path)?, path, camera)
}

/// Parses an extrinsics file and loads the `camera_info` files it refers to (relative paths
/// are relative to `path`'s folder).
pub fn parse_extrinsics(text: &str, path: &Path) -> Result<Rig, CalibError> {
    let file: ExtrinsicsFile =
        serde_yaml_ng::from_str(text).map_err(|e| CalibError::yaml(path, &e))?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut cameras = Vec::with_capacity(file.cameras.0.len());
    for (name, extrinsic) in file.cameras.0 {
        let vehicle_from_camera = pose_from_parts(
            &name,
            "translation",
            extrinsic.translation,
            "rotation_wxyz",
            extrinsic.rotation_wxyz,
        )
        .map_err(|e| e.in_file(path))?;
        let info_path = dir.join(
            extrinsic
                .camera_info
                .unwrap_or_else(|| PathBuf::from(format!("{name}.yaml"))),
        );
        let info = match load_camera_info(&info_path, &name) {
            Err(CalibError::NotFound { path: info }) => {
                return Err(CalibError::MissingCameraInfo {
                    file: path.to_path_buf(),
                    camera: name,
                    info,
                });
            }
            other => other?,
        };
        cameras.push(Camera {
            name,
            width: info.width,
            height: info.height,
            intrinsics: info.intrinsics,
            distortion: info.distortion,
            vehicle_from_camera,
        });
    }
    let name = file.name.unwrap_or_else(|| {
        path.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "ros".to_string())
    });
    let rig = Rig { name, cameras };
    rig.validate().map_err(|e| e.in_file(path))?;
    Ok(rig)
}

/// Reads an extrinsics file and the `camera_info` files it refers to.
pub fn load(path: &Path) -> Result<Rig, CalibError> {
    parse_extrinsics(&super::read(path)?, path)
}

/// Checks the matrix shapes and converts to intrinsics and distortion.
fn info_from_raw(raw: RawCameraInfo, camera: &str) -> Result<CameraInfo, CalibError> {
    let shape = |field: &str, expected: &str, found: String| CalibError::BadShape {
        file: None,
        camera: camera.to_string(),
        field: field.to_string(),
        expected: expected.to_string(),
        found,
    };
    let k = &raw.camera_matrix;
    let m: [f64; 9] = match (k.rows, k.cols, <[f64; 9]>::try_from(k.data.as_slice())) {
        (3, 3, Ok(m)) => m,
        _ => {
            return Err(shape(
                "camera_matrix",
                "rows: 3, cols: 3 with 9 data entries",
                format!(
                    "rows: {}, cols: {} with {} data entries",
                    k.rows,
                    k.cols,
                    k.data.len()
                ),
            ));
        }
    };
    let [fx, skew, cx, m10, fy, cy, m20, m21, m22] = m;
    for (value, at, want) in [
        (skew, 1, 0.0),
        (m10, 3, 0.0),
        (m20, 6, 0.0),
        (m21, 7, 0.0),
        (m22, 8, 1.0),
    ] {
        if value != want {
            return Err(CalibError::Unsupported {
                file: None,
                camera: camera.to_string(),
                field: format!("camera_matrix.data[{at}]"),
                reason: format!("must be {want} for a pinhole camera without skew, got {value}"),
            });
        }
    }
    let coefficients: &[f64] = raw
        .distortion_coefficients
        .as_ref()
        .map_or(&[], |d| d.data.as_slice());
    let distortion = distortion(raw.distortion_model.as_deref(), coefficients, camera)?;
    Ok(CameraInfo {
        camera_name: raw.camera_name,
        width: raw.image_width,
        height: raw.image_height,
        intrinsics: Intrinsics { fx, fy, cx, cy },
        distortion,
    })
}

/// Maps a ROS distortion model and its coefficients to [`Distortion`].
fn distortion(model: Option<&str>, d: &[f64], camera: &str) -> Result<Distortion, CalibError> {
    let unsupported = |field: &str, reason: String| CalibError::Unsupported {
        file: None,
        camera: camera.to_string(),
        field: field.to_string(),
        reason,
    };
    if d.iter().all(|&c| c == 0.0) {
        return Ok(Distortion::None);
    }
    let (k1, k2, p1, p2, k3) = match (model.unwrap_or("plumb_bob"), d) {
        ("plumb_bob", &[k1, k2, p1, p2]) => (k1, k2, p1, p2, 0.0),
        ("plumb_bob", &[k1, k2, p1, p2, k3]) => (k1, k2, p1, p2, k3),
        ("rational_polynomial", &[k1, k2, p1, p2, k3, ref rest @ ..])
            if rest.iter().all(|&c| c == 0.0) =>
        {
            (k1, k2, p1, p2, k3)
        }
        ("rational_polynomial", _) => {
            return Err(unsupported(
                "distortion_coefficients",
                "rational_polynomial with non-zero k4..k6 is not supported (only the five plumb_bob terms)".into(),
            ));
        }
        ("plumb_bob", _) => {
            return Err(CalibError::BadShape {
                file: None,
                camera: camera.to_string(),
                field: "distortion_coefficients".into(),
                expected: "4 or 5 entries for plumb_bob".into(),
                found: format!("{} entries", d.len()),
            });
        }
        (other, _) => {
            return Err(unsupported(
                "distortion_model",
                format!("`{other}` is not supported (plumb_bob or rational_polynomial only)"),
            ));
        }
    };
    Ok(Distortion::RadTan { k1, k2, p1, p2, k3 })
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRONT_INFO: &str = "\
image_width: 1600
image_height: 900
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [1266.4, 0, 816.3, 0, 1266.4, 491.5, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.1, 0.01, 0.001, -0.002, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [1266.4, 0, 816.3, 0, 0, 1266.4, 491.5, 0, 0, 0, 1, 0]
";

    const EXTRINSICS: &str = "\
name: two
cameras:
  CAM_FRONT:
    camera_info: front_info.yaml
    translation: [1.70, 0.02, 1.51]
    rotation_wxyz: [0.5, -0.5, 0.5, -0.5]
  CAM_BACK:
    translation: [0.0, 0.0, 1.56]
    rotation_wxyz: [0.5, -0.5, -0.5, 0.5]
";

    /// Writes the extrinsics and both camera_info files into a temporary folder.
    fn write_rig(extrinsics: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("front_info.yaml"), FRONT_INFO).unwrap();
        std::fs::write(
            dir.path().join("CAM_BACK.yaml"),
            FRONT_INFO.replace("1266.4", "800"),
        )
        .unwrap();
        let path = dir.path().join("rig.yaml");
        std::fs::write(&path, extrinsics).unwrap();
        (dir, path)
    }

    #[test]
    fn camera_info_is_parsed() {
        let info = parse_camera_info(FRONT_INFO, Path::new("f.yaml"), "CAM_FRONT").unwrap();
        assert_eq!(info.camera_name.as_deref(), Some("narrow_stereo"));
        assert_eq!((info.width, info.height), (1600, 900));
        assert_eq!(
            info.intrinsics,
            Intrinsics {
                fx: 1266.4,
                fy: 1266.4,
                cx: 816.3,
                cy: 491.5
            }
        );
        assert_eq!(
            info.distortion,
            Distortion::RadTan {
                k1: -0.1,
                k2: 0.01,
                p1: 0.001,
                p2: -0.002,
                k3: 0.0
            }
        );
    }

    #[test]
    fn zero_or_missing_distortion_is_none() {
        let text = FRONT_INFO.replace("[-0.1, 0.01, 0.001, -0.002, 0.0]", "[0, 0, 0, 0, 0]");
        assert_eq!(
            parse_camera_info(&text, Path::new("f.yaml"), "C")
                .unwrap()
                .distortion,
            Distortion::None
        );
        let text: String = FRONT_INFO
            .lines()
            .take(7)
            .map(|l| format!("{l}\n"))
            .collect();
        assert_eq!(
            parse_camera_info(&text, Path::new("f.yaml"), "C")
                .unwrap()
                .distortion,
            Distortion::None
        );
    }

    #[test]
    fn unsupported_distortion_is_named() {
        let text = FRONT_INFO.replace("plumb_bob", "equidistant");
        let err = parse_camera_info(&text, Path::new("f.yaml"), "CAM_X").unwrap_err();
        assert!(
            matches!(&err, CalibError::Unsupported { field, .. } if field == "distortion_model"),
            "{err}"
        );
        assert!(
            err.to_string().starts_with("f.yaml: camera `CAM_X`"),
            "{err}"
        );

        let text = FRONT_INFO.replace("[-0.1, 0.01, 0.001, -0.002, 0.0]", "[-0.1, 0.01, 0.001]");
        let err = parse_camera_info(&text, Path::new("f.yaml"), "CAM_X").unwrap_err();
        assert!(matches!(err, CalibError::BadShape { .. }), "{err}");

        let text = FRONT_INFO
            .replace("plumb_bob", "rational_polynomial")
            .replace(
                "[-0.1, 0.01, 0.001, -0.002, 0.0]",
                "[-0.1, 0.01, 0.001, -0.002, 0.0, 0, 0, 0]",
            );
        assert!(matches!(
            parse_camera_info(&text, Path::new("f.yaml"), "C")
                .unwrap()
                .distortion,
            Distortion::RadTan { .. }
        ));
    }

    #[test]
    fn camera_matrix_shape_and_skew_are_checked() {
        let text = FRONT_INFO.replace(
            "data: [1266.4, 0, 816.3, 0, 1266.4, 491.5, 0, 0, 1]",
            "data: [1266.4, 0, 816.3]",
        );
        let err = parse_camera_info(&text, Path::new("f.yaml"), "C").unwrap_err();
        assert!(
            matches!(&err, CalibError::BadShape { field, .. } if field == "camera_matrix"),
            "{err}"
        );
        let text = FRONT_INFO.replace("data: [1266.4, 0, 816.3,", "data: [1266.4, 2, 816.3,");
        let err = parse_camera_info(&text, Path::new("f.yaml"), "C").unwrap_err();
        assert!(err.to_string().contains("camera_matrix.data[1]"), "{err}");
    }

    #[test]
    fn yaml_errors_have_line_and_column() {
        let text = FRONT_INFO.replace("image_height: 900", "image_height: [900");
        let err = parse_camera_info(&text, Path::new("f.yaml"), "C").unwrap_err();
        assert!(
            matches!(
                err,
                CalibError::Yaml {
                    line: Some(_),
                    column: Some(_),
                    ..
                }
            ),
            "{err}"
        );
        let text = FRONT_INFO.replace("image_width: 1600", "image_width: -1600");
        let err = parse_camera_info(&text, Path::new("f.yaml"), "C").unwrap_err();
        assert!(
            matches!(err, CalibError::Yaml { line: Some(1), .. }),
            "{err}"
        );
        assert!(err.to_string().starts_with("f.yaml:1:"), "{err}");
    }

    #[test]
    fn extrinsics_file_loads_a_rig_in_file_order() {
        let (_dir, path) = write_rig(EXTRINSICS);
        let rig = crate::Rig::load(&path).unwrap();
        assert_eq!(rig.name, "two");
        let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["CAM_FRONT", "CAM_BACK"]);
        assert_eq!(rig.cameras[1].intrinsics.fx, 800.0);
        let z = rig.cameras[1].vehicle_from_camera.rotation * nalgebra::Vector3::z();
        assert!(
            (z + nalgebra::Vector3::x()).norm() < 1e-12,
            "back camera looks backwards: {z}"
        );
    }

    #[test]
    fn missing_camera_info_names_camera_and_file() {
        let (dir, path) = write_rig(EXTRINSICS);
        std::fs::remove_file(dir.path().join("CAM_BACK.yaml")).unwrap();
        let err = crate::Rig::load(&path).unwrap_err();
        assert!(
            matches!(&err, CalibError::MissingCameraInfo { camera, .. } if camera == "CAM_BACK"),
            "{err}"
        );
        assert!(err.to_string().contains("CAM_BACK.yaml"), "{err}");
    }

    #[test]
    fn bad_extrinsics_name_the_extrinsics_file() {
        let (_dir, path) =
            write_rig(&EXTRINSICS.replace("[0.5, -0.5, -0.5, 0.5]", "[0.5, -0.5, -0.5, .nan]"));
        let err = crate::Rig::load(&path).unwrap_err();
        assert!(
            matches!(&err, CalibError::NonFinite { file: Some(f), camera, field, .. }
                if f == &path && camera == "CAM_BACK" && field == "rotation_wxyz[3]"),
            "{err}"
        );
        let (_dir, path) = write_rig(&EXTRINSICS.replace(
            "rotation_wxyz: [0.5, -0.5, 0.5, -0.5]",
            "rotation: [1, 0, 0, 0]",
        ));
        let err = crate::Rig::load(&path).unwrap_err();
        assert!(matches!(err, CalibError::Yaml { .. }), "{err}");
    }

    #[test]
    fn lone_camera_info_is_refused_with_a_hint() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("front.yaml");
        std::fs::write(&path, FRONT_INFO).unwrap();
        let err = crate::Rig::load(&path).unwrap_err();
        assert!(matches!(err, CalibError::UnknownFormat { .. }), "{err}");
        assert!(err.to_string().contains("extrinsics"), "{err}");
    }
}
