//! Helpers shared by the bundle tests: the shipped f32 bundle and edited copies of it.
// Each test binary that includes this module uses some of its helpers, not all.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use prost::Message;
use sha2::{Digest, Sha256};
use tract_onnx::pb;

pub fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../model/artifacts/edge/f32")
}

/// A copy of the shipped f32 bundle whose head graph is edited by `edit` (its own sigma output,
/// if it has one, already removed from the outputs and renamed out of the way), with its
/// manifest updated to match (outputs, size, hash). `with_sigma`: the edited head outputs
/// `sigma`.
pub fn edited_bundle(
    edit: impl FnOnce(&mut pb::GraphProto),
    with_sigma: bool,
) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for f in ["trunk.onnx", "view.onnx", "golden.safetensors"] {
        std::fs::copy(shipped().join(f), dir.path().join(f)).unwrap();
    }
    let bytes = std::fs::read(shipped().join("head.onnx")).unwrap();
    let mut model = pb::ModelProto::decode(bytes.as_slice()).unwrap();
    let graph = model.graph.as_mut().unwrap();
    graph.output.retain(|o| o.name != "sigma");
    for n in graph.node.iter_mut() {
        for o in n.output.iter_mut().filter(|o| *o == "sigma") {
            *o = "sigma_network".into();
        }
    }
    edit(graph);
    let needed = tensors_the_outputs_need(graph);
    let head = model.encode_to_vec();
    std::fs::write(dir.path().join("head.onnx"), &head).unwrap();
    let text = std::fs::read_to_string(shipped().join("manifest.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let h = &mut v["files"]["head"];
    h["bytes"] = head.len().into();
    h["sha256"] = Sha256::digest(&head)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<String>()
        .into();
    let outputs = h["outputs"].as_array_mut().unwrap();
    outputs.retain(|o| o["name"] != "sigma");
    if with_sigma {
        outputs.push(serde_json::json!({"name": "sigma", "dtype": "float32", "shape": [1, 3]}));
    }
    // The split's cut tensors that only fed the removed sigma (the per-cue sigma scale is
    // computed on the map side) are gone from the edited graph: the split keeps the others.
    for key in ["bev_outputs", "map_outputs", "decoder_inputs"] {
        if let Some(names) = v["head_split"][key].as_array_mut() {
            names.retain(|n| n.as_str().is_some_and(|n| needed.contains(n)));
        }
    }
    std::fs::write(dir.path().join("manifest.json"), v.to_string()).unwrap();
    dir
}

/// Every tensor some graph output depends on (walking the nodes back from the outputs).
fn tensors_the_outputs_need(graph: &pb::GraphProto) -> std::collections::HashSet<String> {
    let mut needed: std::collections::HashSet<String> =
        graph.output.iter().map(|o| o.name.clone()).collect();
    // ONNX nodes are in topological order: one backward pass reaches every producer.
    for n in graph.node.iter().rev() {
        if n.output.iter().any(|o| needed.contains(o)) {
            needed.extend(n.input.iter().filter(|i| !i.is_empty()).cloned());
        }
    }
    needed
}
