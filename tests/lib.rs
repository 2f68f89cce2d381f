//! Shared helpers for the end-to-end tests.

use std::path::{Path, PathBuf};

use bevloc_map::{HdMap, LoadOptions};

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The bundled Karlsruhe map (FZI Lanelet2 example).
pub fn karlsruhe_path() -> PathBuf {
    repo_root().join("runtime/map/maps/karlsruhe_fzi/mapping_example.osm")
}

/// The bundled Tokyo map (TIER IV intersection).
pub fn tokyo_path() -> PathBuf {
    repo_root().join("runtime/map/maps/tokyo_tier4/lanelet2_map.osm")
}

/// Loads a map with the default options; panics with the loader's message (tests only).
pub fn load(path: &Path) -> HdMap {
    bevloc_map::load_map(path, &LoadOptions::default()).unwrap_or_else(|e| panic!("{e}"))
}
