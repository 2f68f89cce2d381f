//! Shared inputs for the benches: the bundled map and rig, the shipped bundles, and one
//! simulated frame set (six 1600x900 RGB frames with its perturbed initial pose).

use std::path::{Path, PathBuf};

use bevloc_calib::Rig;
use bevloc_capture::{FrameSet, FrameSource, StreamSpec};
use bevloc_map::HdMap;
use bevloc_sim::Perturbation;
use bevloc_sim::{SimFrameOptions, SimFrameSource, SimPath};

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A shipped bundle folder (`f32`, `int8-qop`).
pub fn bundle_dir(variant: &str) -> PathBuf {
    root().join("model/artifacts/edge").join(variant)
}

/// The bench's inputs.
pub struct Inputs {
    pub map: HdMap,
    pub rig: Rig,
    pub streams: Vec<StreamSpec>,
    pub set: FrameSet,
    pub initial: bevloc_runtime::Pose2,
}

/// The Tokyo map, the default rig and the first frame set of seed 1's random poses.
pub fn inputs() -> Inputs {
    let map = bevloc_map::load_map(
        &root().join("runtime/map/maps/tokyo_tier4/lanelet2_map.osm"),
        &bevloc_map::LoadOptions::default(),
    )
    .expect("the bundled map loads");
    let rig = Rig::load(root().join("calib/rigs/nuscenes_like.json")).expect("the rig loads");
    let mut src = SimFrameSource::new(
        &map,
        &rig,
        SimFrameOptions {
            seed: 1,
            path: SimPath::Random { frames: 1 },
            perturbation: Perturbation::PAPER,
            period_ns: 100_000_000,
        },
    )
    .expect("the simulator starts");
    let mut set = FrameSet::new(src.streams()).expect("a frame set");
    assert!(src.next_set(&mut set).expect("a rendered set"));
    let initial = set.initial.expect("the sim gives an initial pose");
    Inputs {
        streams: src.streams().to_vec(),
        map,
        rig,
        set,
        initial,
    }
}
