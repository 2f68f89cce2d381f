//! The step's cost as the work grows, so a user sizes an ECU from it: map elements in range
//! (0, 8, 16, 32: the encoder's capacity), cameras present (6, 5, 3) and threads (1, 2), with
//! the shipped f32 bundle on the bench's frame set.
//!
//! Run pinned to two cores: `taskset -c 0,1 cargo bench -p bevloc-benches --bench scaling`;
//! `python3 benches/scaling_table.py` turns criterion's medians into docs/figures/scaling.json
//! (the table in docs/figures.md).
//!
//! Elements: the set's own in-range elements, nearest first as the query returns them, cut to
//! the count, and where the map has fewer in range, poles added at fixed spots of the BEV box
//! (the head's graphs have static shapes, so what an element costs is its query and encoding).
//! 0 elements is the unconstrained pass-through. Cameras: the last ones of the rig (the back
//! ones) marked absent in the set, as a camera that gave no frame is; the step then skips their
//! decode, resize and trunk and reports the set degraded.

use std::hint::black_box;

use bevloc_benches::{Inputs, bundle_dir, inputs};
use bevloc_capture::FrameSet;
use bevloc_infer::Bundle;
use bevloc_map::{CompiledMap, DashPhase, ElementClass, HdMap, LocalMap, MapElement, Shape};
use bevloc_runtime::{Localizer, LocalizerOptions, Pose2, Status, bev_range, isometry};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Point2;

const ELEMENTS: [usize; 4] = [0, 8, 16, 32];
const CAMERAS: [usize; 3] = [6, 5, 3];

/// `map` with `count` elements in range of `initial`: the nearest real ones, then poles.
fn map_with(map: &HdMap, bundle: &Bundle, initial: Pose2, count: usize) -> HdMap {
    let compiled = CompiledMap::from_map(map).expect("the bench map compiles");
    let mut local = LocalMap::new_boxed();
    let range = bev_range(bundle);
    compiled
        .query(&isometry(initial), &range, &mut local)
        .expect("the bench pose is on the map");
    let keep: Vec<i64> = local.elements().iter().take(count).map(|e| e.id).collect();
    let mut elements: Vec<MapElement> = map
        .elements
        .iter()
        .filter(|e| keep.contains(&e.id))
        .cloned()
        .collect();
    for k in elements.len()..count {
        // Vehicle-frame spots spread over the box (x 20 m ahead to 20 m behind, y +-10 m).
        let (x, y) = (20.0 - 5.0 * (k % 9) as f64, 10.0 - 5.0 * (k / 9 % 5) as f64);
        elements.push(pole(initial, -1 - k as i64, x, y));
    }
    if count == 0 {
        // A map must hold an element (CompiledMap refuses an empty one): one 1 km ahead.
        elements.push(pole(initial, -1, 1000.0, 0.0));
    }
    HdMap {
        elements,
        ..map.clone()
    }
}

/// A pole at (x, y) m in the frame of the vehicle at `initial`.
fn pole(initial: Pose2, id: i64, x: f64, y: f64) -> MapElement {
    let (s, c) = initial.yaw_rad.sin_cos();
    MapElement {
        id,
        class: ElementClass::Pole,
        shape: Shape::Point,
        parts: vec![vec![Point2::new(
            initial.x_m + c * x - s * y,
            initial.y_m + s * x + c * y,
        )]],
        ends_are_real: false,
        dash: DashPhase::Solid,
        boundary: None,
        width_m: 0.3,
        height_m: 3.0,
    }
}

/// The set with only the first `present` cameras' frames.
fn with_cameras(set: &FrameSet, present: usize) -> FrameSet {
    let mut out = set.clone();
    for (k, slot) in out.slots.iter_mut().enumerate() {
        slot.present = k < present;
    }
    out
}

fn bench(c: &mut Criterion) {
    let Inputs {
        map,
        rig,
        streams,
        set,
        initial,
    } = inputs();
    let b = Bundle::open(&bundle_dir("f32")).expect("the shipped f32 bundle opens");
    let mut g = c.benchmark_group("scaling");
    g.sample_size(20);
    let mut point = |elements: usize, cameras: usize, threads: usize| {
        let m = map_with(&map, &b, initial, elements);
        let frames = with_cameras(&set, cameras);
        let opts = LocalizerOptions {
            threads,
            ..LocalizerOptions::default()
        };
        let mut loc = Localizer::new(&b, &rig, &m, &streams, opts).expect("the localizer starts");
        // What the point claims, checked before it is timed.
        let est = loc.step(&frames, initial).expect("a step");
        assert_eq!(est.map_elements as usize, elements, "elements in range");
        let want = match (elements, cameras) {
            (0, _) => Status::Unconstrained,
            (_, 6) => Status::Ok,
            _ => Status::Degraded,
        };
        assert_eq!(est.status, want, "{elements} elements, {cameras} cameras");
        g.bench_function(format!("e{elements}_c{cameras}_t{threads}"), |bch| {
            bch.iter(|| black_box(loc.step(&frames, initial).unwrap()))
        });
    };
    for threads in [1, 2] {
        for elements in ELEMENTS {
            point(elements, 6, threads);
        }
        for cameras in &CAMERAS[1..] {
            point(32, *cameras, threads);
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
