//! The shard schema: every tensor of a shard with its dtype and shape, written once here.
//!
//! The writer ([`super::shard::shard_bytes`]) builds each shard from this table, and
//! `index.json` carries it as `tensors`, which the Python reader (`model/bevloc_model/
//! shard_reader.py`) and checker (`model/scripts/check_shard.py`) read instead of keeping
//! their own copy. A change here changes the datasets that are written and the checks that
//! read them together.

use serde::{Deserialize, Serialize};

use super::images::ImageCodec;
use super::layout::{
    LM_ELEMENT_COLS, LM_RUN_COLS, MAP_ATTRS, MAP_ELEMENTS, MAP_VECTORS, SampleLayout,
};

/// One axis of a shard tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Dim {
    /// A fixed length.
    Fixed(usize),
    /// `"samples"` (the shard's sample count) or `"ragged"` (the sum over the shard's samples
    /// of a per-sample length, addressed through an offsets tensor).
    Symbol(Symbol),
}

/// The axes whose length depends on the shard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Symbol {
    Samples,
    Ragged,
}

/// A shard tensor's element type, spelled as safetensors spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Dtype {
    U8,
    I64,
    F32,
    F64,
}

impl Dtype {
    /// The safetensors dtype.
    pub fn safetensors(self) -> safetensors::Dtype {
        match self {
            Dtype::U8 => safetensors::Dtype::U8,
            Dtype::I64 => safetensors::Dtype::I64,
            Dtype::F32 => safetensors::Dtype::F32,
            Dtype::F64 => safetensors::Dtype::F64,
        }
    }
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TensorSpec {
    pub name: String,
    pub dtype: Dtype,
    pub shape: Vec<Dim>,
    /// Whether it is one of the K stored reference perturbations' tensors (present only when
    /// K >= 1; axis 1 is the perturbation).
    pub stored: bool,
}

/// Every tensor of a shard of this layout and image codec, in a fixed order.
pub fn shard_tensors(layout: &SampleLayout, codec: ImageCodec) -> Vec<TensorSpec> {
    use Dim::Fixed as F;
    const N: Dim = Dim::Symbol(Symbol::Samples);
    const R: Dim = Dim::Symbol(Symbol::Ragged);
    let (c, k) = (layout.n_cams, layout.perturbations);
    let row = |name: &str, dtype, shape: Vec<Dim>| TensorSpec {
        name: name.to_string(),
        dtype,
        shape,
        stored: false,
    };
    let mut t = vec![
        row(codec.tensor_name(), Dtype::U8, vec![R]),
        row("image_offsets", Dtype::I64, vec![N, F(c), F(2)]),
        row("lm_elements", Dtype::I64, vec![R, F(LM_ELEMENT_COLS)]),
        row("lm_runs", Dtype::I64, vec![R, F(LM_RUN_COLS)]),
        row("lm_points", Dtype::F32, vec![R, F(2)]),
        row("lm_offsets", Dtype::I64, vec![N, F(3)]),
        row("true_pose", Dtype::F64, vec![N, F(3)]),
        row("has_cue_true", Dtype::U8, vec![N]),
        row(
            "bev_truth",
            Dtype::U8,
            vec![N, F(layout.bev_h), F(layout.bev_w)],
        ),
        row("vehicle_from_camera", Dtype::F64, vec![N, F(c), F(7)]),
        row("intrinsics", Dtype::F64, vec![N, F(c), F(4)]),
        row("sample_index", Dtype::I64, vec![N]),
        row("lanelet_id", Dtype::I64, vec![N]),
    ];
    if k > 0 {
        let stored = |name: &str, dtype, per_pair: &[usize]| TensorSpec {
            name: name.to_string(),
            dtype,
            shape: [N, F(k)]
                .into_iter()
                .chain(per_pair.iter().map(|&d| F(d)))
                .collect(),
            stored: true,
        };
        t.extend([
            stored("map", Dtype::F32, &[MAP_ELEMENTS, MAP_VECTORS, MAP_ATTRS]),
            stored("element_mask", Dtype::F32, &[MAP_ELEMENTS]),
            stored("vector_mask", Dtype::F32, &[MAP_ELEMENTS, MAP_VECTORS]),
            stored("target", Dtype::F32, &[3]),
            stored("init_pose", Dtype::F64, &[3]),
            stored("has_cue", Dtype::U8, &[]),
        ]);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_serializes_with_symbols_and_numbers() {
        let l = SampleLayout {
            n_cams: 6,
            image_h: 128,
            image_w: 320,
            perturbations: 2,
            bev_h: 60,
            bev_w: 60,
        };
        let t = shard_tensors(&l, ImageCodec::DEFAULT);
        let v = serde_json::to_value(&t).unwrap();
        let map = v
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["name"] == "map")
            .unwrap();
        assert_eq!(map["dtype"], "F32");
        assert_eq!(map["shape"], serde_json::json!(["samples", 2, 32, 128, 8]));
        assert_eq!(map["stored"], true);
        assert_eq!(v[0]["name"], "images_jpeg");
        assert_eq!(v[0]["shape"], serde_json::json!(["ragged"]));
        let back: Vec<TensorSpec> = serde_json::from_value(v).unwrap();
        assert_eq!(back, t);
        // Without stored perturbations the reference tensors are not in the table.
        let l0 = SampleLayout {
            perturbations: 0,
            ..l
        };
        assert!(
            shard_tensors(&l0, ImageCodec::Png)
                .iter()
                .all(|r| !r.stored)
        );
    }
}
