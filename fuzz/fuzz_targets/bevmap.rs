//! The compiled map file (`.bevmap`) reader: any bytes give a map or a `BlobError`. A map it
//! accepts has passed every index check, so a query on it must not panic either. Each input is
//! read twice: as it is (header, length and checksum checks), and resealed with its payload's
//! true length and SHA-256, so that mutations reach the structural checks behind the checksum.
#![no_main]

use bevloc_map_core::{BevRange, CompiledMap, LocalMap};
use libfuzzer_sys::fuzz_target;
use nalgebra::{Isometry2, Vector2};
use sha2::{Digest, Sha256};

/// Magic (8), format (4), payload length (8), SHA-256 (32): docs/formats/compiled-map.md.
const HEADER_LEN: usize = 52;

fn read_and_query(bytes: &[u8]) {
    let Ok(map) = CompiledMap::from_bytes(bytes, "fuzz.bevmap") else {
        return;
    };
    let e = map.extent();
    let centre = Vector2::new((e.min_x_m + e.max_x_m) / 2.0, (e.min_y_m + e.max_y_m) / 2.0);
    let mut local = LocalMap::new_boxed();
    let _ = map.query(&Isometry2::new(centre, 0.3), &BevRange::PAPER, &mut local);
}

fuzz_target!(|data: &[u8]| {
    read_and_query(data);
    if data.len() >= HEADER_LEN {
        let mut sealed = data.to_vec();
        let payload_len = (sealed.len() - HEADER_LEN) as u64;
        sealed[12..20].copy_from_slice(&payload_len.to_le_bytes());
        let sum = Sha256::digest(&sealed[HEADER_LEN..]);
        sealed[20..HEADER_LEN].copy_from_slice(&sum);
        read_and_query(&sealed);
    }
});
