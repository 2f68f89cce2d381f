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
        .fold(0.0, f32::max)
}

/// Runs one bundle on its golden sample; returns (max feature diff, max BEV diff, max delta
/// diff, delta).
fn replay(variant: &str, threads: usize) -> (f32, f32, f32, [f32; 3]) {
    let dir = bundle_dir(variant);
    let bundle = Bundle::open(&dir).unwrap();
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
        feat_diff,
        bev_diff,
        max_abs_diff(&delta, &golden.delta),
        delta,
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

/// int8: the trunk's features agree within 1e-4 (the IPM bundle: exactly, its weights being
/// 7-bit so that onnxruntime's AVX2 kernels do not saturate), but tract's and onnxruntime's integer
/// kernels requantize with different rounding: the BEV grid (the view graph's int8 outputs,
/// fused) may differ by one LSB of the view graph's coarsest output (0.066 against an LSB of
/// 0.111 on the matching bundle's golden sample), and such differences in the head move the
/// pose offset by 8e-5 there (5.3e-3 on the regression bundle before it; measured with this
/// test). The delta bound is 1e-2: far below the model's error (0.2 m), far above rounding.
/// Before `model/bevloc_model/quantize.py` kept the attention MatMuls in float, tract's fused
/// quantized softmax made it 0.38.
#[test]
fn int8_bundle_matches_onnxruntime_within_rounding() {
    let (feat, bev, delta, _) = replay("int8-qop", 1);
    let lsb = largest_dequantize_scale(&bundle_dir("int8-qop").join("view.onnx"));
    let all = format!("feature diff {feat}, BEV diff {bev} (view LSB {lsb}), delta diff {delta}");
    assert!(feat <= 1e-4, "{all}");
    // An IPM bundle's view graph only stacks the feature maps (no int8 op, no dequantize):
    // its fused BEV is held to the features' bound.
    let bev_bound = if lsb > 0.0 { lsb } else { 1e-4 };
    assert!(bev <= bev_bound, "{all}");
    assert!(delta <= 1e-2, "{all}");
}

#[test]
fn the_head_gives_the_same_bits_on_one_and_two_threads() {
    let (_, _, _, one) = replay("f32", 1);
    let (_, _, _, two) = replay("f32", 2);
    assert_eq!(one.map(f32::to_bits), two.map(f32::to_bits));
}
