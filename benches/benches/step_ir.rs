//! The latency gate: instructions of one steady-state step (f32 bundle, one thread, six
//! 1600x900 frames to pose) under callgrind, through iai-callgrind. Instruction counts do
//! not depend on the machine's load, so CI can compare them with a committed baseline
//! (`benches/ir_gate.py`, `benches/step_ir_baseline.json`) where wall time could not.
//!
//! One thread: with the lane worker, the count would include however long the main thread
//! waits for it, which depends on scheduling. The setup (map, rig, simulated frames, model
//! load) and one warm-up step are outside the counted function.
//!
//! `cargo bench -p bevloc-benches --bench step_ir` (needs valgrind and
//! `cargo install --locked iai-callgrind-runner --version 0.16.1`).

use std::hint::black_box;

use bevloc_benches::{Inputs, bundle_dir, inputs};
use bevloc_infer::Bundle;
use bevloc_runtime::{Localizer, LocalizerOptions, PoseEstimate};
use iai_callgrind::{library_benchmark, library_benchmark_group, main};

/// A warmed-up localizer and its inputs.
struct Warm {
    loc: Localizer,
    inputs: Inputs,
}

fn warm(variant: &str) -> Warm {
    let inputs = inputs();
    let bundle = Bundle::open(&bundle_dir(variant)).expect("the shipped bundle opens");
    let opts = LocalizerOptions {
        threads: 1,
        ..LocalizerOptions::default()
    };
    let mut loc = Localizer::new(&bundle, &inputs.rig, &inputs.map, &inputs.streams, opts)
        .expect("the localizer starts");
    // Warm-up: first-run allocations and lazy initialisation are not the steady state.
    loc.step(&inputs.set, inputs.initial)
        .expect("a warm-up step");
    Warm { loc, inputs }
}

// Returns the state so that dropping it (freeing the localizer) is not counted. (A comment,
// not a doc comment: the macro takes no other attribute.)
#[library_benchmark]
#[bench::f32_1t(args = ("f32"), setup = warm)]
fn step(mut w: Warm) -> (Warm, PoseEstimate) {
    let est = black_box(w.loc.step(&w.inputs.set, w.inputs.initial).expect("a step"));
    (w, est)
}

library_benchmark_group!(name = gate; benchmarks = step);
main!(library_benchmark_groups = gate);
