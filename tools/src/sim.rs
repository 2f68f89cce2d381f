//! The simulator where the host tools need it: the simulated world of a map file, and the
//! simulated camera source that `run` gets for `source.kind = "sim"`.

use std::path::Path;

use bevloc_board::inputs::load_map;
use bevloc_board::run_loop::SimSource;
use bevloc_calib::Rig;
use bevloc_capture::FrameSource;
use bevloc_map::HdMap;
use bevloc_sim::{Perturbation, SimFrameOptions, SimFrameSource, SimPath};

/// The simulated world of a map file ([`bevloc_sim::sim_world`]: its unmapped dashes mapped at
/// the phase they are painted at). `demo`, `eval`, `render` and a simulated `run` render it and
/// give it to the localizer, so the map the network gets holds the dashes the cameras see.
pub fn load_sim_world(path: &Path) -> anyhow::Result<HdMap> {
    Ok(bevloc_sim::sim_world(&load_map(path)?))
}

/// The period of a simulated source's stamps: its rate, or 10 Hz for an unpaced one.
pub fn period_ns(rate_hz: f64) -> u64 {
    if rate_hz > 0.0 {
        (1e9 / rate_hz) as u64
    } else {
        100_000_000
    }
}

/// The simulated source of a profile: a route of frames 1 m apart with the paper's
/// initial-pose perturbation.
pub struct Simulator;

impl SimSource for Simulator {
    fn world(&self, map: HdMap) -> HdMap {
        bevloc_sim::sim_world(&map)
    }

    fn open(
        &self,
        map: &HdMap,
        rig: &Rig,
        frames: usize,
        seed: u64,
        rate_hz: f64,
    ) -> anyhow::Result<Box<dyn FrameSource>> {
        Ok(Box::new(route(map, rig, frames, seed, rate_hz)?))
    }
}

/// The route a simulated profile drives (shared by `run` and `record`, so a recording replays
/// exactly what `run` would have rendered).
pub fn route(
    map: &HdMap,
    rig: &Rig,
    frames: usize,
    seed: u64,
    rate_hz: f64,
) -> anyhow::Result<SimFrameSource> {
    Ok(SimFrameSource::new(
        map,
        rig,
        SimFrameOptions {
            seed,
            path: SimPath::Route {
                frames,
                spacing_m: 1.0,
            },
            perturbation: Perturbation::PAPER,
            period_ns: period_ns(rate_hz),
        },
    )?)
}
