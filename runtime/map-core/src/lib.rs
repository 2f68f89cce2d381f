//! The HD map as the ECU holds it: `no_std` + `alloc`.
//!
//! [`element`] holds the typed contents of a map (what a loader produces: bevloc-map reads
//! Lanelet2 `.osm` on a host). [`compiled`] packs a map with a spatial index, and [`blob`]
//! writes and reads it as a checked file, so the car loads bytes rather than parsing XML.
//! [`query`] returns the elements around a pose in the vehicle frame with fixed capacity;
//! [`encode`] writes them into the model's fixed tensor.
//!
//! Frames: the map frame is local metric, x east, y north, z up (UTM axes, shifted to an
//! origin). The vehicle frame is ISO 8855 (x forward, y left, z up); yaw is counter-clockwise
//! from map x, in radians.
//!
//! Without the default `std` feature the crate builds for bare metal (CI checks
//! `thumbv7em-none-eabihf`): file I/O is left out and libm computes the float functions.

#![no_std]

extern crate alloc;
#[cfg(any(feature = "std", test))]
extern crate std;

pub mod blob;
pub mod compiled;
pub mod element;
pub mod encode;
mod math;
pub mod query;

pub use blob::{BLOB_EXTENSION, BLOB_FORMAT_VERSION, BlobError};
pub use compiled::{CompileError, CompiledElement, CompiledMap, Extent};
pub use element::{
    BoundaryKind, DashPhase, ElementClass, HdMap, Lanelet, LaneletKind, MapElement, MapOrigin,
    Shape,
};
pub use encode::{
    ATTRS, EncodeStats, MAX_ELEMENTS, MAX_VECTORS, MapTensor, MapTensorFlat, MapTensorMut, encode,
    encode_into,
};
pub use query::{
    BevRange, LocalElement, LocalMap, LocalRun, MARGIN_PAD_M, MAX_QUERY_ELEMENTS, MAX_QUERY_POINTS,
    MAX_QUERY_RUNS, QueryError, QueryStats, RaggedError, RaggedLocalMap, RunSpec, margin_range,
};
