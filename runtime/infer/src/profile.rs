//! Time per tract operator, on the bundle's golden sample: where a graph spends its run.
//!
//! tract evaluates a plan node by node; `run_plan_with_eval` lets a hook wrap each node's
//! evaluation, and the hook here adds its wall time to the node's operator name. The numbers
//! include the hook's own clock reads (two per node, tens of nanoseconds), so they suit
//! ranking the operators, not replacing the criterion bench's end-to-end figures.

use std::collections::BTreeMap;
use std::time::Instant;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::plan::eval;

use crate::bundle::Bundle;
use crate::engine::{HeadRunner, HeadTables, State, TrunkRunner};
use crate::error::InferError;
use crate::golden::Golden;

/// One operator kind's share of a graph's run.
#[derive(Debug, Clone, PartialEq)]
pub struct OpTime {
    /// tract's operator name after optimization (e.g. `Conv`, `EinSum`, `Gather`).
    pub op: String,
    /// Nodes of this operator in the plan.
    pub nodes: usize,
    /// Mean milliseconds per run, summed over those nodes.
    pub ms: f64,
}

/// A graph's profile: the mean run time and its operators, slowest first.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphProfile {
    pub graph: &'static str,
    /// Mean wall milliseconds per run, hooks included.
    pub run_ms: f64,
    pub ops: Vec<OpTime>,
}

/// What a profile's rows are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProfileBy {
    /// One row per operator kind, its nodes summed.
    #[default]
    Operator,
    /// One row per node (its ONNX name and operator).
    Node,
}

/// Accumulates node times by operator name (or node) over several runs.
#[derive(Default)]
struct OpClock {
    by: ProfileBy,
    by_op: BTreeMap<String, (f64, usize)>,
}

impl OpClock {
    fn new(by: ProfileBy) -> OpClock {
        OpClock {
            by,
            by_op: BTreeMap::new(),
        }
    }

    fn exec(&mut self, state: &mut State, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        state.run_plan_with_eval(inputs, |ctx, op_state, node, input| {
            let started = Instant::now();
            let out = eval(ctx, op_state, node, input);
            let key = match self.by {
                ProfileBy::Operator => node.op().name().to_string(),
                ProfileBy::Node => format!("{} ({})", node.name, node.op().name()),
            };
            let entry = self.by_op.entry(key).or_default();
            entry.0 += started.elapsed().as_secs_f64() * 1e3;
            entry.1 += 1;
            out
        })
    }

    fn finish(self, graph: &'static str, runs: usize, total_ms: f64) -> GraphProfile {
        let runs_f = runs.max(1) as f64;
        let mut ops: Vec<OpTime> = self
            .by_op
            .into_iter()
            .map(|(op, (ms, n))| OpTime {
                op,
                nodes: n / runs.max(1),
                ms: ms / runs_f,
            })
            .collect();
        ops.sort_by(|a, b| b.ms.total_cmp(&a.ms));
        GraphProfile {
            graph,
            run_ms: total_ms / runs_f,
            ops,
        }
    }
}

/// Profiles the trunk (camera 0 of the golden sample), the view graph, the view fusion (Rust,
/// one line), and the head's map branch, BEV branch and decoder (with its correlation in Rust
/// as one line where the bundle has it), over `runs` runs each after
/// `warmup` unprofiled runs. Everything runs on the calling thread, one graph after another
/// (the per-node clock is not shared between threads), so the head's figures add up to its
/// one-core time, not to its latency with the map branch on the second core.
pub fn profile_bundle(
    bundle: &Bundle,
    golden: &Golden,
    by: ProfileBy,
    warmup: usize,
    runs: usize,
) -> Result<Vec<GraphProfile>, InferError> {
    let n = bundle.manifest.n_cams;
    let mut trunk = TrunkRunner::new(bundle).map_err(|e| InferError::Run {
        graph: "trunk",
        reason: e.to_string(),
    })?;
    let mut features = Vec::with_capacity(n);
    for k in 0..n {
        trunk.image_mut()?.copy_from_slice(golden.image(k, n));
        features.push(trunk.run()?);
    }
    trunk.image_mut()?.copy_from_slice(golden.image(0, n));
    for _ in 0..warmup {
        trunk.run()?;
    }
    let mut clock = OpClock::new(by);
    let started = Instant::now();
    for _ in 0..runs {
        trunk.run_with(&mut |_, s, i| clock.exec(s, i))?;
    }
    let trunk_profile = clock.finish("trunk", runs, started.elapsed().as_secs_f64() * 1e3);

    let tables = HeadTables {
        index: &golden.warp_index,
        weight: &golden.warp_weight,
        coverage: &golden.coverage,
    };
    let mut head = HeadRunner::new(bundle, &tables)?;
    {
        let m = head.map_inputs_mut()?;
        copy_checked(m.map, &golden.map, "map")?;
        copy_checked(m.element_mask, &golden.element_mask, "element_mask")?;
        copy_checked(m.vector_mask, &golden.vector_mask, "vector_mask")?;
    }
    for _ in 0..warmup {
        head.run(&features, None)?;
    }
    const GRAPHS: [&str; 4] = ["view", "map", "bev", "decoder"];
    let mut clocks = GRAPHS.map(|_| OpClock::new(by));
    let mut ms = [0.0f64; 6];
    for _ in 0..runs {
        head.run_with(&features, &mut |graph, s, i| {
            let k = GRAPHS.iter().position(|g| *g == graph).unwrap_or(0);
            clocks[k].exec(s, i)
        })?;
        let st = head.stages();
        for (acc, v) in ms.iter_mut().zip([
            st.view_ms,
            st.map_ms,
            st.bev_ms,
            st.decoder_ms,
            st.fusion_ms,
            st.correlation_ms,
        ]) {
            *acc += v;
        }
    }
    let mut fusion = OpClock::new(by);
    fusion
        .by_op
        .insert("ViewFusion (Rust)".into(), (ms[4], runs));
    let [view, map, bev, mut decoder] = clocks;
    if ms[5] > 0.0 {
        // The decoder's correlation runs in Rust before tract's readout: not a tract node.
        decoder
            .by_op
            .insert("Correlation (Rust)".into(), (ms[5], runs));
    }
    Ok(vec![
        trunk_profile,
        view.finish("view", runs, ms[0]),
        fusion.finish("fusion", runs, ms[4]),
        map.finish("map branch", runs, ms[1]),
        bev.finish("bev branch", runs, ms[2]),
        decoder.finish("decoder", runs, ms[3]),
    ])
}

fn copy_checked(dst: &mut [f32], src: &[f32], input: &'static str) -> Result<(), InferError> {
    if dst.len() != src.len() {
        return Err(InferError::InputLength {
            input,
            expected: dst.len(),
            actual: src.len(),
        });
    }
    dst.copy_from_slice(src);
    Ok(())
}
