//! One shard: samples stacked into safetensors tensors, and its sidecar.

use std::path::Path;

use safetensors::tensor::TensorView;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::error::DatasetError;
use super::images::ImageCodec;
use super::layout::SampleLayout;
use super::sample::Sample;
use super::schema::{Dim, Symbol, shard_tensors};

/// Version of the shard tensors' layout; bump on any change of names, shapes or meaning.
/// 2: compressed images, the ragged margin map `lm_*`, the K reference tensors optional.
pub const SHARD_FORMAT_VERSION: u32 = 2;

/// The one `__metadata__` key of a shard. safetensors writes its metadata map in hash order,
/// so a single key (holding a JSON string) is what keeps shard bytes deterministic.
pub const SHARD_METADATA_KEY: &str = "bevloc";

/// The file name of shard `k`.
pub fn shard_file_name(k: usize) -> String {
    format!("shard-{k:05}.safetensors")
}

/// The sidecar file name of shard `k`: its completion record.
pub fn sidecar_file_name(k: usize) -> String {
    format!("shard-{k:05}.json")
}

/// What is known about a finished shard, written beside it once it is complete. A shard whose
/// sidecar matches the plan and whose bytes hash to `sha256` is skipped on resume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardRecord {
    /// Shard position in the dataset.
    pub shard: usize,
    /// File name, relative to the dataset folder.
    pub file: String,
    /// Global index of the first sample.
    pub first_sample: u64,
    /// Samples in this shard.
    pub samples: usize,
    /// (sample, stored perturbation) pairs with a longitudinal cue in range.
    pub cue_pairs: usize,
    /// Samples with a longitudinal cue in the BEV range of the true pose.
    pub cue_samples: usize,
    /// Samples whose margin map query ran out of capacity (elements left out).
    pub margin_truncated: usize,
    /// Size of the shard file, bytes.
    pub bytes: u64,
    /// Lower-case hex SHA-256 of the shard file.
    pub sha256: String,
    /// Fingerprint of everything that fixes sample content (see `DatasetMeta::fingerprint`).
    pub fingerprint: String,
}

/// Hex SHA-256 of a byte slice.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// Serialises samples (in order) into one shard's safetensors bytes. The images go into one
/// blob, `codec.tensor_name()`, addressed by `image_offsets`; the margin maps into the ragged
/// `lm_*` tensors addressed by `lm_offsets`; the K reference tensors only when K >= 1.
pub fn shard_bytes(
    layout: &SampleLayout,
    codec: ImageCodec,
    shard: usize,
    samples: &[Sample],
    path: &Path,
) -> Result<Vec<u8>, DatasetError> {
    for s in samples {
        s.check(layout)?;
    }
    let n = samples.len();
    let c = layout.n_cams;

    let image_total: usize = samples.iter().flat_map(|s| &s.images).map(Vec::len).sum();
    let mut images = Vec::with_capacity(image_total);
    let mut image_offsets = Vec::with_capacity(n * c * 2);
    for s in samples {
        for img in &s.images {
            image_offsets.extend([images.len() as i64, img.len() as i64]);
            images.extend_from_slice(img);
        }
    }

    let (mut lm_elements, mut lm_runs, mut lm_points) = (Vec::new(), Vec::new(), Vec::new());
    let mut lm_offsets = Vec::with_capacity(n * 3);
    let (mut e_rows, mut r_rows, mut p_rows) = (0usize, 0usize, 0usize);
    for s in samples {
        let m = &s.margin_map;
        lm_offsets.extend([e_rows as i64, r_rows as i64, p_rows as i64]);
        lm_elements.extend(m.elements.iter().flatten().copied());
        lm_runs.extend(m.runs.iter().flatten().copied());
        lm_points.extend(m.points.iter().flatten().copied());
        e_rows += m.elements.len();
        r_rows += m.runs.len();
        p_rows += m.points.len();
    }

    let cat_u8 = |f: fn(&Sample) -> &[u8]| -> Vec<u8> {
        let mut v = Vec::new();
        samples.iter().for_each(|s| v.extend_from_slice(f(s)));
        v
    };
    let cat_f32 = |f: fn(&Sample) -> &[f32]| f32_bytes(samples.iter().flat_map(f).copied());
    let cat_f64 = |f: fn(&Sample) -> &[f64]| f64_bytes(samples.iter().flat_map(f).copied());

    let image_offsets = i64_bytes(image_offsets.into_iter());
    let lm_elements = i64_bytes(lm_elements.into_iter());
    let lm_runs = i64_bytes(lm_runs.into_iter());
    let lm_points = f32_bytes(lm_points.into_iter());
    let lm_offsets = i64_bytes(lm_offsets.into_iter());
    let true_pose = cat_f64(|s| &s.true_pose);
    let has_cue_true: Vec<u8> = samples.iter().map(|s| s.has_cue_true).collect();
    let bev_truth = cat_u8(|s| &s.bev_truth);
    let vfc = cat_f64(|s| &s.vehicle_from_camera);
    let intrinsics = cat_f64(|s| &s.intrinsics);
    let sample_index = i64_bytes(samples.iter().map(|s| s.index as i64));
    let lanelet_id = i64_bytes(samples.iter().map(|s| s.lanelet_id));
    let map = cat_f32(|s| &s.map);
    let element_mask = cat_f32(|s| &s.element_mask);
    let vector_mask = cat_f32(|s| &s.vector_mask);
    let target = cat_f32(|s| &s.target);
    let init_pose = cat_f64(|s| &s.init_pose);
    let has_cue = cat_u8(|s| &s.has_cue);

    // Each tensor's bytes and, for a ragged one, its row count; the names, dtypes and
    // shapes come from the schema (TensorView checks each buffer's length against them).
    let buffers: [(&str, &[u8], usize); 19] = [
        (codec.tensor_name(), &images, images.len()),
        ("image_offsets", &image_offsets, 0),
        ("lm_elements", &lm_elements, e_rows),
        ("lm_runs", &lm_runs, r_rows),
        ("lm_points", &lm_points, p_rows),
        ("lm_offsets", &lm_offsets, 0),
        ("true_pose", &true_pose, 0),
        ("has_cue_true", &has_cue_true, 0),
        ("bev_truth", &bev_truth, 0),
        ("vehicle_from_camera", &vfc, 0),
        ("intrinsics", &intrinsics, 0),
        ("sample_index", &sample_index, 0),
        ("lanelet_id", &lanelet_id, 0),
        ("map", &map, 0),
        ("element_mask", &element_mask, 0),
        ("vector_mask", &vector_mask, 0),
        ("target", &target, 0),
        ("init_pose", &init_pose, 0),
        ("has_cue", &has_cue, 0),
    ];
    let st_err = |e: safetensors::SafeTensorError| DatasetError::Safetensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let table = shard_tensors(layout, codec);
    let mut views = Vec::with_capacity(table.len());
    for spec in &table {
        let Some(&(_, data, rows)) = buffers.iter().find(|b| b.0 == spec.name) else {
            return Err(DatasetError::Safetensors {
                path: path.to_path_buf(),
                message: format!("the schema's tensor {} has no writer", spec.name),
            });
        };
        let shape: Vec<usize> = spec
            .shape
            .iter()
            .map(|d| match d {
                Dim::Fixed(v) => *v,
                Dim::Symbol(Symbol::Samples) => n,
                Dim::Symbol(Symbol::Ragged) => rows,
            })
            .collect();
        let view = TensorView::new(spec.dtype.safetensors(), shape, data).map_err(st_err)?;
        views.push((spec.name.as_str(), view));
    }
    let meta = serde_json::json!({
        "format": "bevloc-shard",
        "version": SHARD_FORMAT_VERSION,
        "shard": shard,
        "first_sample": samples.first().map(|s| s.index),
        "samples": n,
    });
    let metadata = [(SHARD_METADATA_KEY.to_string(), meta.to_string())]
        .into_iter()
        .collect();
    safetensors::tensor::serialize(views, Some(metadata)).map_err(st_err)
}

fn f32_bytes(values: impl Iterator<Item = f32>) -> Vec<u8> {
    values.flat_map(f32::to_le_bytes).collect()
}

fn f64_bytes(values: impl Iterator<Item = f64>) -> Vec<u8> {
    values.flat_map(f64::to_le_bytes).collect()
}

fn i64_bytes(values: impl Iterator<Item = i64>) -> Vec<u8> {
    values.flat_map(i64::to_le_bytes).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::sample::MarginMap;
    use safetensors::{Dtype, SafeTensors};

    fn layout(k: usize) -> SampleLayout {
        SampleLayout {
            n_cams: 2,
            image_h: 4,
            image_w: 5,
            perturbations: k,
            bev_h: 6,
            bev_w: 3,
        }
    }

    fn i64s(data: &[u8]) -> Vec<i64> {
        data.chunks(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    #[test]
    fn shard_round_trips_through_safetensors_with_stable_bytes() {
        let l = layout(3);
        let mut a = Sample::zeroed(&l, 10);
        a.images = vec![vec![1, 2, 3], vec![200; 5]];
        a.target = vec![1.5, -0.5, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, -2.0];
        a.true_pose = [100.25, -3.0, 1.0];
        a.margin_map = MarginMap {
            elements: vec![[7, 1, 1, 0, 0, 2]],
            runs: vec![[0, 2, 1, 0], [2, 1, 0, 0]],
            points: vec![[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]],
            truncated: false,
        };
        let mut b = Sample::zeroed(&l, 11);
        b.images = vec![vec![9], vec![8, 7]];
        b.margin_map = MarginMap {
            elements: vec![[8, 4, 0, 0, 0, 1], [9, 0, 2, 0, 1, 1]],
            runs: vec![[0, 1, 1, 1], [1, 3, 0, 0]],
            points: vec![[0.5, 0.5], [1.0, 1.0], [2.0, 1.0], [1.0, 1.0]],
            truncated: false,
        };
        let path = Path::new("x.safetensors");
        let codec = ImageCodec::DEFAULT;
        let bytes = shard_bytes(&l, codec, 4, &[a.clone(), b.clone()], path).unwrap();
        assert_eq!(bytes, shard_bytes(&l, codec, 4, &[a, b], path).unwrap());
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let blob = st.tensor("images_jpeg").unwrap();
        assert_eq!(blob.data(), &[1, 2, 3, 200, 200, 200, 200, 200, 9, 8, 7]);
        let offsets = st.tensor("image_offsets").unwrap();
        assert_eq!(offsets.shape(), &[2, 2, 2]);
        assert_eq!(i64s(offsets.data()), vec![0, 3, 3, 5, 8, 1, 9, 2]);
        let lm = st.tensor("lm_offsets").unwrap();
        assert_eq!(i64s(lm.data()), vec![0, 0, 0, 1, 2, 3]);
        assert_eq!(st.tensor("lm_elements").unwrap().shape(), &[3, 6]);
        assert_eq!(st.tensor("lm_runs").unwrap().shape(), &[4, 4]);
        let points = st.tensor("lm_points").unwrap();
        assert_eq!(points.shape(), &[7, 2]);
        assert_eq!(&points.data()[24..28], &0.5f32.to_le_bytes());
        let target = st.tensor("target").unwrap();
        assert_eq!(target.dtype(), Dtype::F32);
        assert_eq!(&target.data()[32..36], &(-2.0f32).to_le_bytes());
        let pose = st.tensor("true_pose").unwrap();
        assert_eq!(&pose.data()[0..8], &100.25f64.to_le_bytes());
        let idx = st.tensor("sample_index").unwrap();
        assert_eq!(&idx.data()[8..16], &11i64.to_le_bytes());
        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        let text = &meta.metadata().as_ref().unwrap()[SHARD_METADATA_KEY];
        assert!(text.contains("\"first_sample\":10"), "{text}");
    }

    #[test]
    fn without_stored_perturbations_the_reference_tensors_are_left_out() {
        let l = layout(0);
        let a = Sample::zeroed(&l, 0);
        let bytes = shard_bytes(&l, ImageCodec::Png, 0, &[a], Path::new("s")).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        assert!(st.tensor("map").is_err() && st.tensor("target").is_err());
        // The shard holds the schema's tensors and no others.
        let mut want: Vec<String> = shard_tensors(&l, ImageCodec::Png)
            .into_iter()
            .map(|t| t.name)
            .collect();
        let mut got: Vec<String> = st.names().into_iter().map(String::from).collect();
        want.sort();
        got.sort();
        assert_eq!(got, want);
        // An empty margin map and empty images are zero-row tensors, not missing ones.
        assert_eq!(st.tensor("lm_points").unwrap().shape(), &[0, 2]);
        assert_eq!(st.tensor("images_png").unwrap().shape(), &[0]);
    }

    #[test]
    fn misshapen_sample_is_refused_with_its_tensor_named() {
        let l = layout(3);
        let mut a = Sample::zeroed(&l, 3);
        a.has_cue.pop();
        let err = shard_bytes(&l, ImageCodec::DEFAULT, 0, &[a], Path::new("s")).unwrap_err();
        assert!(matches!(
            err,
            DatasetError::SampleShape {
                index: 3,
                tensor: "has_cue",
                ..
            }
        ));
        assert!(err.to_string().contains("has_cue"));
        let mut b = Sample::zeroed(&l, 4);
        b.margin_map.elements.push([1, 0, 1, 0, 0, 1]);
        let err = shard_bytes(&l, ImageCodec::DEFAULT, 0, &[b], Path::new("s")).unwrap_err();
        assert!(err.to_string().contains("sample 4"), "{err}");
    }
}
