//! A rig: the ordered cameras of one vehicle.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::CalibError;
use crate::formats;

/// The default six-camera rig, `rigs/nuscenes_like.json`, in the native format. See
/// `rigs/README.md` for how it was made.
pub const DEFAULT_RIG_JSON: &str = include_str!("../rigs/nuscenes_like.json");

/// Where the default rig lives in the source tree. Only meaningful where the sources are (tests,
/// tools run from the checkout); deployed code should use [`Rig::default_six`].
pub fn default_rig_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("rigs")
        .join("nuscenes_like.json")
}

/// An ordered set of cameras. The order is the order in which the model sees them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rig {
    /// Human-readable name of the rig, for reports.
    pub name: String,
    /// The cameras, in the model's input order; names are unique.
    pub cameras: Vec<Camera>,
}

impl Rig {
    /// The camera with this name, if any.
    pub fn camera(&self, name: &str) -> Option<&Camera> {
        self.cameras.iter().find(|c| c.name == name)
    }

    /// Loads and validates a rig, picking the format from the file's extension and content
    /// (see [`formats::detect`]): native JSON, nuScenes `calibrated_sensor` JSON (with
    /// [`formats::nuscenes::NuScenesOptions::default`]) or a ROS extrinsics YAML that refers to
    /// `camera_info` files.
    pub fn load(path: impl AsRef<Path>) -> Result<Rig, CalibError> {
        formats::load(path.as_ref())
    }

    /// Writes the rig in the native JSON format (after validating it, so that every rig file
    /// on disk loads again).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), CalibError> {
        formats::native::save(self, path.as_ref())
    }

    /// The rig in the native JSON format.
    pub fn to_native_json(&self) -> String {
        formats::native::to_string(self)
    }

    /// The default six-camera rig modelled on nuScenes ([`DEFAULT_RIG_JSON`]), cameras in the
    /// order CAM_FRONT_LEFT, CAM_FRONT, CAM_FRONT_RIGHT, CAM_BACK_LEFT, CAM_BACK, CAM_BACK_RIGHT.
    pub fn default_six() -> Rig {
        // The file is compiled in and checked by `default_rig` tests, so this cannot fail at
        // run time; a broken edit of the file fails those tests first.
        formats::native::parse(DEFAULT_RIG_JSON, Path::new("rigs/nuscenes_like.json"))
            .expect("the shipped default rig is valid (checked by tests)")
    }
}
