//! `LocalMap::reframe` against the world query on the two bundled maps.
//!
//! Convention: `delta_init` is the initial pose in the true vehicle frame, so
//! `world_from_init = world_from_true * delta_init`, and the re-frame takes
//! `new_from_old = init_from_true = delta_init.inverse()`. For random road poses and random
//! deviations (±2 m, ±1 m, ±2 deg), `encode(reframe(query(true, margin), init_from_true))`
//! must equal `encode(query(world_from_init, PAPER))`: masks, shape / class codes and flags
//! exactly, coordinates to f32 rounding.
//! `cargo test -p bevloc-map --test reframe -- --nocapture` prints the tallies.

use std::path::{Path, PathBuf};

use bevloc_map::{
    ATTRS, BevRange, CompiledMap, HdMap, LaneletKind, LoadOptions, LocalMap, MAX_ELEMENTS,
    MAX_VECTORS, MapTensor, Shape, encode, load_map, margin_range,
};
use nalgebra::{Isometry2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn bundled(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("maps").join(rel)
}

/// Poses on the centre line of road lanelets, facing along them.
fn lanelet_poses(map: &HdMap) -> Vec<Isometry2<f64>> {
    let mut poses = Vec::new();
    for l in map.lanelets.iter().filter(|l| l.kind == LaneletKind::Road) {
        let (nl, nr) = (l.left.len(), l.right.len());
        if nl < 2 || nr < 2 {
            continue;
        }
        for i in 0..nl - 1 {
            let j = (i * (nr - 1) + (nl - 1) / 2) / (nl - 1);
            let c = (l.left[i].coords + l.right[j].coords) * 0.5;
            let d = l.left[i + 1] - l.left[i];
            poses.push(Isometry2::new(Vector2::new(c.x, c.y), d.y.atan2(d.x)));
        }
    }
    poses
}

/// Largest coordinate difference (normalized units) if the tensors agree exactly on masks,
/// codes and flags; `None` if they do not.
fn tensor_difference(a: &MapTensor, b: &MapTensor) -> Option<f32> {
    if a.element_mask != b.element_mask || a.vector_mask != b.vector_mask {
        return None;
    }
    let mut worst = 0.0f32;
    for e in 0..MAX_ELEMENTS {
        for v in 0..MAX_VECTORS {
            for k in 0..ATTRS {
                let (x, y) = (a.data[e][v][k], b.data[e][v][k]);
                if k >= 4 {
                    if x != y {
                        return None;
                    }
                } else {
                    worst = worst.max((x - y).abs());
                }
            }
        }
    }
    Some(worst)
}

/// The runs of element `e` as (points, start flag, end flag); a polygon's runs sorted by
/// their first point when `ring_order_free` (for comparing maps whose rings start elsewhere).
fn runs_of(m: &LocalMap, e: usize, ring_order_free: bool) -> Vec<(Vec<[f32; 2]>, bool, bool)> {
    let el = &m.elements()[e];
    let mut runs: Vec<_> = m
        .runs(el)
        .iter()
        .map(|r| (m.points(r).to_vec(), r.start_is_real, r.end_is_real))
        .collect();
    if ring_order_free && el.shape == Shape::Polygon {
        runs.sort_by(|a, b| a.0[0].partial_cmp(&b.0[0]).unwrap());
    }
    runs
}

/// Largest point difference in metres if the local maps agree on elements, runs and flags.
fn local_difference(a: &LocalMap, b: &LocalMap, ring_order_free: bool) -> Option<f32> {
    if a.len() != b.len() {
        return None;
    }
    let mut worst = 0.0f32;
    for (i, (ea, eb)) in a.elements().iter().zip(b.elements()).enumerate() {
        if (ea.id, ea.class, ea.shape, ea.dash) != (eb.id, eb.class, eb.shape, eb.dash) {
            return None;
        }
        let (ra, rb) = (
            runs_of(a, i, ring_order_free),
            runs_of(b, i, ring_order_free),
        );
        if ra.len() != rb.len() {
            return None;
        }
        for (x, y) in ra.iter().zip(&rb) {
            if (x.1, x.2) != (y.1, y.2) || x.0.len() != y.0.len() {
                return None;
            }
            for (p, q) in x.0.iter().zip(&y.0) {
                worst = worst.max((p[0] - q[0]).abs()).max((p[1] - q[1]).abs());
            }
        }
    }
    Some(worst)
}

#[derive(Debug, Default)]
struct Tally {
    cases: usize,
    nonempty: usize,
    local_differs: usize,
    /// Clipped margin maps only: cases that differ even with polygon runs compared unordered.
    differs_beyond_ring_order: usize,
    tensor_differs: usize,
    worst_local_m: f32,
    worst_tensor: f32,
}

/// `whole_polygons`: the margin map from `query_margin` (rings stored whole), else from `query`.
fn check(name: &str, map: &HdMap, cases: usize, seed: u64, whole_polygons: bool) -> Tally {
    let compiled = CompiledMap::from_map(map).unwrap();
    let margin = margin_range(&BevRange::PAPER, 2.0, 1.0, 2f64.to_radians());
    let poses = lanelet_poses(map);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut stored, mut reframed, mut direct) = (
        LocalMap::new_boxed(),
        LocalMap::new_boxed(),
        LocalMap::new_boxed(),
    );
    let (mut ta, mut tb) = (MapTensor::new_boxed(), MapTensor::new_boxed());
    let mut t = Tally::default();
    for _ in 0..cases {
        let base = poses[rng.random_range(0..poses.len())];
        // Off the lane centre too, so that elements cross the box edges everywhere.
        let world_from_true = base
            * Isometry2::new(
                Vector2::new(rng.random_range(-5.0..5.0), rng.random_range(-2.0..2.0)),
                rng.random_range(-0.2..0.2),
            );
        let delta_init = Isometry2::new(
            Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-1.0..1.0)),
            rng.random_range(-2f64..2.0).to_radians(),
        );
        let q = if whole_polygons {
            compiled.query_margin(&world_from_true, &margin, &mut stored)
        } else {
            compiled.query(&world_from_true, &margin, &mut stored)
        }
        .unwrap();
        assert!(!q.truncated, "{name}: margin query truncated: {q:?}");
        stored
            .reframe(&delta_init.inverse(), &BevRange::PAPER, &mut reframed)
            .unwrap();
        compiled
            .query(
                &(world_from_true * delta_init),
                &BevRange::PAPER,
                &mut direct,
            )
            .unwrap();
        t.cases += 1;
        t.nonempty += usize::from(!direct.is_empty());
        assert_eq!(
            reframed.has_longitudinal_cue(),
            direct.has_longitudinal_cue(),
            "{name}: cue at {world_from_true:?} {delta_init:?}"
        );
        if !whole_polygons && local_difference(&reframed, &direct, true).is_none() {
            t.differs_beyond_ring_order += 1;
        }
        match local_difference(&reframed, &direct, false) {
            Some(d) => t.worst_local_m = t.worst_local_m.max(d),
            None => {
                t.local_differs += 1;
                eprintln!("{name}: local maps differ at {world_from_true:?} delta {delta_init:?}");
            }
        }
        encode(&reframed, &BevRange::PAPER, &mut ta);
        encode(&direct, &BevRange::PAPER, &mut tb);
        match tensor_difference(&ta, &tb) {
            Some(d) => t.worst_tensor = t.worst_tensor.max(d),
            None => {
                t.tensor_differs += 1;
                if t.tensor_differs <= 3 {
                    let counts = |x: &MapTensor| {
                        (0..MAX_ELEMENTS)
                            .map(|e| x.vector_count(e))
                            .collect::<Vec<_>>()
                    };
                    eprintln!(
                        "{name}: tensors differ at {world_from_true:?} delta {delta_init:?}\n  {:?}\n  {:?}",
                        counts(&ta),
                        counts(&tb)
                    );
                    for e in 0..MAX_ELEMENTS {
                        if ta.data[e] != tb.data[e] {
                            for v in 0..MAX_VECTORS {
                                if ta.data[e][v] != tb.data[e][v] {
                                    eprintln!(
                                        "  slot {e} vec {v}: {:?}\n               {:?}",
                                        ta.data[e][v], tb.data[e][v]
                                    );
                                    break;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    eprintln!("{name}: {t:?}");
    t
}

/// The margin map from `query_margin`: everything agrees, masks, codes and flags exactly.
fn assert_exact(name: &str, t: &Tally) {
    assert!(t.nonempty * 10 >= t.cases * 8, "{name}: {t:?}");
    assert_eq!((t.local_differs, t.tensor_differs), (0, 0), "{name}: {t:?}");
    // f32 rounding of the stored points (2e-6 m at 33 m), amplified where a segment meets a
    // box edge at a grazing angle (the cut point moves along the edge): 7e-5 m measured.
    assert!(t.worst_local_m < 5e-4, "{name}: {t:?}");
    assert!(t.worst_tensor < 1e-5, "{name}: {t:?}");
}

fn load(rel: &str) -> HdMap {
    load_map(&bundled(rel), &LoadOptions::default()).unwrap()
}

#[test]
fn reframe_matches_the_world_query_on_karlsruhe() {
    let map = load("karlsruhe_fzi/mapping_example.osm");
    assert_exact("karlsruhe", &check("karlsruhe", &map, 2000, 11, true));
}

#[test]
fn reframe_matches_the_world_query_on_tokyo() {
    let map = load("tokyo_tier4/lanelet2_map.osm");
    assert_exact("tokyo", &check("tokyo", &map, 2000, 12, true));
}

/// From a plainly clipped margin map (`query`), a polygon cut by both boxes can come out with
/// its runs in another cyclic order: the stored pieces no longer say where the ring starts.
/// Everything else still agrees; this bounds how often it happens (Tokyo's large crosswalks).
#[test]
fn reframe_of_a_clipped_margin_map_differs_only_in_ring_order() {
    for (name, rel, seed) in [
        ("karlsruhe", "karlsruhe_fzi/mapping_example.osm", 11),
        ("tokyo", "tokyo_tier4/lanelet2_map.osm", 12),
    ] {
        let t = check(name, &load(rel), 2000, seed, false);
        assert_eq!(t.tensor_differs, 0, "{name}: {t:?}");
        assert_eq!(t.differs_beyond_ring_order, 0, "{name}: {t:?}");
        assert!(t.local_differs * 100 <= t.cases, "{name}: {t:?}");
    }
}

#[test]
fn margin_range_holds_every_perturbed_box() {
    let (dx, dy, dyaw) = (2.0, 1.0, 2f64.to_radians());
    let m = margin_range(&BevRange::PAPER, dx, dy, dyaw);
    // The exact bound is x 32.505, y 17.038 (30 cos 2° + 15 sin 2° + 2 m, 30 sin 2° + 15 cos 2°
    // + 1 m); the pad adds 0.5 m.
    assert!((m.x_max_m - 33.0052).abs() < 1e-3, "{m:?}");
    assert!((m.y_max_m - 17.5378).abs() < 1e-3, "{m:?}");
    assert!((m.x_min_m + m.x_max_m).abs() < 1e-9 && (m.y_min_m + m.y_max_m).abs() < 1e-9);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let r = BevRange::PAPER;
    for i in 0..10_000 {
        // Corners of the deviation box first, then random deviations.
        let s = |k: usize| if (i >> k) & 1 == 0 { -1.0 } else { 1.0 };
        let (x, y, a) = if i < 8 {
            (s(0) * dx, s(1) * dy, s(2) * dyaw)
        } else {
            (
                rng.random_range(-dx..dx),
                rng.random_range(-dy..dy),
                rng.random_range(-dyaw..dyaw),
            )
        };
        let delta = Isometry2::new(Vector2::new(x, y), a);
        for (cx, cy) in [
            (r.x_min_m, r.y_min_m),
            (r.x_max_m, r.y_min_m),
            (r.x_min_m, r.y_max_m),
            (r.x_max_m, r.y_max_m),
        ] {
            let p = delta.transform_point(&nalgebra::Point2::new(cx, cy));
            assert!(
                p.x >= m.x_min_m + 0.5 - 1e-9
                    && p.x <= m.x_max_m - 0.5 + 1e-9
                    && p.y >= m.y_min_m + 0.5 - 1e-9
                    && p.y <= m.y_max_m - 0.5 + 1e-9,
                "{p:?} outside {m:?}"
            );
        }
    }
    assert!(!margin_range(&r, f64::NAN, 1.0, 0.0).is_valid());
}
