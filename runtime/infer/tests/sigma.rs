//! A head with the second output `sigma` (the network's per-axis one-sigma of `delta`): the
//! decoder is cut to both outputs, the delta is unchanged and the sigma is reported; an
//! unusable sigma rejects the frame. The test writes a sigma whose values it knows: the
//! shipped f32 head with `sigma = |delta| + offset` as its sigma output (replacing the
//! network's own where the shipped head has one).

mod common;

use std::path::Path;

use bevloc_infer::{
    Bundle, Golden, HeadRunner, HeadTables, InferError, TValue, TrunkRunner, Worker,
};
use common::edited_bundle;
use tract_onnx::pb;

/// The shipped f32 head with `sigma = |delta| + offset` as its sigma output: values the test
/// knows (in place of the network's own where the shipped head has one).
fn sigma_bundle(offset: f32) -> tempfile::TempDir {
    edited_bundle(
        |graph| {
            graph.initializer.push(pb::TensorProto {
                name: "sigma_offset".into(),
                data_type: pb::tensor_proto::DataType::Float as i32,
                float_data: vec![offset],
                ..Default::default()
            });
            let node = |op: &str, inputs: &[&str], output: &str| pb::NodeProto {
                name: format!("test/{output}"),
                op_type: op.into(),
                input: inputs.iter().map(|s| s.to_string()).collect(),
                output: vec![output.into()],
                ..Default::default()
            };
            graph.node.push(node("Abs", &["delta"], "sigma_abs"));
            graph
                .node
                .push(node("Add", &["sigma_abs", "sigma_offset"], "sigma"));
            let mut out = graph.output[0].clone();
            assert_eq!(out.name, "delta");
            out.name = "sigma".into();
            graph.output.push(out);
        },
        true,
    )
}

/// The bundle's head on its golden sample: the run's result, its sigma and the golden delta.
fn run_golden(
    dir: &Path,
    threads: usize,
) -> (Result<[f32; 3], InferError>, Option<[f32; 3]>, [f32; 3]) {
    let bundle = Bundle::open(dir).unwrap();
    let golden = Golden::open(&bundle).unwrap();
    let n = bundle.manifest.n_cams;
    let mut trunk = TrunkRunner::new(&bundle).unwrap();
    let feats: Vec<TValue> = (0..n)
        .map(|c| {
            trunk
                .image_mut()
                .unwrap()
                .copy_from_slice(golden.image(c, n));
            trunk.run().unwrap()
        })
        .collect();
    let tables = HeadTables {
        index: &golden.warp_index,
        weight: &golden.warp_weight,
        coverage: &golden.coverage,
    };
    let mut head = HeadRunner::new(&bundle, &tables).unwrap();
    let worker = (threads > 1).then(|| Worker::start("sigma-head").unwrap());
    {
        let m = head.map_inputs_mut().unwrap();
        m.map.copy_from_slice(&golden.map);
        m.element_mask.copy_from_slice(&golden.element_mask);
        m.vector_mask.copy_from_slice(&golden.vector_mask);
    }
    let delta = head.run(&feats, worker.as_ref());
    (delta, head.sigma(), golden.delta)
}

#[test]
fn a_head_with_sigma_reports_it_beside_an_unchanged_delta() {
    let dir = sigma_bundle(0.5);
    assert!(Bundle::open(dir.path()).unwrap().head_has_sigma());
    for threads in [1, 2] {
        let (delta, sigma, golden) = run_golden(dir.path(), threads);
        let delta = delta.unwrap();
        for k in 0..3 {
            assert!(
                (delta[k] - golden[k]).abs() <= 1e-4,
                "{delta:?} vs {golden:?}"
            );
        }
        let sigma = sigma.expect("a head with sigma reports it");
        for k in 0..3 {
            assert!(
                (sigma[k] - (delta[k].abs() + 0.5)).abs() <= 1e-6,
                "threads {threads}: sigma {sigma:?} for delta {delta:?}"
            );
        }
    }
}

#[test]
fn a_negative_or_nan_sigma_rejects_the_frame() {
    for offset in [-10.0, f32::NAN] {
        let dir = sigma_bundle(offset);
        let (delta, sigma, _) = run_golden(dir.path(), 1);
        let err = delta.unwrap_err();
        assert!(
            matches!(err, InferError::BadSigma { .. }) && err.to_string().contains("sigma"),
            "offset {offset}: {err}"
        );
        assert_eq!(sigma, None, "a rejected frame leaves no sigma behind");
    }
}

#[test]
fn a_head_without_sigma_reports_none() {
    // An older bundle's head: delta only.
    let dir = edited_bundle(|_| {}, false);
    assert!(!Bundle::open(dir.path()).unwrap().head_has_sigma());
    let (delta, sigma, _) = run_golden(dir.path(), 1);
    delta.unwrap();
    assert_eq!(sigma, None);
}
