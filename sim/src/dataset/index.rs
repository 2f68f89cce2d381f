//! `index.json`: what a dataset folder holds and how it was made.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::error::DatasetError;
use super::images::ImageCodec;
use super::layout::SampleLayout;
use super::schema::{TensorSpec, shard_tensors};
use super::shard::{SHARD_FORMAT_VERSION, ShardRecord, sha256_hex};
use crate::trajectory::{Perturbation, Split};

/// Version of `index.json`'s layout. 2: image codec, margin range, mirror check, run figures.
/// 3: `tensors`, the shard schema, which readers take instead of their own copy.
pub const INDEX_FORMAT_VERSION: u32 = 3;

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
    /// The training perturbation's half-widths: the bounds a loader draws fresh deviations in,
    /// and those of the K stored ones.
    pub perturbation: Perturbation,
    /// The box (true vehicle frame) of the stored margin map `lm_*`: it holds the BEV box of
    /// every initial frame within `perturbation`, so a crop in any such frame is complete.
    pub margin_range: serde_json::Value,
    /// Codes of `lm_elements` columns 1..3, by value.
    pub lm_classes: Vec<String>,
    pub lm_shapes: Vec<String>,
    pub lm_dashes: Vec<String>,
    /// How the camera images are compressed.
    pub images: ImageCodec,
    /// Whether the nominal rig allows mirror augmentation, and with which camera pairs.
    pub mirror: MirrorCheck,
    /// Half-width of the lateral offset of true poses from the centreline, metres.
    pub lateral_offset_m: f64,
    /// True if images were rendered at native resolution and run through the runtime's
    /// resizer; false for the direct render at the model-input camera.
    pub native: bool,
    /// Tensor sizes.
    pub layout: SampleLayout,
    /// The places of a multi-place dataset (towns, several maps); absent for one map, whose
    /// file is `map`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub places: Option<super::places::PlacesMeta>,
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

/// Whether a left-right mirrored sample is a sample of the same rig: every camera has a
/// partner (itself for a camera on the centre line) whose extrinsics are its mirror image in
/// the vehicle's x-z plane and whose intrinsics are those of the flipped image (same focal
/// lengths and cy, cx at `W - 1 - cx`), within the tolerances below.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MirrorCheck {
    pub allowed: bool,
    /// Camera name pairs swapped by the mirror (a centre camera pairs with itself), rig order.
    pub pairs: Vec<[String; 2]>,
    /// Why it is not allowed (empty when it is).
    pub reason: String,
    /// Tolerances of the check: pixels, metres, radians.
    pub tol_px: f64,
    pub tol_m: f64,
    pub tol_rad: f64,
}

/// One shard as listed in the index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardEntry {
    pub file: String,
    pub first_sample: u64,
    pub samples: usize,
    /// File size, bytes: a reader names a truncated shard before parsing it.
    pub bytes: u64,
    pub sha256: String,
}

impl From<&ShardRecord> for ShardEntry {
    fn from(r: &ShardRecord) -> Self {
        ShardEntry {
            file: r.file.clone(),
            first_sample: r.first_sample,
            samples: r.samples,
            bytes: r.bytes,
            sha256: r.sha256.clone(),
        }
    }
}

/// Per-sample CPU seconds by stage (each sample's stages timed on its worker thread).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageSeconds {
    pub render: f64,
    pub images: f64,
    pub bev_truth: f64,
    pub margin_map: f64,
    pub perturbations: f64,
}

/// How fast this folder's last run made its samples. Not content: left out of comparisons of
/// datasets, and of the fingerprint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunFigures {
    /// Worker threads.
    pub threads: usize,
    /// Samples made in this run (those of the shards written, not kept).
    pub samples_made: u64,
    /// Wall time of the run, seconds.
    pub wall_s: f64,
    /// `samples_made / wall_s`, or 0 when nothing was made.
    pub samples_per_s: f64,
    /// Process CPU time of the run (user + system, all threads), seconds; `None` where the
    /// platform does not say (read from `/proc/self/stat`).
    pub cpu_s: Option<f64>,
    /// `cpu_s / samples_made`.
    pub cpu_s_per_sample: Option<f64>,
    /// Mean per-sample seconds by stage, on the worker threads.
    pub stage_s_per_sample: StageSeconds,
    /// Mean shard bytes per sample over the whole dataset.
    pub bytes_per_sample: f64,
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
    /// Every tensor of every shard: name, dtype, shape (`"samples"`, `"ragged"` or a
    /// length per axis), and whether it is a stored perturbation's; see `schema.rs`.
    pub tensors: Vec<TensorSpec>,
    /// (sample, stored perturbation) pairs: `count * K`.
    pub pairs: u64,
    /// Stored pairs whose initial frame has a longitudinal cue in range.
    pub cue_pairs: u64,
    /// `cue_pairs / pairs` (0 without stored pairs).
    pub cue_fraction: f64,
    /// Samples with a longitudinal cue in the BEV range of the true pose.
    pub cue_samples: u64,
    /// `cue_samples / count`.
    pub cue_fraction_true: f64,
    /// Samples whose margin map lost elements to the query's capacity.
    pub margin_truncated: u64,
    /// Total shard bytes.
    pub bytes: u64,
    /// The figures of the run that wrote this index.
    pub run: RunFigures,
}

impl DatasetIndex {
    /// Builds the index from the shard records of a finished dataset.
    pub fn new(
        meta: DatasetMeta,
        count: u64,
        shard_size: usize,
        records: &[ShardRecord],
        run: RunFigures,
    ) -> Self {
        let pairs = count * meta.layout.perturbations as u64;
        let tensors = shard_tensors(&meta.layout, meta.images);
        let cue_pairs: u64 = records.iter().map(|r| r.cue_pairs as u64).sum();
        let cue_samples: u64 = records.iter().map(|r| r.cue_samples as u64).sum();
        let ratio = |a: u64, b: u64| if b > 0 { a as f64 / b as f64 } else { 0.0 };
        DatasetIndex {
            format: "bevloc-dataset".into(),
            format_version: INDEX_FORMAT_VERSION,
            shard_format_version: SHARD_FORMAT_VERSION,
            fingerprint: meta.fingerprint(),
            meta,
            count,
            shard_size,
            shards: records.iter().map(ShardEntry::from).collect(),
            tensors,
            pairs,
            cue_pairs,
            cue_fraction: ratio(cue_pairs, pairs),
            cue_samples,
            cue_fraction_true: ratio(cue_samples, count),
            margin_truncated: records.iter().map(|r| r.margin_truncated as u64).sum(),
            bytes: records.iter().map(|r| r.bytes).sum(),
            run,
        }
    }
}
