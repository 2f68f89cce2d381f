//! Catches a regression in the per-frame preprocessing cost: one 1600x900 RGB8 camera frame
//! cropped and area-resized into the model's 320x128 input (`PreprocessSpec::EDGE_1600X900`),
//! the work the runtime does six times per step. A lost fast path (per-pixel weight lookups
//! that stop vectorising, a division per tap) shows up as a jump of the median.
//!
//! Run pinned: `taskset -c 0 cargo bench -p bevloc-benches --bench preprocess`.

use std::hint::black_box;

use bevloc_preprocess::{PreprocessSpec, Resizer};
use criterion::{Criterion, criterion_group, criterion_main};

fn bench_preprocess(c: &mut Criterion) {
    let (w, h) = (1600u32, 900u32);
    let resizer = Resizer::new(PreprocessSpec::EDGE_1600X900, w, h).expect("valid spec");
    // A deterministic, non-constant frame, built outside the timed loop.
    let src: Vec<u8> = (0..resizer.src_len())
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    let mut dst = vec![0u8; resizer.dst_len()];
    c.bench_function("edge_1600x900_to_320x128_one_camera", |b| {
        b.iter(|| {
            resizer
                .run(black_box(&src), black_box(&mut dst))
                .expect("buffers sized by the resizer")
        })
    });
}

criterion_group!(benches, bench_preprocess);
criterion_main!(benches);
