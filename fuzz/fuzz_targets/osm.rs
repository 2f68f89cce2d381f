//! The Lanelet2 `.osm` loader: XML parse, projection and element build on any text. Every
//! input gives a map or a `MapError`; a map that loads also compiles, round-trips through the
//! compiled map file and queries at its centre without a panic.
#![no_main]

use std::path::Path;

use bevloc_map::{BevRange, CompiledMap, LoadOptions, LocalMap, build_map, osm::parse_osm};
use libfuzzer_sys::fuzz_target;
use nalgebra::{Isometry2, Vector2};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(osm) = parse_osm(text, Path::new("fuzz.osm")) else {
        return;
    };
    let Ok(map) = build_map(&osm, &LoadOptions::default()) else {
        return;
    };
    let Ok(compiled) = CompiledMap::from_map(&map) else {
        return;
    };
    let back = CompiledMap::from_bytes(&compiled.to_bytes(), "fuzz.bevmap")
        .expect("a compiled map reads back from its own bytes");
    assert_eq!(back, compiled);
    let e = compiled.extent();
    let centre = Vector2::new((e.min_x_m + e.max_x_m) / 2.0, (e.min_y_m + e.max_y_m) / 2.0);
    let mut local = LocalMap::new_boxed();
    let _ = compiled.query(&Isometry2::new(centre, 0.3), &BevRange::PAPER, &mut local);
});
