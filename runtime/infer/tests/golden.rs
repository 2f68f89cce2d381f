//! tract against onnxruntime on the golden vectors that `model/` exported with each bundle:
//! the same images and head inputs must give the same features and pose offset.

use std::path::{Path, PathBuf};

use bevloc_infer::{Bundle, Golden, HeadRunner, HeadTables, TValue, TrunkRunner, Worker};
use prost::Message;
use tract_onnx::pb;

fn bundle_dir(variant: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../model/artifacts/edge")
        .join(variant)
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The largest quantization step of the tensors an int8 graph dequantizes (its
/// DequantizeLinear scales): one LSB of its coarsest int8 activation.
fn largest_dequantize_scale(graph_file: &Path) -> f32 {
    dequantize_scales(graph_file)
        .into_iter()
        .fold(0.0, f32::max)
}

/// The quantization step of an int8 graph's output: the scale of its last DequantizeLinear
/// (ONNX nodes are in topological order; the trunk's is its output convolution's), 0 if none.
fn output_dequantize_scale(graph_file: &Path) -> f32 {
    dequantize_scales(graph_file).last().copied().unwrap_or(0.0)
}

/// The scalar scales of a graph's DequantizeLinear nodes, in node order.
fn dequantize_scales(graph_file: &Path) -> Vec<f32> {
    let bytes = std::fs::read(graph_file).unwrap();
    let model = pb::ModelProto::decode(bytes.as_slice()).unwrap();
    let g = model.graph.unwrap();
    let scalar = |name: &str| -> Option<f32> {
        let t = g.initializer.iter().find(|t| t.name == name)?;
        t.float_data
            .first()
            .copied()
            .or_else(|| Some(f32::from_le_bytes(t.raw_data.get(..4)?.try_into().ok()?)))
    };
    g.node
        .iter()
        .filter(|n| n.op_type == "DequantizeLinear")
        .filter_map(|n| scalar(n.input.get(1)?))
        .collect()
}

/// Runs one bundle on its golden sample; returns (max feature diff, max BEV diff, max delta
/// diff, delta).
fn replay(variant: &str, threads: usize) -> (f32, f32, f32, [f32; 3]) {
    replay_bundle(&Bundle::open(&bundle_dir(variant)).unwrap(), threads).0
}

/// [`replay`] on an opened bundle; also returns the head's sigma.
fn replay_bundle(bundle: &Bundle, threads: usize) -> ((f32, f32, f32, [f32; 3]), Option<[f32; 3]>) {
    let bundle = bundle.clone();
    let golden = Golden::open(&bundle).unwrap();
    let n = bundle.manifest.n_cams;
    let mut trunk = TrunkRunner::new(&bundle).unwrap();
    let mut feats: Vec<TValue> = Vec::new();
    let mut feat_diff = 0f32;
    for c in 0..n {
        trunk
            .image_mut()
            .unwrap()
            .copy_from_slice(golden.image(c, n));
        let f = trunk.run().unwrap();
        let got: Vec<f32> = f
            .to_plain_array_view::<f32>()
            .unwrap()
            .iter()
            .copied()
            .collect();
        feat_diff = feat_diff.max(max_abs_diff(&got, golden.feature(c, n)));
        feats.push(f);
    }
    let tables = HeadTables {
        index: &golden.warp_index,
        weight: &golden.warp_weight,
        coverage: &golden.coverage,
    };
    let mut head = HeadRunner::new(&bundle, &tables).unwrap();
    let worker = (threads > 1).then(|| Worker::start("golden-head").unwrap());
    {
        let m = head.map_inputs_mut().unwrap();
        m.map.copy_from_slice(&golden.map);
        m.element_mask.copy_from_slice(&golden.element_mask);
        m.vector_mask.copy_from_slice(&golden.vector_mask);
    }
    let delta = head.run(&feats, worker.as_ref()).unwrap();
    let bev_diff = max_abs_diff(head.bev().unwrap(), &golden.bev);
    (
        (
            feat_diff,
            bev_diff,
            max_abs_diff(&delta, &golden.delta),
            delta,
        ),
        head.sigma(),
    )
}

#[test]
fn f32_bundle_matches_onnxruntime_within_1e_4() {
    let (feat, bev, delta, _) = replay("f32", 1);
    assert!(feat <= 1e-4, "feature diff {feat}");
    assert!(
        bev <= 1e-4,
        "BEV diff {bev} (view graph + Rust view fusion)"
    );
    assert!(delta <= 1e-4, "delta diff {delta}");
}

/// int8: tract's and onnxruntime's integer kernels requantize with different rounding, so a
/// value on a rounding tie lands one LSB apart (the weights are 7-bit so that onnxruntime's
/// AVX2 kernels do not saturate: beyond ties the two agree). The trunk's features may differ by
/// one LSB of its output's quantization (the bundle of the 0.252 checkpoint: 0.0906 = one LSB
/// on its golden sample; the one before it agreed exactly), the BEV grid by one LSB of the view
/// graph's coarsest output where it has int8 ops (0.066 against an LSB of 0.111 on the
/// Linear-view bundle) and otherwise by the features' bound (an IPM view only stacks them).
/// Such differences in the head move the pose offset by 4e-4 on the current bundle (8e-5 and
/// 5.3e-3 on earlier ones; measured with this test). The delta bound is 1e-2: far below the
/// model's error (0.2 m), far above rounding. Before `model/bevloc_model/quantize.py` kept the
/// attention MatMuls in float, tract's fused quantized softmax made it 0.38.
#[test]
fn int8_bundle_matches_onnxruntime_within_rounding() {
    let (feat, bev, delta, _) = replay("int8-qop", 1);
    let dir = bundle_dir("int8-qop");
    let lsb = largest_dequantize_scale(&dir.join("view.onnx"));
    let feat_lsb = output_dequantize_scale(&dir.join("trunk.onnx"));
    let all = format!(
        "feature diff {feat} (trunk output LSB {feat_lsb}), BEV diff {bev} (view LSB {lsb}), delta diff {delta}"
    );
    // One LSB, with f32 slack for the dequantized values' own rounding.
    let feat_bound = feat_lsb * 1.0001 + 1e-4;
    assert!(feat <= feat_bound, "{all}");
    let bev_bound = if lsb > 0.0 { lsb } else { feat_bound };
    assert!(bev <= bev_bound, "{all}");
    assert!(delta <= 1e-2, "{all}");
}

#[test]
fn the_head_gives_the_same_bits_on_one_and_two_threads() {
    let (_, _, _, one) = replay("f32", 1);
    let (_, _, _, two) = replay("f32", 2);
    assert_eq!(one.map(f32::to_bits), two.map(f32::to_bits));
}

/// The shipped heads' correlation runs in Rust (bevloc_infer::correlation), and gives the
/// pose and sigma of tract's own decoder graph on the golden sample: the same products summed
/// in another order, so equal to f32 rounding (1e-6 m on an offset of metres).
fn rust_correlation_matches_the_decoder_graph(variant: &str) {
    let native = Bundle::open(&bundle_dir(variant)).unwrap();
    assert!(
        native.head.native.is_some(),
        "{variant}: the correlation was not found"
    );
    let mut graph = native.clone();
    graph.head.native = None;
    let ((_, _, _, d_native), s_native) = replay_bundle(&native, 2);
    let ((_, _, _, d_graph), s_graph) = replay_bundle(&graph, 2);
    let (s_native, s_graph) = (s_native.unwrap(), s_graph.unwrap());
    let (dd, ds) = (
        max_abs_diff(&d_native, &d_graph),
        max_abs_diff(&s_native, &s_graph),
    );
    eprintln!("{variant}: |delta diff| {dd:e}, |sigma diff| {ds:e}");
    assert!(dd <= 1e-5, "{variant}: {d_native:?} against {d_graph:?}");
    assert!(ds <= 1e-5, "{variant}: {s_native:?} against {s_graph:?}");
}

#[test]
fn the_rust_correlation_gives_the_f32_decoder_graphs_pose() {
    rust_correlation_matches_the_decoder_graph("f32");
}

/// "int8" in the name: the aarch64 check under qemu skips the int8 bundle's tests (its slow path).
#[test]
fn the_rust_correlation_gives_the_int8_decoder_graphs_pose() {
    rust_correlation_matches_the_decoder_graph("int8-qop");
}
