//! Catches a regression in the per-frame map cost on the board: the spatial query plus the
//! tensor encoding at a busy lanelet pose of the Tokyo map. A lost grid index (a scan of every
//! element), an allocation per query, or a resampling that blows up the vector count all show
//! up here as a jump of the median (tens of microseconds today).
//!
//! Run pinned to two cores: `taskset -c 0,1 cargo bench -p bevloc-benches --bench map_query`.

use std::hint::black_box;
use std::path::Path;

use bevloc_map::{
    BevRange, CompiledMap, HdMap, Lanelet, LaneletKind, LoadOptions, LocalMap, MapTensor, encode,
    load_map,
};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry2, Vector2};

const TOKYO: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../runtime/map/maps/tokyo_tier4/lanelet2_map.osm"
);

/// The pose in the middle of a lanelet, facing along it.
fn lanelet_pose(l: &Lanelet) -> Option<Isometry2<f64>> {
    let (l0, l1, lm) = (
        l.left.first()?,
        l.left.last()?,
        l.left.get(l.left.len() / 2)?,
    );
    let (r0, r1, rm) = (
        l.right.first()?,
        l.right.last()?,
        l.right.get(l.right.len() / 2)?,
    );
    let centre = (lm.coords + rm.coords) * 0.5;
    let dir = (l1 - l0) + (r1 - r0);
    Some(Isometry2::new(
        Vector2::new(centre.x, centre.y),
        dir.y.atan2(dir.x),
    ))
}

/// The road-lanelet pose with the most elements in range (ties: lowest lanelet id).
fn busiest_pose(map: &HdMap, compiled: &CompiledMap, local: &mut LocalMap) -> Isometry2<f64> {
    let mut best: Option<(u32, i64, Isometry2<f64>)> = None;
    for l in map.lanelets.iter().filter(|l| l.kind == LaneletKind::Road) {
        let Some(pose) = lanelet_pose(l) else {
            continue;
        };
        let Ok(stats) = compiled.query(&pose, &BevRange::PAPER, local) else {
            continue;
        };
        let better = best
            .as_ref()
            .is_none_or(|(n, id, _)| stats.elements > *n || (stats.elements == *n && l.id < *id));
        if better {
            best = Some((stats.elements, l.id, pose));
        }
    }
    best.expect("the Tokyo map has road lanelets").2
}

fn map_query(c: &mut Criterion) {
    let map = load_map(Path::new(TOKYO), &LoadOptions::default()).expect("load the Tokyo map");
    let compiled = CompiledMap::from_map(&map).expect("compile the Tokyo map");
    let mut local = LocalMap::new_boxed();
    let mut tensor = MapTensor::new_boxed();
    let pose = busiest_pose(&map, &compiled, &mut local);
    let stats = compiled
        .query(&pose, &BevRange::PAPER, &mut local)
        .expect("query");
    let enc = encode(&local, &BevRange::PAPER, &mut tensor);
    eprintln!(
        "tokyo pose ({:.1}, {:.1}, {:.1} deg): {} elements, {} runs, {} points in range; {} written, {} vectors",
        pose.translation.x,
        pose.translation.y,
        pose.rotation.angle().to_degrees(),
        stats.elements,
        stats.runs,
        stats.points,
        enc.elements_written,
        enc.vectors_written
    );

    let mut group = c.benchmark_group("map_query");
    group.bench_function("tokyo_query_encode", |b| {
        b.iter(|| {
            compiled
                .query(black_box(&pose), &BevRange::PAPER, &mut local)
                .expect("query");
            black_box(encode(&local, &BevRange::PAPER, &mut tensor))
        })
    });
    group.bench_function("tokyo_query", |b| {
        b.iter(|| {
            black_box(
                compiled
                    .query(black_box(&pose), &BevRange::PAPER, &mut local)
                    .expect("query"),
            )
        })
    });
    compiled
        .query(&pose, &BevRange::PAPER, &mut local)
        .expect("query");
    group.bench_function("tokyo_encode", |b| {
        b.iter(|| black_box(encode(black_box(&local), &BevRange::PAPER, &mut tensor)))
    });
    group.finish();
}

criterion_group!(benches, map_query);
criterion_main!(benches);
