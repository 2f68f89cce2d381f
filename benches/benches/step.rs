//! The whole step, six 1600x900 RGB frames and an initial pose to the refined pose, and its
//! stages, with the shipped bundles. The frames are rendered once before timing.
//!
//! Run pinned to two cores: `taskset -c 0,1 cargo bench -p bevloc-benches --bench step`.

use std::hint::black_box;

use bevloc_benches::{Inputs, bundle_dir, inputs};
use bevloc_capture::Decoder;
use bevloc_infer::{Bundle, Golden, HeadRunner, HeadTables, TValue, Tensor, TrunkRunner, Worker};
use bevloc_preprocess::{PreprocessSpec, Resizer};
use bevloc_runtime::{Localizer, LocalizerOptions};
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let Inputs {
        map,
        rig,
        streams,
        set,
        initial: init,
    } = inputs();
    let mut g = c.benchmark_group("step");
    g.sample_size(30);
    for variant in ["f32", "int8-qop"] {
        let b = Bundle::open(&bundle_dir(variant)).unwrap();
        for threads in [1, 2] {
            let opts = LocalizerOptions {
                threads,
                ..LocalizerOptions::default()
            };
            let mut loc = Localizer::new(&b, &rig, &map, &streams, opts).unwrap();
            g.bench_function(format!("{variant}/{threads}t"), |bch| {
                bch.iter(|| black_box(loc.step(&set, init).unwrap()))
            });
        }
    }
    g.finish();
    let mut g = c.benchmark_group("stage");
    g.sample_size(30);
    let slot = &set.slots[1];
    let mut dec = Decoder::new(&slot.spec).unwrap();
    let resizer = Resizer::new(PreprocessSpec::EDGE_1600X900, 1600, 900).unwrap();
    let mut out = vec![0u8; resizer.dst_len()];
    g.bench_function("preprocess_one_camera", |bch| {
        bch.iter(|| {
            let rgb = dec.decode(slot).unwrap();
            resizer.run(rgb, &mut out).unwrap();
        })
    });
    for variant in ["f32", "int8-qop"] {
        let b = Bundle::open(&bundle_dir(variant)).unwrap();
        let mut trunk = TrunkRunner::new(&b).unwrap();
        trunk.image_mut().unwrap().copy_from_slice(&out);
        g.bench_function(format!("trunk_one_camera/{variant}"), |bch| {
            bch.iter(|| black_box(trunk.run().unwrap()))
        });
        // The head (view graph, Rust view fusion, head graph) on the golden sample.
        let golden = Golden::open(&b).unwrap();
        let n = b.manifest.n_cams;
        let shape = b.feature_spec().shape.clone();
        let feats: Vec<TValue> = (0..n)
            .map(|k| {
                TValue::from_const(std::sync::Arc::new(
                    Tensor::from_shape(&shape, golden.feature(k, n)).unwrap(),
                ))
            })
            .collect();
        let tables = HeadTables {
            index: &golden.warp_index,
            weight: &golden.warp_weight,
            coverage: &golden.coverage,
        };
        let worker = Worker::start("bench-head").unwrap();
        for threads in [1, 2] {
            let mut head = HeadRunner::new(&b, &tables).unwrap();
            let on = (threads == 2).then_some(&worker);
            {
                let m = head.map_inputs_mut().unwrap();
                m.map.copy_from_slice(&golden.map);
                m.element_mask.copy_from_slice(&golden.element_mask);
                m.vector_mask.copy_from_slice(&golden.vector_mask);
            }
            g.bench_function(format!("head/{variant}/{threads}t"), |bch| {
                bch.iter(|| black_box(head.run(&feats, on).unwrap()))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
