//! The replay folder's index as outside input: a frame must be a file of the folder. A name
//! that climbs out (`..`), an absolute path or one with a separator is refused at open,
//! naming the set, the frame and the name; the index as written plays back.

use bevloc_capture::{FrameSet, FrameSource, PixelFormat, ReplaySource, ReplayWriter, StreamSpec};

fn streams() -> Vec<StreamSpec> {
    ["CAM_A", "CAM_B"]
        .iter()
        .map(|c| StreamSpec {
            camera: (*c).into(),
            width: 4,
            height: 2,
            format: PixelFormat::Rgb24,
        })
        .collect()
}

/// A two-set recording in `dir`; returns its index text.
fn record(dir: &std::path::Path) -> String {
    let streams = streams();
    let mut w = ReplayWriter::create(dir, &streams).unwrap();
    let mut set = FrameSet::new(&streams).unwrap();
    for k in 0..2u64 {
        for (c, slot) in set.slots.iter_mut().enumerate() {
            slot.fill(&[k as u8 + c as u8; 24], 1_000 + k * 100, k)
                .unwrap();
        }
        set.stamp_ns = 1_000 + k * 100;
        w.push(&set).unwrap();
    }
    w.finish().unwrap();
    std::fs::read_to_string(dir.join("replay.json")).unwrap()
}

#[test]
fn frame_files_outside_the_folder_are_refused_naming_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let text = record(dir.path());
    let mut src = ReplaySource::open(dir.path()).unwrap();
    let mut set = FrameSet::new(&streams()).unwrap();
    assert!(src.next_set(&mut set).unwrap());
    assert_eq!(set.present(), 2);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let first = v["sets"][1]["frames"][1]["file"]
        .as_str()
        .unwrap()
        .to_string();
    for bad in [
        "../secret.rgb24",
        "/etc/passwd",
        "sub/x.rgb24",
        "..",
        "",
        "a\\b",
    ] {
        let mut w = v.clone();
        w["sets"][1]["frames"][1]["file"] = bad.into();
        std::fs::write(dir.path().join("replay.json"), w.to_string()).unwrap();
        let err = ReplaySource::open(dir.path()).err().unwrap().to_string();
        assert!(
            err.contains("sets[1].frames[1].file") && err.contains("replay.json"),
            "{bad:?}: {err}"
        );
    }
    assert!(
        !first.contains('/'),
        "the writer's own names are plain: {first}"
    );
}
