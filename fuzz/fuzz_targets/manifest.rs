//! A bundle's `manifest.json`: any text gives a checked manifest or a `BundleError` naming
//! the file, before any graph is read. A manifest that passes holds what `Bundle::open` then
//! indexes without looking again (one trunk output, a view output of rank 3, as many rig
//! cameras as `n_cams`, within `MAX_CAMS`).
#![no_main]

use std::path::Path;

use bevloc_infer::{BundleError, MAX_CAMS, parse_manifest};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz/manifest.json");
    match parse_manifest(text, path) {
        Ok(m) => {
            assert!((1..=MAX_CAMS).contains(&m.n_cams));
            assert_eq!(m.rig.cameras.len(), m.n_cams);
            assert_eq!(m.files.trunk.outputs.len(), 1);
            assert_eq!(m.files.view.outputs[0].shape.len(), 3);
            assert!(matches!(m.files.head.outputs.len(), 1 | 2));
        }
        Err(
            BundleError::ManifestSyntax { path: p, .. }
            | BundleError::ManifestField { path: p, .. },
        ) => {
            assert_eq!(p, path);
        }
        Err(e) => panic!("a manifest's text gave an error that is not about the manifest: {e}"),
    }
});
