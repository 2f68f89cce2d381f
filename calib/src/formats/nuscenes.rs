//! nuScenes `calibrated_sensor` records (JSON): one record, or an array of them.
//!
//! ```json
//! { "token": "1d31c729b073425e8e0202c5c6e66ee1",
//!   "sensor_token": "725903f5b62f56118f4094b46a4470d8",
//!   "channel": "CAM_FRONT",
//!   "translation": [1.70079118954, 0.0159456324149, 1.51095763913],
//!   "rotation": [0.4998015430569128, -0.5030316162024876, 0.4997798114386805, -0.49737083824542755],
//!   "camera_intrinsic": [[1266.417203046554, 0.0, 816.2670197447984],
//!                        [0.0, 1266.417203046554, 491.50706579294757],
//!                        [0.0, 0.0, 1.0]] }
//! ```
//!
//! `translation`/`rotation` (`[w, x, y, z]`) are sensor-to-ego, which is `vehicle_from_camera`:
//! the nuScenes ego frame is x forward, y left, z up, like ours. `channel` is not part of the
//! official table (it lives in `sensor`); where absent the name falls back to `sensor_token`,
//! then `token`, unless the caller passes names. Records carry no image size, so the caller
//! passes one (default 1600x900, the nuScenes camera size). Records with an empty
//! `camera_intrinsic` (lidar, radar) are skipped. nuScenes images are undistorted.

use std::path::Path;

use serde::Deserialize;

use crate::camera::{Camera, Distortion, Intrinsics};
use crate::error::CalibError;
use crate::rig::Rig;
use crate::validate::pose_from_parts;

/// What `calibrated_sensor` records do not say.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NuScenesOptions {
    /// Rig name; `None` uses the file's stem.
    pub rig_name: Option<String>,
    /// Camera names in record order (camera records only); empty uses each record's
    /// `channel`, `sensor_token` or `token`.
    pub camera_names: Vec<String>,
    /// Image width of every camera, px.
    pub width: u32,
    /// Image height of every camera, px.
    pub height: u32,
}

impl Default for NuScenesOptions {
    /// No names given, nuScenes' 1600x900 images.
    fn default() -> Self {
        NuScenesOptions {
            rig_name: None,
            camera_names: Vec::new(),
            width: 1600,
            height: 900,
        }
    }
}

/// One `calibrated_sensor` record; other fields are ignored.
#[derive(Debug, Deserialize)]
struct Record {
    #[serde(default)]
    token: Option<String>,
    #[serde(default)]
    sensor_token: Option<String>,
    #[serde(default)]
    channel: Option<String>,
    translation: [f64; 3],
    rotation: [f64; 4],
    #[serde(default)]
    camera_intrinsic: Vec<Vec<f64>>,
}

/// Parses one record or an array of records into a validated rig. `path` names the file in
/// errors and gives the default rig name.
pub fn parse(text: &str, path: &Path, options: &NuScenesOptions) -> Result<Rig, CalibError> {
    let records: Vec<Record> = if text.trim_start().starts_with('[') {
        serde_json::from_str(text)
    } else {
        serde_json::from_str::<Record>(text).map(|r| vec![r])
    }
    .map_err(|e| CalibError::json(path, &e))?;
    let cameras: Vec<(usize, Record)> = records
        .into_iter()
        .enumerate()
        .filter(|(_, r)| !r.camera_intrinsic.is_empty())
        .collect();
    if !options.camera_names.is_empty() && options.camera_names.len() != cameras.len() {
        return Err(CalibError::NameCount {
            file: Some(path.to_path_buf()),
            expected: cameras.len(),
            given: options.camera_names.len(),
        });
    }
    let cameras = cameras
        .into_iter()
        .enumerate()
        .map(|(i, (index, record))| {
            let name = match options.camera_names.get(i) {
                Some(name) => name.clone(),
                None => record
                    .channel
                    .clone()
                    .or_else(|| record.sensor_token.clone())
                    .or_else(|| record.token.clone())
                    .ok_or(CalibError::MissingName { file: None, index })?,
            };
            camera(name, record, options)
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.in_file(path))?;
    let name = options.rig_name.clone().unwrap_or_else(|| {
        path.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "nuscenes".to_string())
    });
    let rig = Rig { name, cameras };
    rig.validate().map_err(|e| e.in_file(path))?;
    Ok(rig)
}

/// Reads and parses a `calibrated_sensor` file.
pub fn load(path: &Path, options: &NuScenesOptions) -> Result<Rig, CalibError> {
    parse(&super::read(path)?, path, options)
}

/// Converts one camera record; the intrinsic must be `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
fn camera(name: String, record: Record, options: &NuScenesOptions) -> Result<Camera, CalibError> {
    let k = &record.camera_intrinsic;
    let shape = |found: String| CalibError::BadShape {
        file: None,
        camera: name.clone(),
        field: "camera_intrinsic".to_string(),
        expected: "a 3x3 row-major matrix".to_string(),
        found,
    };
    let rows: [&Vec<f64>; 3] = match k.as_slice() {
        [a, b, c] => [a, b, c],
        _ => return Err(shape(format!("{} rows", k.len()))),
    };
    let mut m = [[0.0; 3]; 3];
    for (r, row) in rows.iter().enumerate() {
        m[r] = match row.as_slice() {
            &[a, b, c] => [a, b, c],
            _ => return Err(shape(format!("{} entries in row {r}", row.len()))),
        };
    }
    let zero_entries = [
        (m[0][1], "[0][1] (skew)"),
        (m[1][0], "[1][0]"),
        (m[2][0], "[2][0]"),
        (m[2][1], "[2][1]"),
    ];
    for (value, at) in zero_entries {
        if value != 0.0 {
            return Err(CalibError::Unsupported {
                file: None,
                camera: name,
                field: format!("camera_intrinsic{at}"),
                reason: format!("must be 0 for a pinhole camera, got {value}"),
            });
        }
    }
    if m[2][2] != 1.0 {
        return Err(CalibError::Unsupported {
            file: None,
            camera: name,
            field: "camera_intrinsic[2][2]".to_string(),
            reason: format!("must be 1, got {}", m[2][2]),
        });
    }
    let vehicle_from_camera = pose_from_parts(
        &name,
        "translation",
        record.translation,
        "rotation",
        record.rotation,
    )?;
    Ok(Camera {
        name,
        width: options.width,
        height: options.height,
        intrinsics: Intrinsics {
            fx: m[0][0],
            fy: m[1][1],
            cx: m[0][2],
            cy: m[1][2],
        },
        distortion: Distortion::None,
        vehicle_from_camera,
    })
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;

    const FRONT: &str = r#"{
  "token": "1d31c729b073425e8e0202c5c6e66ee1",
  "sensor_token": "725903f5b62f56118f4094b46a4470d8",
  "channel": "CAM_FRONT",
  "translation": [1.70079118954, 0.0159456324149, 1.51095763913],
  "rotation": [0.4998015430569128, -0.5030316162024876, 0.4997798114386805, -0.49737083824542755],
  "camera_intrinsic": [[1266.417203046554, 0.0, 816.2670197447984],
                       [0.0, 1266.417203046554, 491.50706579294757],
                       [0.0, 0.0, 1.0]]
}"#;

    const LIDAR: &str = r#"{
  "token": "a183049901c24361a6b0b11b8013137c",
  "sensor_token": "dc8b396651c05aedbb9cdaae573bb567",
  "translation": [0.943713, 0.0, 1.84023],
  "rotation": [0.7077955119163518, -0.006492242056004365, 0.010646214713995808, -0.7063073142877817],
  "camera_intrinsic": []
}"#;

    fn p() -> &'static Path {
        Path::new("data/calibrated_sensor.json")
    }

    #[test]
    fn one_record_becomes_one_camera() {
        let rig = parse(FRONT, p(), &NuScenesOptions::default()).unwrap();
        assert_eq!(rig.name, "calibrated_sensor");
        let c = &rig.cameras[0];
        assert_eq!(c.name, "CAM_FRONT");
        assert_eq!((c.width, c.height), (1600, 900));
        assert_eq!(c.intrinsics.fx, 1266.417203046554);
        assert_eq!(c.intrinsics.cy, 491.50706579294757);
        assert!(
            (c.vehicle_from_camera.translation.vector
                - Vector3::new(1.70079118954, 0.0159456324149, 1.51095763913))
            .norm()
                < 1e-15
        );
        // The front camera looks forward: its optical axis is vehicle +x within a degree.
        let z = c.vehicle_from_camera.rotation * Vector3::z();
        assert!(z.x > 0.9998, "{z}");
    }

    #[test]
    fn array_skips_non_camera_records_and_falls_back_to_tokens() {
        let text = format!(
            "[{LIDAR}, {}]",
            FRONT.replace(r#""channel": "CAM_FRONT","#, "")
        );
        let rig = parse(&text, p(), &NuScenesOptions::default()).unwrap();
        assert_eq!(rig.cameras.len(), 1);
        assert_eq!(rig.cameras[0].name, "725903f5b62f56118f4094b46a4470d8");
    }

    #[test]
    fn caller_names_and_size_win() {
        let options = NuScenesOptions {
            rig_name: Some("mine".into()),
            camera_names: vec!["front".into()],
            width: 1920,
            height: 1080,
        };
        let rig = parse(&format!("[{LIDAR}, {FRONT}]"), p(), &options).unwrap();
        assert_eq!(rig.name, "mine");
        assert_eq!(rig.cameras[0].name, "front");
        assert_eq!((rig.cameras[0].width, rig.cameras[0].height), (1920, 1080));

        let options = NuScenesOptions {
            camera_names: vec!["a".into(), "b".into()],
            ..Default::default()
        };
        let err = parse(FRONT, p(), &options).unwrap_err();
        assert!(
            matches!(
                err,
                CalibError::NameCount {
                    expected: 1,
                    given: 2,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn only_lidar_is_an_empty_rig() {
        let err = parse(LIDAR, p(), &NuScenesOptions::default()).unwrap_err();
        assert!(
            matches!(err, CalibError::EmptyRig { file: Some(_) }),
            "{err}"
        );
    }

    #[test]
    fn unnamed_record_is_rejected() {
        let text = r#"{"translation": [0,0,0], "rotation": [1,0,0,0], "camera_intrinsic": [[1,0,0],[0,1,0],[0,0,1]]}"#;
        let err = parse(text, p(), &NuScenesOptions::default()).unwrap_err();
        assert!(
            matches!(err, CalibError::MissingName { index: 0, .. }),
            "{err}"
        );
    }

    #[test]
    fn bad_intrinsic_shapes_and_skew_are_rejected() {
        let text = FRONT.replace("[0.0, 0.0, 1.0]]", "[0.0, 0.0]]");
        let err = parse(&text, p(), &NuScenesOptions::default()).unwrap_err();
        assert!(
            matches!(&err, CalibError::BadShape { camera, .. } if camera == "CAM_FRONT"),
            "{err}"
        );
        assert!(err.to_string().contains("2 entries in row 2"), "{err}");

        let text = FRONT.replace("[[1266.417203046554, 0.0,", "[[1266.417203046554, 0.5,");
        let err = parse(&text, p(), &NuScenesOptions::default()).unwrap_err();
        assert!(
            err.to_string().contains("camera_intrinsic[0][1] (skew)"),
            "{err}"
        );
    }

    #[test]
    fn bad_rotation_names_the_field() {
        let text = FRONT.replace("[0.4998015430569128,", "[0.9,");
        let err = parse(&text, p(), &NuScenesOptions::default()).unwrap_err();
        assert!(
            matches!(&err, CalibError::NonUnitQuaternion { field, .. } if field == "rotation"),
            "{err}"
        );
        assert!(
            err.to_string()
                .starts_with("data/calibrated_sensor.json: camera `CAM_FRONT`"),
            "{err}"
        );
    }

    #[test]
    fn principal_point_is_checked_against_the_given_size() {
        let options = NuScenesOptions {
            width: 800,
            ..Default::default()
        };
        let err = parse(FRONT, p(), &options).unwrap_err();
        assert!(
            matches!(&err, CalibError::PrincipalPointOutside { field, .. } if field == "cx"),
            "{err}"
        );
    }
}
