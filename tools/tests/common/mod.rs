//! Helpers shared by the tests that drive the real `bevloc-host` binary.
//!
//! These tests live in the tools crate because Cargo builds a package's binaries before its
//! integration tests and hands their path in `CARGO_BIN_EXE_<name>`; a test in another crate
//! could only guess the path in the target folder and might run a stale binary.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The bundled Karlsruhe map.
pub fn karlsruhe() -> PathBuf {
    repo().join("runtime/map/maps/karlsruhe_fzi/mapping_example.osm")
}

/// The bundled Tokyo map.
pub fn tokyo() -> PathBuf {
    repo().join("runtime/map/maps/tokyo_tier4/lanelet2_map.osm")
}

/// Runs `bevloc-host` with these arguments (logging at warn, so stderr holds only what matters).
pub fn host(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bevloc-host"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the bevloc-host binary runs")
}

/// Stdout and stderr as text.
pub fn text(out: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A path argument as &str (test paths are UTF-8).
pub fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 test path")
}
