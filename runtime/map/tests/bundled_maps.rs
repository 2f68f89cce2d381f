//! The runtime side on the two bundled real maps: compile, then query + encode
//! at every road-lanelet vertex (and at perturbed poses around it) within the capacities.
//! `cargo test -p bevloc-map --test bundled_maps -- --nocapture` prints the peak usage.

use std::path::{Path, PathBuf};

use bevloc_map::query::MAX_CANDIDATE_PARTS;
use bevloc_map::{
    BevRange, CompiledMap, DashPhase, ElementClass, HdMap, LaneletKind, LoadOptions, LocalMap,
    MAX_ELEMENTS, MAX_QUERY_ELEMENTS, MAX_QUERY_POINTS, MAX_QUERY_RUNS, MapTensor, encode,
    load_map,
};
use nalgebra::{Isometry2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn bundled(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("maps").join(rel)
}

/// The bundled Tokyo map, loaded with the default options.
fn tokyo() -> HdMap {
    load_map(
        &bundled("tokyo_tier4/lanelet2_map.osm"),
        &LoadOptions::default(),
    )
    .unwrap()
}

/// Poses on the centre of every road lanelet, one per left-bound vertex, facing along it.
fn lanelet_poses(map: &HdMap) -> Vec<Isometry2<f64>> {
    let mut poses = Vec::new();
    for l in map.lanelets.iter().filter(|l| l.kind == LaneletKind::Road) {
        let (nl, nr) = (l.left.len(), l.right.len());
        if nl < 2 || nr < 2 {
            continue;
        }
        for i in 0..nl {
            let j = (i * (nr - 1) + (nl - 1) / 2) / (nl - 1);
            let c = (l.left[i].coords + l.right[j].coords) * 0.5;
            let (a, b) = if i + 1 < nl {
                (l.left[i], l.left[i + 1])
            } else {
                (l.left[i - 1], l.left[i])
            };
            let d = b - a;
            poses.push(Isometry2::new(Vector2::new(c.x, c.y), d.y.atan2(d.x)));
        }
    }
    poses
}

#[derive(Default, Debug)]
struct Peak {
    poses: usize,
    elements: u32,
    runs: u32,
    points: u32,
    candidates: u32,
    slots: u32,
    vectors_per_element: usize,
    over_32: usize,
    with_cue: usize,
    with_dash_end: usize,
    empty: usize,
}

fn sweep(name: &str, map: &HdMap) -> Peak {
    let compiled = CompiledMap::from_map(map).unwrap();

    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut local = LocalMap::new_boxed();
    let mut tensor = MapTensor::new_boxed();
    let mut peak = Peak::default();
    let poses = lanelet_poses(map);
    assert!(poses.len() > 50, "{name}: {} lanelet poses", poses.len());
    for base in poses {
        // The pose itself and a training-style perturbation: ±2 m along, ±1 m across, ±2°.
        let jitter = Isometry2::new(
            Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-1.0..1.0)),
            rng.random_range(-2.0f64..2.0).to_radians(),
        );
        for pose in [base, base * jitter] {
            let q = compiled.query(&pose, &BevRange::PAPER, &mut local).unwrap();
            assert!(!q.truncated, "{name}: truncated at {pose:?}: {q:?}");
            // Lanes bounded only by virtual lines can be empty: on the map, unconstrained.
            peak.empty += usize::from(q.elements == 0);
            let e = encode(&local, &BevRange::PAPER, &mut tensor);
            if e.cue_elements_in as usize <= MAX_ELEMENTS / 2 {
                assert_eq!(
                    e.cue_elements_written, e.cue_elements_in,
                    "{name}: a cue was dropped at {pose:?}"
                );
            }
            assert_eq!(e.elements_written + e.elements_dropped, e.elements_in);
            peak.poses += 1;
            peak.elements = peak.elements.max(q.elements);
            peak.runs = peak.runs.max(q.runs);
            peak.points = peak.points.max(q.points);
            peak.candidates = peak.candidates.max(q.candidate_parts);
            peak.slots = peak.slots.max(e.slots_used);
            peak.over_32 += usize::from(e.elements_dropped > 0);
            peak.vectors_per_element = peak.vectors_per_element.max(
                (0..MAX_ELEMENTS)
                    .map(|s| tensor.vector_count(s))
                    .max()
                    .unwrap_or(0),
            );
            peak.with_cue += usize::from(local.has_longitudinal_cue());
            let dash_end = local.elements().iter().any(|el| {
                el.class == ElementClass::Divider
                    && local
                        .runs(el)
                        .iter()
                        .any(|r| r.start_is_real || r.end_is_real)
            });
            peak.with_dash_end += usize::from(dash_end);
        }
    }
    eprintln!("{name}: {} parts, {peak:?}", compiled.part_count());
    // Keep at least 2x headroom on every query pool.
    assert!(
        (peak.elements as usize) * 2 <= MAX_QUERY_ELEMENTS,
        "{name}: {peak:?}"
    );
    assert!(
        (peak.runs as usize) * 2 <= MAX_QUERY_RUNS,
        "{name}: {peak:?}"
    );
    assert!(
        (peak.points as usize) * 2 <= MAX_QUERY_POINTS,
        "{name}: {peak:?}"
    );
    assert!(
        (peak.candidates as usize) * 2 <= MAX_CANDIDATE_PARTS,
        "{name}: {peak:?}"
    );
    assert!(peak.with_cue > 0, "{name}: no longitudinal cue anywhere");
    assert!(
        peak.empty * 10 < peak.poses,
        "{name}: too many empty lanelet poses: {peak:?}"
    );
    peak
}

#[test]
fn karlsruhe_fits_the_capacities() {
    let map = load_map(
        &bundled("karlsruhe_fzi/mapping_example.osm"),
        &LoadOptions::default(),
    )
    .unwrap();
    assert!(
        map.elements.iter().any(|e| e.dash == DashPhase::Mapped),
        "Karlsruhe tags its dashes"
    );
    let peak = sweep("karlsruhe", &map);
    assert!(
        peak.with_dash_end > 0,
        "mapped dash ends must reach the local map"
    );
}

#[test]
fn tokyo_fits_the_capacities() {
    let map = tokyo();
    sweep("tokyo", &map);
}

#[test]
fn off_map_pose_is_an_error_on_a_real_map() {
    let map = tokyo();
    let compiled = CompiledMap::from_map(&map).unwrap();
    let e = compiled.extent();
    let mut local = LocalMap::new_boxed();
    let far = Isometry2::new(Vector2::new(e.max_x_m + 60.0, e.max_y_m), 0.0);
    let err = compiled
        .query(&far, &BevRange::PAPER, &mut local)
        .unwrap_err();
    assert!(
        matches!(err, bevloc_map::QueryError::OffMap { .. }),
        "{err}"
    );
    let near = Isometry2::new(Vector2::new(e.max_x_m + 40.0, e.max_y_m), 0.0);
    assert!(compiled.query(&near, &BevRange::PAPER, &mut local).is_ok());
}

/// The bundled Tokyo map through the compiled map file: saved, loaded, equal, and queried the
/// same at every lanelet pose (the ECU loads this file instead of the `.osm`).
#[test]
fn tokyo_round_trips_through_the_compiled_map_file() {
    let map = tokyo();
    let compiled = CompiledMap::from_map(&map).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("tokyo.bevmap");
    compiled.save(&file).unwrap();
    let back = CompiledMap::load(&file).unwrap();
    assert_eq!(back, compiled);
    let (mut a, mut b) = (LocalMap::new_boxed(), LocalMap::new_boxed());
    let mut queried = 0;
    for pose in lanelet_poses(&map).iter().step_by(7) {
        let sa = compiled.query(pose, &BevRange::PAPER, &mut a);
        let sb = back.query(pose, &BevRange::PAPER, &mut b);
        assert_eq!(format!("{sa:?}"), format!("{sb:?}"));
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        queried += usize::from(sa.is_ok());
    }
    assert!(queried > 10, "only {queried} poses were on the map");
}
