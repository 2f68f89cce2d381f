//! Lanelet2 HD maps for bevloc, on a host.
//!
//! The chain is: [`osm`] parses a Lanelet2 `.osm` file, [`projection`] takes lat/lon to a local
//! metric frame, and [`build`] turns the ways into the typed [`MapElement`]s of an [`HdMap`].
//! [`dash_fill`] gives the simulator's training-world variant of a map (unmapped dashes mapped
//! at the phase they are painted at); [`stats`] counts what a map holds.
//!
//! What the ECU needs of a map lives in `bevloc-map-core` (`no_std` + `alloc`), re-exported
//! here under the same module names: [`compiled`] packs the map with a spatial index and
//! [`blob`] stores it as a checked file; [`query`] returns the elements around a pose in the
//! vehicle frame with fixed capacity; [`encode`] writes them into the model's fixed tensor.
//!
//! Frames: the map frame is local metric, x east, y north, z up (UTM axes, shifted to an
//! origin). The vehicle frame is ISO 8855 (x forward, y left, z up); yaw is counter-clockwise
//! from map x, in radians.

pub mod error;

// Loading: osm -> projection -> build -> stats.
pub mod build;
pub mod dash_fill;
pub mod osm;
pub mod projection;
pub mod stats;

// Runtime side: everything bevloc-map-core exports (its modules and their re-exports).
pub use bevloc_map_core::*;

pub use error::MapError;
// Re-exports of the loading side:
pub use build::{LoadOptions, build_map, load_map};
pub use dash_fill::{DashPattern, with_unmapped_dashes_mapped};
pub use projection::OriginOverride;
pub use stats::{MapStats, map_stats};
