//! Cutting a typed graph at named tensors into an independent sub-graph.
//!
//! The head graph holds two branches that meet only in its decoder: the map branch (from the
//! map inputs: the matching head's map splat and conv stack, or the regression head's map
//! encoder and query positions) and the BEV branch (from the fused BEV grid: the matching
//! head's conv stack and yaw rotations, or the regression head's reduction CNN and
//! transformer encoder). tract runs a graph
//! node by node on one thread, and its own pool does not speed up this head's small matrix
//! products, so the runtime cuts the graph where the manifest's `head_split` says and runs
//! the two branches on two cores. The cut is exact: the sub-graphs hold the same nodes with
//! the same weights, only their inputs and outputs change.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::bail;
use tract_onnx::tract_core::ops::array::TypedConcat;
use tract_onnx::tract_core::ops::change_axes::AxisOp;

/// `full` with `inputs` as its inputs and `outputs` as its outputs, everything else left to
/// tract's pruning. A name is either one of `full`'s inputs (kept as it is) or the label of
/// an inner tensor (ONNX tensor names survive typing as outlet labels): that tensor's
/// consumers are rewired to a new input of the same type, named `name`.
pub(crate) fn cut(full: &TypedModel, inputs: &[&str], outputs: &[&str]) -> TractResult<TypedModel> {
    let mut model = full.clone();
    let mut new_inputs = Vec::with_capacity(inputs.len());
    for &name in inputs {
        let existing = full
            .input_outlets()?
            .iter()
            .copied()
            .find(|o| full.node(o.node).name == name);
        if let Some(outlet) = existing {
            new_inputs.push(outlet);
            continue;
        }
        let inner = model
            .find_outlet_label(name)
            .ok_or_else(|| TractError::msg(format!("the graph has no tensor named {name:?}")))?;
        let fact = model.outlet_fact(inner)?.clone();
        let consumers = model.outlet_successors(inner).to_vec();
        let source = model.add_source(name, fact)?;
        for inlet in consumers {
            model.add_edge(source, inlet)?;
        }
        new_inputs.push(source);
    }
    model.set_input_outlets(&new_inputs)?;
    let outs = outputs
        .iter()
        .map(|&name| {
            model
                .find_outlet_label(name)
                .ok_or_else(|| TractError::msg(format!("the graph has no tensor named {name:?}")))
        })
        .collect::<TractResult<Vec<_>>>()?;
    model.select_output_outlets(&outs)?;
    Ok(model)
}

/// Camera `k`'s branch of the view graph for each camera: its feature map (input `feat_k`) to
/// its top view `[1, T, C]`, cell-major as the view fusion gathers it.
///
/// The exported view graph ends in `Transpose(Concat(view_0 .. view_{n-1}))`: per-camera
/// `[1, C, T]` maps joined along T, then turned cell-major. Each branch here stops at its
/// camera's input of the concatenation and turns it cell-major on its own, so the cameras can
/// run on different cores; the values are the same.
pub(crate) fn per_camera_views(
    full: &TypedModel,
    n_cams: usize,
    channels: usize,
) -> TractResult<Vec<TypedModel>> {
    let mut outlet = full.output_outlets()?[0];
    let concat = loop {
        let node = full.node(outlet.node);
        if node.op_as::<TypedConcat>().is_some() {
            break node;
        }
        if node.inputs.len() != 1 {
            bail!("the view graph's output is not a concatenation of the cameras' top views");
        }
        outlet = node.inputs[0];
    };
    let axis = concat.op_as::<TypedConcat>().map(|c| c.axis);
    if concat.inputs.len() != n_cams || axis != Some(2) {
        bail!(
            "the view graph joins {} maps along axis {axis:?}, expected {n_cams} along axis 2",
            concat.inputs.len()
        );
    }
    let mut views = Vec::with_capacity(n_cams);
    for (k, &top) in concat.inputs.iter().enumerate() {
        let shape = full
            .outlet_fact(top)?
            .shape
            .as_concrete()
            .map(|s| s.to_vec());
        if !matches!(shape.as_deref(), Some([1, c, _]) if *c == channels) {
            bail!("camera {k}'s top view is {shape:?}, expected [1, {channels}, T]");
        }
        let feat = crate::bundle::feature_input(k);
        let input = full
            .input_outlets()?
            .iter()
            .copied()
            .find(|o| full.node(o.node).name == feat)
            .ok_or_else(|| TractError::msg(format!("the view graph has no input {feat}")))?;
        let mut model = full.clone();
        model.set_input_outlets(&[input])?;
        let cell_major = model.wire_node(
            format!("topview_{k}.cell_major"),
            AxisOp::Move(1, 2),
            &[top],
        )?[0];
        model.select_output_outlets(&[cell_major])?;
        views.push(model);
    }
    Ok(views)
}
