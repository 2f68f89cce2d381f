//! The native rig format (JSON): any text gives a validated rig or a `CalibError`; a rig that
//! loads writes back to text that loads to the same rig.
#![no_main]

use std::path::Path;

use bevloc_calib::formats::native;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz.json");
    let Ok(rig) = native::parse(text, path) else {
        return;
    };
    let _ = rig.implausible();
    let again = native::parse(&native::to_string(&rig), path).expect("a written rig loads");
    assert_eq!(again.cameras.len(), rig.cameras.len());
});
