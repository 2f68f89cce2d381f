//! One shard: samples stacked into safetensors tensors, and its sidecar.

use std::path::Path;

use safetensors::Dtype;
use safetensors::tensor::TensorView;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::error::DatasetError;
use super::layout::{MAP_ATTRS, MAP_ELEMENTS, MAP_VECTORS, SampleLayout};
use super::sample::Sample;

/// Version of the shard tensors' layout; bump on any change of names, shapes or meaning.
pub const SHARD_FORMAT_VERSION: u32 = 1;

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
    /// (sample, perturbation) pairs with a longitudinal cue in range.
    pub cue_pairs: usize,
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

/// Serialises samples (in order) into one shard's safetensors bytes.
pub fn shard_bytes(
    layout: &SampleLayout,
    shard: usize,
    samples: &[Sample],
    path: &Path,
) -> Result<Vec<u8>, DatasetError> {
    for s in samples {
        s.check(layout)?;
    }
    let n = samples.len();
    let (c, k) = (layout.n_cams, layout.perturbations);
    let images: Vec<u8> = samples
        .iter()
        .flat_map(|s| s.images.iter().copied())
        .collect();
    let has_cue: Vec<u8> = samples
        .iter()
        .flat_map(|s| s.has_cue.iter().copied())
        .collect();
    let bev_truth: Vec<u8> = samples
        .iter()
        .flat_map(|s| s.bev_truth.iter().copied())
        .collect();
    let map = f32_bytes(samples.iter().flat_map(|s| s.map.iter().copied()));
    let element_mask = f32_bytes(samples.iter().flat_map(|s| s.element_mask.iter().copied()));
    let vector_mask = f32_bytes(samples.iter().flat_map(|s| s.vector_mask.iter().copied()));
    let target = f32_bytes(samples.iter().flat_map(|s| s.target.iter().copied()));
    let init_pose = f64_bytes(samples.iter().flat_map(|s| s.init_pose.iter().copied()));
    let true_pose = f64_bytes(samples.iter().flat_map(|s| s.true_pose.iter().copied()));
    let vfc = f64_bytes(
        samples
            .iter()
            .flat_map(|s| s.vehicle_from_camera.iter().copied()),
    );
    let intrinsics = f64_bytes(samples.iter().flat_map(|s| s.intrinsics.iter().copied()));
    let sample_index = i64_bytes(samples.iter().map(|s| s.index as i64));
    let lanelet_id = i64_bytes(samples.iter().map(|s| s.lanelet_id));

    let specs: [(&str, Dtype, Vec<usize>, &[u8]); 13] = [
        (
            "images",
            Dtype::U8,
            vec![n, c, layout.image_h, layout.image_w, 3],
            &images,
        ),
        (
            "map",
            Dtype::F32,
            vec![n, k, MAP_ELEMENTS, MAP_VECTORS, MAP_ATTRS],
            &map,
        ),
        (
            "element_mask",
            Dtype::F32,
            vec![n, k, MAP_ELEMENTS],
            &element_mask,
        ),
        (
            "vector_mask",
            Dtype::F32,
            vec![n, k, MAP_ELEMENTS, MAP_VECTORS],
            &vector_mask,
        ),
        ("target", Dtype::F32, vec![n, k, 3], &target),
        ("init_pose", Dtype::F64, vec![n, k, 3], &init_pose),
        ("true_pose", Dtype::F64, vec![n, 3], &true_pose),
        ("has_cue", Dtype::U8, vec![n, k], &has_cue),
        (
            "bev_truth",
            Dtype::U8,
            vec![n, layout.bev_h, layout.bev_w],
            &bev_truth,
        ),
        ("vehicle_from_camera", Dtype::F64, vec![n, c, 7], &vfc),
        ("intrinsics", Dtype::F64, vec![n, c, 4], &intrinsics),
        ("sample_index", Dtype::I64, vec![n], &sample_index),
        ("lanelet_id", Dtype::I64, vec![n], &lanelet_id),
    ];
    let st_err = |e: safetensors::SafeTensorError| DatasetError::Safetensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut views = Vec::with_capacity(specs.len());
    for (name, dtype, shape, data) in specs {
        views.push((name, TensorView::new(dtype, shape, data).map_err(st_err)?));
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
    use safetensors::SafeTensors;

    fn layout() -> SampleLayout {
        SampleLayout {
            n_cams: 2,
            image_h: 4,
            image_w: 5,
            perturbations: 3,
            bev_h: 6,
            bev_w: 3,
        }
    }

    #[test]
    fn shard_round_trips_through_safetensors_with_stable_bytes() {
        let l = layout();
        let mut a = Sample::zeroed(&l, 10);
        a.images[7] = 200;
        a.target = vec![1.5, -0.5, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, -2.0];
        a.true_pose = [100.25, -3.0, 1.0];
        let b = Sample::zeroed(&l, 11);
        let path = Path::new("x.safetensors");
        let bytes = shard_bytes(&l, 4, &[a.clone(), b.clone()], path).unwrap();
        assert_eq!(bytes, shard_bytes(&l, 4, &[a, b], path).unwrap());
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let images = st.tensor("images").unwrap();
        assert_eq!(images.shape(), &[2, 2, 4, 5, 3]);
        assert_eq!(images.data()[7], 200);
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
    fn misshapen_sample_is_refused_with_its_tensor_named() {
        let l = layout();
        let mut a = Sample::zeroed(&l, 3);
        a.has_cue.pop();
        let err = shard_bytes(&l, 0, &[a], Path::new("s")).unwrap_err();
        assert!(matches!(
            err,
            DatasetError::SampleShape {
                index: 3,
                tensor: "has_cue",
                ..
            }
        ));
        assert!(err.to_string().contains("has_cue"));
    }
}
