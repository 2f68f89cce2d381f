//! The nuScenes `calibrated_sensor` rig format: any text gives a validated rig or a
//! `CalibError`.
#![no_main]

use std::path::Path;

use bevloc_calib::formats::nuscenes::{self, NuScenesOptions};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(rig) = nuscenes::parse(text, Path::new("fuzz.json"), &NuScenesOptions::default()) {
        let _ = rig.implausible();
    }
});
