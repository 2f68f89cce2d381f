//! `index.json`: what a dataset folder holds and how it was made.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::error::DatasetError;
use super::layout::SampleLayout;
use super::shard::{SHARD_FORMAT_VERSION, ShardRecord, sha256_hex};
use crate::trajectory::{Perturbation, Split};

/// Version of `index.json`'s layout.
pub const INDEX_FORMAT_VERSION: u32 = 1;

/// The file name of the index.
pub const INDEX_FILE: &str = "index.json";

/// An input file of the dataset, identified by content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputFile {
    /// Its name for reports (the map name, the rig name).
    pub name: String,
    /// The path as given on the command line.
    pub path: String,
    /// Lower-case hex SHA-256 of the file's bytes.
    pub sha256: String,
}

impl InputFile {
    /// Reads and hashes the file at `path`.
    pub fn from_path(name: &str, path: &Path) -> Result<InputFile, DatasetError> {
        let bytes = std::fs::read(path).map_err(|e| DatasetError::Read {
            path: path.to_path_buf(),
            source: e,
        })?;
        Ok(InputFile {
            name: name.to_string(),
            path: path.display().to_string(),
            sha256: sha256_hex(&bytes),
        })
    }
}

/// Everything that fixes the content of sample `i` besides `i` itself. Two runs with equal
/// metadata produce identical samples, so a shard written by one may be reused by the other.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetMeta {
    /// `CARGO_PKG_VERSION` of bevloc-sim.
    pub bevloc_version: String,
    /// Base seed; sample `i` uses ChaCha8 stream `i` of this seed.
    pub seed: u64,
    /// Which lanelets the true poses were drawn from.
    pub split: Split,
    /// The HD map.
    pub map: InputFile,
    /// The nominal rig file (each sample's jittered cameras are in the shard tensors).
    pub rig: InputFile,
    /// The model-input cameras of the nominal rig (after crop and resize), in rig order.
    pub cameras: serde_json::Value,
    /// The preprocessing from the native camera to the model input.
    pub preprocess: serde_json::Value,
    /// The BEV range of the map query and of `bev_truth`.
    pub bev_range: serde_json::Value,
    /// Class names of `bev_truth` values, by value.
    pub bev_truth_classes: Vec<String>,
    /// Side of a `bev_truth` cell, metres.
    pub bev_truth_cell_m: f64,
    /// The training perturbation's half-widths.
    pub perturbation: Perturbation,
    /// Half-width of the lateral offset of true poses from the centreline, metres.
    pub lateral_offset_m: f64,
    /// True if images were rendered at native resolution and run through the runtime's
    /// resizer; false for the direct render at the model-input camera.
    pub native: bool,
    /// Tensor sizes.
    pub layout: SampleLayout,
}

impl DatasetMeta {
    /// SHA-256 of the metadata's JSON with the input paths left out: equal fingerprints mean
    /// equal sample content (inputs are identified by their SHA-256, so running from another
    /// folder or through another path to the same files still resumes).
    pub fn fingerprint(&self) -> String {
        let mut content = self.clone();
        content.map.path.clear();
        content.rig.path.clear();
        // Serialising plain data (strings, numbers, maps with string keys) cannot fail.
        let json = serde_json::to_vec(&content).unwrap_or_default();
        sha256_hex(&json)
    }
}

/// One shard as listed in the index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardEntry {
    pub file: String,
    pub first_sample: u64,
    pub samples: usize,
    pub sha256: String,
}

impl From<&ShardRecord> for ShardEntry {
    fn from(r: &ShardRecord) -> Self {
        ShardEntry {
            file: r.file.clone(),
            first_sample: r.first_sample,
            samples: r.samples,
            sha256: r.sha256.clone(),
        }
    }
}

/// The whole `index.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetIndex {
    /// Always `"bevloc-dataset"`.
    pub format: String,
    pub format_version: u32,
    pub shard_format_version: u32,
    pub meta: DatasetMeta,
    /// `meta.fingerprint()`.
    pub fingerprint: String,
    /// Samples (true poses) in the dataset.
    pub count: u64,
    /// Samples per shard (the last may hold fewer).
    pub shard_size: usize,
    pub shards: Vec<ShardEntry>,
    /// (sample, perturbation) pairs: `count * K`.
    pub pairs: u64,
    /// Pairs whose initial frame has a longitudinal cue in range.
    pub cue_pairs: u64,
    /// `cue_pairs / pairs`.
    pub cue_fraction: f64,
}

impl DatasetIndex {
    /// Builds the index from the shard records of a finished dataset.
    pub fn new(meta: DatasetMeta, count: u64, shard_size: usize, records: &[ShardRecord]) -> Self {
        let pairs = count * meta.layout.perturbations as u64;
        let cue_pairs: u64 = records.iter().map(|r| r.cue_pairs as u64).sum();
        let cue_fraction = if pairs > 0 {
            cue_pairs as f64 / pairs as f64
        } else {
            0.0
        };
        DatasetIndex {
            format: "bevloc-dataset".into(),
            format_version: INDEX_FORMAT_VERSION,
            shard_format_version: SHARD_FORMAT_VERSION,
            fingerprint: meta.fingerprint(),
            meta,
            count,
            shard_size,
            shards: records.iter().map(ShardEntry::from).collect(),
            pairs,
            cue_pairs,
            cue_fraction,
        }
    }
}
