//! tract against onnxruntime on the golden vectors that `model/` exported with each bundle:
//! the same images and head inputs must give the same features and pose offset.

use std::path::{Path, PathBuf};

use bevloc_infer::{Bundle, HeadRunner, HeadTables, TValue, TrunkRunner};
use safetensors::SafeTensors;

fn bundle_dir(variant: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../model/artifacts/edge")
        .join(variant)
}

fn f32s(st: &SafeTensors<'_>, name: &str) -> Vec<f32> {
    let t = st.tensor(name).unwrap();
    t.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn i64s(st: &SafeTensors<'_>, name: &str) -> Vec<i64> {
    let t = st.tensor(name).unwrap();
    t.data()
        .chunks_exact(8)
        .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Runs one bundle on its golden sample; returns (max feature diff, max delta diff).
fn replay(variant: &str, threads: usize) -> (f32, f32, [f32; 3]) {
    let dir = bundle_dir(variant);
    let bundle = Bundle::open(&dir).unwrap();
    let bytes = std::fs::read(dir.join("golden.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let images = st.tensor("images").unwrap().data().to_vec();
    let feats_ort = f32s(&st, "features");
    let n = bundle.manifest.n_cams;
    let per_cam = images.len() / n;
    let mut trunk = TrunkRunner::new(&bundle).unwrap();
    let mut feats: Vec<TValue> = Vec::new();
    let mut feat_diff = 0f32;
    let feat_len = feats_ort.len() / n;
    for c in 0..n {
        trunk
            .image_mut()
            .unwrap()
            .copy_from_slice(&images[c * per_cam..(c + 1) * per_cam]);
        let f = trunk.run().unwrap();
        let got: Vec<f32> = f
            .to_plain_array_view::<f32>()
            .unwrap()
            .iter()
            .copied()
            .collect();
        feat_diff = feat_diff.max(max_abs_diff(
            &got,
            &feats_ort[c * feat_len..(c + 1) * feat_len],
        ));
        feats.push(f);
    }
    let (index, weight, coverage) = (
        i64s(&st, "warp_index"),
        f32s(&st, "warp_weight"),
        f32s(&st, "coverage"),
    );
    let tables = HeadTables {
        index: &index,
        weight: &weight,
        coverage: &coverage,
    };
    let mut head = HeadRunner::new(&bundle, &tables, threads).unwrap();
    {
        let m = head.map_inputs_mut().unwrap();
        m.map.copy_from_slice(&f32s(&st, "map"));
        m.element_mask.copy_from_slice(&f32s(&st, "element_mask"));
        m.vector_mask.copy_from_slice(&f32s(&st, "vector_mask"));
    }
    let delta = head.run(&feats).unwrap();
    let delta_ort = f32s(&st, "delta");
    (feat_diff, max_abs_diff(&delta, &delta_ort), delta)
}

#[test]
fn f32_bundle_matches_onnxruntime_within_1e_4() {
    let (feat, delta, _) = replay("f32", 1);
    assert!(feat <= 1e-4, "feature diff {feat}");
    assert!(delta <= 1e-4, "delta diff {delta}");
}

/// int8: the trunk's features agree within 1e-4, but tract's and onnxruntime's integer
/// kernels requantize with different rounding, and one-LSB differences in the head's int8
/// activations move the pose offset by 5.3e-3 (m, rad) on the golden sample (measured with
/// this test). The bound is 1e-2: far below the model's error (0.3 m), far above rounding.
/// Before `model/bevloc_model/quantize.py` kept the attention MatMuls in float, tract's fused
/// quantized softmax made this 0.38.
#[test]
fn int8_bundle_matches_onnxruntime_within_rounding() {
    let (feat, delta, _) = replay("int8-qop", 1);
    assert!(feat <= 1e-4, "feature diff {feat}");
    assert!(delta <= 1e-2, "delta diff {delta}");
}

#[test]
fn the_head_gives_the_same_bits_on_one_and_two_threads() {
    let (_, _, one) = replay("f32", 1);
    let (_, _, two) = replay("f32", 2);
    assert_eq!(one.map(f32::to_bits), two.map(f32::to_bits));
}
