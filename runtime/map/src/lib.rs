//! Lanelet2 HD maps for bevloc.
//!
//! The chain is: [`osm`] parses a Lanelet2 `.osm` file, [`projection`] takes lat/lon to a local
//! metric frame, and [`build`] turns the ways into the typed [`MapElement`]s of an [`HdMap`].
//! [`dash_fill`] gives the simulator's training-world variant of a map (unmapped dashes mapped
//! at the phase they are painted at). [`compiled`] packs the map with a spatial index;
//! [`query`] returns the elements around a pose in the vehicle frame with fixed capacity;
//! [`encode`] writes them into the model's fixed tensor.
//!
//! Frames: the map frame is local metric, x east, y north, z up (UTM axes, shifted to an
//! origin). The vehicle frame is ISO 8855 (x forward, y left, z up); yaw is counter-clockwise
//! from map x, in radians.

pub mod element;
pub mod error;

// Loading: osm -> projection -> build -> stats.
pub mod build;
pub mod dash_fill;
pub mod osm;
pub mod projection;
pub mod stats;

// Runtime side: compiled map, query, encoding.
pub mod blob;
pub mod compiled;
pub mod encode;
pub mod query;

pub use element::{
    BoundaryKind, DashPhase, ElementClass, HdMap, Lanelet, LaneletKind, MapElement, MapOrigin,
    Shape,
};
pub use error::MapError;
// Re-exports of the loading side:
pub use build::{LoadOptions, build_map, load_map};
pub use dash_fill::{DashPattern, with_unmapped_dashes_mapped};
pub use projection::OriginOverride;
pub use stats::{MapStats, map_stats};

// Re-exports of the runtime side:
pub use blob::{BLOB_EXTENSION, BLOB_FORMAT_VERSION, BlobError};
pub use compiled::{CompileError, CompiledElement, CompiledMap, Extent};
pub use encode::{ATTRS, EncodeStats, MAX_ELEMENTS, MAX_VECTORS, MapTensor, MapTensorFlat, encode};
pub use query::{
    BevRange, LocalElement, LocalMap, LocalRun, MARGIN_PAD_M, MAX_QUERY_ELEMENTS, MAX_QUERY_POINTS,
    MAX_QUERY_RUNS, QueryError, QueryStats, RaggedError, RaggedLocalMap, RunSpec, margin_range,
};
