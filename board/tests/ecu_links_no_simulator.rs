//! The ECU binary's dependency tree (normal edges, what is linked) holds none of the host
//! side: no simulator, renderer, dataset writer, plotting or progress bars.

/// Crates that must stay out of the ECU binary: the simulator and host tool, the renderer's
/// triangulation, the dataset writer's seeded sampling, plotting and progress bars. (rand and
/// rayon themselves are in the tree through tract, so they cannot be the marker.)
const HOST_ONLY: [&str; 6] = [
    "bevloc-sim",
    "bevloc-tools",
    "earcutr",
    "rand_chacha",
    "plotters",
    "indicatif",
];

#[test]
fn the_ecu_binary_links_no_host_crate() {
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
    let out = std::process::Command::new(env!("CARGO"))
        .args([
            "tree",
            "--manifest-path",
            manifest,
            "-p",
            "bevloc-board",
            "-e",
            "normal",
            "--prefix",
            "none",
            "--format",
            "{p}",
            "--frozen",
        ])
        .output()
        .expect("cargo tree runs");
    let tree = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Sanity: the tree is the real one (the runtime and tract are in it).
    assert!(
        tree.lines().any(|l| l.starts_with("bevloc-runtime ")),
        "{tree}"
    );
    assert!(tree.lines().any(|l| l.starts_with("tract-onnx ")), "{tree}");
    for name in HOST_ONLY {
        assert!(
            !tree.lines().any(|l| l.starts_with(&format!("{name} "))),
            "{name} is linked into the ECU binary:\n{tree}"
        );
    }
}
