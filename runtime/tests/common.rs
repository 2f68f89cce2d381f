//! Shared set-up: the shipped bundle, the default rig, the bundled Tokyo map, simulated sets.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use bevloc_calib::Rig;
use bevloc_capture::{FrameSet, FrameSource};
use bevloc_infer::Bundle;
use bevloc_map::HdMap;
use bevloc_runtime::{Localizer, LocalizerOptions};
use bevloc_sim::Perturbation;
use bevloc_sim::{SimFrameOptions, SimFrameSource, SimPath};

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub fn bundle(variant: &str) -> Bundle {
    Bundle::open(&root().join("model/artifacts/edge").join(variant)).unwrap()
}

/// The Tokyo map's simulated world: what [`SimFrameSource`] renders, so the localizer's map too.
pub fn map() -> HdMap {
    bevloc_sim::sim_world(
        &bevloc_map::load_map(
            &root().join("runtime/map/maps/tokyo_tier4/lanelet2_map.osm"),
            &bevloc_map::LoadOptions::default(),
        )
        .unwrap(),
    )
}

pub fn rig() -> Rig {
    Rig::load(root().join("calib/rigs/nuscenes_like.json")).unwrap()
}

/// `n` simulated sets (seed 3) with their initial and true poses.
pub fn sets(map: &HdMap, rig: &Rig, n: usize) -> (SimFrameSource, Vec<FrameSet>) {
    let mut src = SimFrameSource::new(
        map,
        rig,
        SimFrameOptions {
            seed: 3,
            path: SimPath::Random { frames: n },
            perturbation: Perturbation::PAPER,
            period_ns: 100_000_000,
        },
    )
    .unwrap();
    let mut out = Vec::new();
    for _ in 0..n {
        let mut s = FrameSet::new(src.streams()).unwrap();
        assert!(src.next_set(&mut s).unwrap());
        out.push(s);
    }
    (src, out)
}

pub fn localizer(
    b: &Bundle,
    rig: &Rig,
    map: &HdMap,
    src: &SimFrameSource,
    threads: usize,
) -> Localizer {
    Localizer::new(
        b,
        rig,
        map,
        src.streams(),
        LocalizerOptions {
            threads,
            ..LocalizerOptions::default()
        },
    )
    .unwrap()
}
