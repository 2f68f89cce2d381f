//! The ROS formats: a `camera_info` YAML, and the extrinsics YAML, whose camera_info files
//! are found in a folder made once with a valid file for each name the seeds use. The first
//! byte picks which parser gets the rest.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use bevloc_calib::formats::ros;
use libfuzzer_sys::fuzz_target;

const INFO: &str = "image_width: 1600\nimage_height: 900\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
data: [1266.4, 0, 816.3, 0, 1266.4, 491.5, 0, 0, 1]\ndistortion_model: plumb_bob\n\
distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.1, 0.01, 0.001, -0.002, 0.0]\n";

/// `rig.yaml` in a folder that holds `front_info.yaml` and `<camera>.yaml` for the default
/// rig's six names.
fn rig_path() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let dir = tempfile::tempdir().expect("a temporary folder").keep();
        let names = [
            "front_info",
            "CAM_FRONT",
            "CAM_FRONT_LEFT",
            "CAM_FRONT_RIGHT",
        ];
        let more = ["CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"];
        for name in names.iter().chain(&more) {
            std::fs::write(dir.join(format!("{name}.yaml")), INFO).expect("camera_info written");
        }
        dir.join("rig.yaml")
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    if which % 2 == 0 {
        let _ = ros::parse_camera_info(text, rig_path(), "CAM_FRONT");
    } else if let Ok(rig) = ros::parse_extrinsics(text, rig_path()) {
        let _ = rig.implausible();
    }
});
