//! The replay folder's index (`replay.json`): any text gives a source or a `CaptureError`. An
//! index that opens also allocates its frame set and plays back (its frame files do not
//! exist, so each set is an error or a degraded set, never a panic).
#![no_main]

use bevloc_capture::{FrameSet, FrameSource, ReplaySource};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().expect("a temporary folder");
    std::fs::write(dir.path().join("replay.json"), data).expect("the index is written");
    let Ok(mut source) = ReplaySource::open(dir.path()) else {
        return;
    };
    let Ok(mut set) = FrameSet::new(source.streams()) else {
        return;
    };
    for _ in 0..4 {
        if !matches!(source.next_set(&mut set), Ok(true) | Err(_)) {
            break;
        }
    }
});
