//! bevloc's native rig format (JSON), flat per camera so that it is easy to write by hand:
//!
//! ```json
//! { "name": "my_rig",
//!   "cameras": [
//!     { "name": "CAM_FRONT", "width": 1600, "height": 900,
//!       "fx": 1266.0, "fy": 1266.0, "cx": 816.0, "cy": 491.0,
//!       "distortion": { "model": "none" },
//!       "translation_m": [1.70, 0.02, 1.51],
//!       "rotation_wxyz": [0.5, -0.5, 0.5, -0.5] } ] }
//! ```
//!
//! `translation_m` and `rotation_wxyz` are `vehicle_from_camera`. `distortion` may be omitted
//! (none) or `{"model": "rad_tan", "k1": .., "k2": .., "p1": .., "p2": .., "k3": ..}`. Unknown
//! fields are errors, so that a misspelt key is not silently ignored.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::camera::{Camera, Distortion, Intrinsics};
use crate::error::CalibError;
use crate::rig::Rig;
use crate::validate::pose_from_parts;

/// The file's top level.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct NativeRig {
    name: String,
    cameras: Vec<NativeCamera>,
}

/// One camera as the file spells it.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct NativeCamera {
    name: String,
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    #[serde(default)]
    distortion: Distortion,
    translation_m: [f64; 3],
    rotation_wxyz: [f64; 4],
}

/// Parses and validates a native rig. `path` only names the file in errors.
pub fn parse(text: &str, path: &Path) -> Result<Rig, CalibError> {
    let file: NativeRig = serde_json::from_str(text).map_err(|e| CalibError::json(path, &e))?;
    let cameras = file
        .cameras
        .into_iter()
        .map(|c| {
            let vehicle_from_camera = pose_from_parts(
                &c.name,
                "translation_m",
                c.translation_m,
                "rotation_wxyz",
                c.rotation_wxyz,
            )?;
            Ok(Camera {
                name: c.name,
                width: c.width,
                height: c.height,
                intrinsics: Intrinsics {
                    fx: c.fx,
                    fy: c.fy,
                    cx: c.cx,
                    cy: c.cy,
                },
                distortion: c.distortion,
                vehicle_from_camera,
            })
        })
        .collect::<Result<Vec<_>, CalibError>>()
        .map_err(|e| e.in_file(path))?;
    let rig = Rig {
        name: file.name,
        cameras,
    };
    rig.validate().map_err(|e| e.in_file(path))?;
    Ok(rig)
}

/// Reads, parses and validates a native rig file.
pub fn load(path: &Path) -> Result<Rig, CalibError> {
    parse(&super::read(path)?, path)
}

/// The rig as pretty-printed native JSON with a trailing newline. Numbers are written in
/// shortest round-trip form, so [`parse`] gives back the same values (the quaternion up to the
/// renormalization, about 1e-16).
pub fn to_string(rig: &Rig) -> String {
    let file = NativeRig {
        name: rig.name.clone(),
        cameras: rig
            .cameras
            .iter()
            .map(|c| {
                let t = &c.vehicle_from_camera.translation.vector;
                let q = c.vehicle_from_camera.rotation.quaternion();
                NativeCamera {
                    name: c.name.clone(),
                    width: c.width,
                    height: c.height,
                    fx: c.intrinsics.fx,
                    fy: c.intrinsics.fy,
                    cx: c.intrinsics.cx,
                    cy: c.intrinsics.cy,
                    distortion: c.distortion,
                    translation_m: [t.x, t.y, t.z],
                    rotation_wxyz: [q.w, q.i, q.j, q.k],
                }
            })
            .collect(),
    };
    // Serializing plain structs of numbers and strings into a String cannot fail; NaN would
    // become `null`, which is why `save` validates first.
    let mut text = collapse_number_arrays(&serde_json::to_string_pretty(&file).unwrap_or_default());
    text.push('\n');
    text
}

/// Puts arrays of plain numbers on one line (`[1.5, 0.5, 1.52]`): serde_json's pretty printer
/// gives every number its own line, which makes poses hard to read and to edit by hand.
fn collapse_number_arrays(pretty: &str) -> String {
    let mut out = String::with_capacity(pretty.len());
    let mut rest = pretty;
    while let Some(open) = rest.find("[\n") {
        out.push_str(&rest[..open]);
        let after = &rest[open + 1..];
        let numeric = after
            .find(']')
            .map(|close| (close, &after[..close]))
            .filter(|(_, body)| {
                body.chars().all(|c| {
                    c.is_ascii_digit()
                        || matches!(c, '.' | '-' | '+' | 'e' | 'E' | ',' | ' ' | '\n')
                })
            });
        match numeric {
            Some((close, body)) => {
                let items: Vec<&str> = body.split(',').map(str::trim).collect();
                out.push('[');
                out.push_str(&items.join(", "));
                out.push(']');
                rest = &after[close + 1..];
            }
            None => {
                out.push('[');
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

/// Validates the rig and writes it as native JSON.
pub fn save(rig: &Rig, path: &Path) -> Result<(), CalibError> {
    rig.validate().map_err(|e| e.in_file(path))?;
    std::fs::write(path, to_string(rig)).map_err(|source| CalibError::Write {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;

    const ONE: &str = r#"{
  "name": "one",
  "cameras": [
    {
      "name": "CAM_FRONT",
      "width": 1600, "height": 900,
      "fx": 1266.0, "fy": 1266.0, "cx": 816.0, "cy": 491.0,
      "distortion": { "model": "rad_tan", "k1": -0.1, "k2": 0.01, "p1": 0.001, "p2": -0.002, "k3": 0.0 },
      "translation_m": [1.7, 0.02, 1.51],
      "rotation_wxyz": [0.5, -0.5, 0.5, -0.5]
    }
  ]
}"#;

    fn p() -> PathBuf {
        PathBuf::from("dir/rig.json")
    }

    #[test]
    fn parses_fields_and_distortion() {
        let rig = parse(ONE, &p()).unwrap();
        assert_eq!(rig.name, "one");
        let c = &rig.cameras[0];
        assert_eq!((c.width, c.height), (1600, 900));
        assert_eq!(
            c.intrinsics,
            Intrinsics {
                fx: 1266.0,
                fy: 1266.0,
                cx: 816.0,
                cy: 491.0
            }
        );
        assert_eq!(
            c.distortion,
            Distortion::RadTan {
                k1: -0.1,
                k2: 0.01,
                p1: 0.001,
                p2: -0.002,
                k3: 0.0
            }
        );
        // [0.5, -0.5, 0.5, -0.5] maps the optical axis (camera z) to vehicle x (forward) and
        // camera y (down) to vehicle -z.
        let z = c.vehicle_from_camera.rotation * nalgebra::Vector3::z();
        let y = c.vehicle_from_camera.rotation * nalgebra::Vector3::y();
        assert!((z - nalgebra::Vector3::x()).norm() < 1e-12, "{z}");
        assert!((y + nalgebra::Vector3::z()).norm() < 1e-12, "{y}");
    }

    #[test]
    fn distortion_defaults_to_none() {
        let text = ONE.replace(
            r#""distortion": { "model": "rad_tan", "k1": -0.1, "k2": 0.01, "p1": 0.001, "p2": -0.002, "k3": 0.0 },"#,
            "",
        );
        assert_eq!(
            parse(&text, &p()).unwrap().cameras[0].distortion,
            Distortion::None
        );
    }

    #[test]
    fn round_trip_is_exact() {
        let rig = parse(ONE, &p()).unwrap();
        let again = parse(&to_string(&rig), &p()).unwrap();
        assert_eq!(rig.cameras[0].intrinsics, again.cameras[0].intrinsics);
        let a = rig.cameras[0].vehicle_from_camera.to_homogeneous();
        let b = again.cameras[0].vehicle_from_camera.to_homogeneous();
        assert!((a - b).abs().max() < 1e-12);
    }

    #[test]
    fn writer_puts_number_arrays_on_one_line() {
        let text = to_string(&parse(ONE, &p()).unwrap());
        assert!(
            text.contains(r#""translation_m": [1.7, 0.02, 1.51],"#),
            "{text}"
        );
        assert!(
            text.contains(r#""rotation_wxyz": [0.5, -0.5, 0.5, -0.5]"#),
            "{text}"
        );
        assert!(text.contains("\"cameras\": [\n"), "{text}");
    }

    #[test]
    fn syntax_error_has_line_and_column() {
        let text = ONE.replace(r#""fy": 1266.0"#, r#""fy": 1266.0.0"#);
        let err = parse(&text, &p()).unwrap_err();
        assert!(matches!(err, CalibError::Json { line: 7, .. }), "{err}");
        assert!(err.to_string().starts_with("dir/rig.json:7:"), "{err}");
    }

    #[test]
    fn missing_and_unknown_fields_are_named() {
        let err = parse(&ONE.replace(r#""cx": 816.0, "#, ""), &p()).unwrap_err();
        assert!(err.to_string().contains("missing field `cx`"), "{err}");
        let err = parse(
            &ONE.replace(r#""cx": 816.0"#, r#""cx": 816.0, "cz": 1"#),
            &p(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("unknown field `cz`"), "{err}");
    }

    #[test]
    fn non_unit_quaternion_names_file_camera_and_field() {
        let err = parse(
            &ONE.replace("[0.5, -0.5, 0.5, -0.5]", "[0.5, -0.5, 0.5, 0.5, -0.5]"),
            &p(),
        );
        assert!(matches!(err, Err(CalibError::Json { .. })));
        let err = parse(
            &ONE.replace("[0.5, -0.5, 0.5, -0.5]", "[1.0, -0.5, 0.5, -0.5]"),
            &p(),
        )
        .unwrap_err();
        assert!(
            matches!(&err, CalibError::NonUnitQuaternion { field, .. } if field == "rotation_wxyz"),
            "{err}"
        );
        let msg = err.to_string();
        assert!(
            msg.contains("dir/rig.json")
                && msg.contains("CAM_FRONT")
                && msg.contains("rotation_wxyz"),
            "{msg}"
        );
    }

    #[test]
    fn validation_errors_name_the_file() {
        let err = parse(&ONE.replace(r#""cx": 816.0"#, r#""cx": 1700.0"#), &p()).unwrap_err();
        assert!(
            matches!(&err, CalibError::PrincipalPointOutside { file: Some(f), .. } if f == &p()),
            "{err}"
        );
        let err = parse(r#"{"name": "empty", "cameras": []}"#, &p()).unwrap_err();
        assert!(
            matches!(err, CalibError::EmptyRig { file: Some(_) }),
            "{err}"
        );
    }

    #[test]
    fn save_and_load_through_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rig.json");
        let rig = parse(ONE, &p()).unwrap();
        save(&rig, &path).unwrap();
        assert_eq!(
            load(&path).unwrap().cameras[0].intrinsics,
            rig.cameras[0].intrinsics
        );
        let err = load(&dir.path().join("absent.json")).unwrap_err();
        assert!(matches!(err, CalibError::NotFound { .. }), "{err}");
        assert!(err.to_string().contains("absent.json"), "{err}");
    }

    #[test]
    fn save_refuses_an_invalid_rig() {
        let dir = tempfile::tempdir().unwrap();
        let mut rig = parse(ONE, &p()).unwrap();
        rig.cameras[0].intrinsics.fx = f64::NAN;
        let err = save(&rig, &dir.path().join("bad.json")).unwrap_err();
        assert!(matches!(err, CalibError::NonFinite { .. }), "{err}");
        assert!(!dir.path().join("bad.json").exists());
    }
}
