//! The board profile (TOML) of `bevloc run`: any text gives a checked profile or an error
//! naming the file. A profile that passes gives the loop times it can hold (its pace and the
//! initial pose's age limit convert to `Duration` without a panic) and names its inputs.
#![no_main]

use std::path::Path;

use bevloc_board::profile::{InitialPoseProfile, Profile};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let file = Path::new("/fuzz/board.toml");
    match Profile::parse(file, text) {
        Ok(p) => {
            assert!((1..=2).contains(&p.threads));
            let _ = p.source.period();
            match p.initial_pose {
                InitialPoseProfile::File { .. } | InitialPoseProfile::Udp { .. } => {
                    assert!(p.initial_pose.max_age().is_some_and(|d| !d.is_zero()));
                }
                _ => assert!(p.initial_pose.max_age().is_none()),
            }
            for (_, path) in p.inputs() {
                assert!(
                    path.is_absolute(),
                    "relative paths are joined to the profile's folder"
                );
            }
        }
        Err(e) => assert!(format!("{e:#}").contains("/fuzz/board.toml")),
    }
});
