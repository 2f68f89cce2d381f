//! Training datasets: model-ready shards written from the synthetic world.
//!
//! A dataset folder holds `shard-NNNNN.safetensors` files (the tensors of up to `shard_size`
//! samples: compressed images, the map around the true pose with the perturbation's margin,
//! optionally K Rust-encoded reference perturbations), one `shard-NNNNN.json` sidecar per finished shard (its sample count, cue count and
//! SHA-256, the record that lets a resumed run skip it) and `index.json` ([`DatasetIndex`]).
//! The tensors are documented in `docs/formats/shard.md`.
//!
//! Sample `i` is made from its own RNG, [`sample_rng`]`(seed, i)`, so its content depends only
//! on the seed, `i` and the fixed configuration ([`DatasetMeta`]), never on threads, shard
//! size or which other samples are made.

mod error;
mod images;
mod index;
mod layout;
mod places;
mod sample;
mod schema;
mod shard;
mod source;
mod writer;

pub use error::DatasetError;
pub use images::{ImageCodec, decode_rgb};
pub use index::{
    DatasetIndex, DatasetMeta, INDEX_FILE, INDEX_FORMAT_VERSION, InputFile, MirrorCheck,
    RunFigures, ShardEntry, StageSeconds,
};
pub use layout::{
    BEV_TRUTH_CELL_M, LM_ELEMENT_COLS, LM_RUN_COLS, MAP_ATTRS, MAP_ELEMENTS, MAP_VECTORS,
    SampleLayout,
};
pub use places::{Place, PlacesMeta, PlacesSource};
pub use sample::{MarginMap, Sample, StageTimes};
pub use schema::{Dim, Dtype, Symbol, TensorSpec, shard_tensors};
pub use shard::{
    SHARD_FORMAT_VERSION, SHARD_METADATA_KEY, ShardRecord, sha256_hex, shard_bytes,
    shard_file_name, sidecar_file_name,
};
pub use source::{DatasetOptions, MAX_PERTURBATIONS, SimSource, mirror_check, model_camera};
pub use writer::{
    NoProgress, Progress, SampleSource, WritePlan, WriteReport, sample_rng, write_dataset,
};
