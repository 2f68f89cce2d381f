//! The cost of one training sample as `bevloc-host dataset` makes it: the true pose, six cameras
//! rendered at the model's 320x128 input, each compressed to JPEG, the BEV truth, the margin
//! map around the true pose, on the Karlsruhe map with the default options (no stored
//! perturbations; `make_k1` adds one, the Rust-encoded reference tensors). Samples 0..16 are
//! made in turn, so the figure is a mean over poses. `two_threads` makes two samples at once
//! on two threads: its time per iteration is the time per sample pair on two cores, so
//! `2 / time` is the dataset's samples/s on two cores (the target is 10 or more).
//!
//! Run pinned to two cores: `taskset -c 0,1 cargo bench -p bevloc-benches --bench dataset_sample`.

use std::hint::black_box;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use bevloc_calib::Rig;
use bevloc_map::{LoadOptions, load_map};
use bevloc_sim::dataset::{DatasetOptions, InputFile, SampleSource, SimSource};
use criterion::{Criterion, criterion_group, criterion_main};

const KARLSRUHE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../runtime/map/maps/karlsruhe_fzi/mapping_example.osm"
);

fn source(perturbations: usize) -> SimSource {
    let map = load_map(Path::new(KARLSRUHE), &LoadOptions::default()).expect("bundled map");
    let file = InputFile {
        name: "karlsruhe".into(),
        path: KARLSRUHE.into(),
        sha256: String::new(),
    };
    let options = DatasetOptions {
        seed: 1,
        perturbations,
        ..DatasetOptions::default()
    };
    SimSource::new(&map, &Rig::default_six(), file.clone(), file, options).expect("source")
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("dataset_sample");
    g.sample_size(20);
    for (name, k) in [("make", 0), ("make_k1", 1)] {
        let src = source(k);
        let next = AtomicU64::new(0);
        g.bench_function(name, |b| {
            b.iter(|| {
                let i = next.fetch_add(1, Ordering::Relaxed) % 16;
                black_box(src.make(i).expect("sample"))
            })
        });
    }
    let src = source(0);
    let next = AtomicU64::new(0);
    g.bench_function("two_threads", |b| {
        b.iter(|| {
            let i = next.fetch_add(2, Ordering::Relaxed) % 16;
            std::thread::scope(|s| {
                let a = s.spawn(|| src.make(i).expect("sample"));
                let b = src.make(i + 1).expect("sample");
                black_box((a.join().expect("thread"), b))
            })
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
