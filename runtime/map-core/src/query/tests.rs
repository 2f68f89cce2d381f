//! Unit tests of the query: transform, clipping, flags, errors, capacity, grid completeness.

use super::*;
use crate::compiled::test_support::{element, map};
use crate::element::MapElement;
use nalgebra::{Isometry2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::prelude::rust_2024::*;
use std::vec;

type Runs = Vec<(Vec<[f32; 2]>, bool, bool)>;

fn compile(elements: Vec<MapElement>) -> CompiledMap {
    CompiledMap::from_map(&map(elements)).unwrap()
}

fn real(mut e: MapElement) -> MapElement {
    e.ends_are_real = true;
    e
}

fn run_points(local: &LocalMap, element: usize) -> Runs {
    let e = &local.elements()[element];
    local
        .runs(e)
        .iter()
        .map(|r| (local.points(r).to_vec(), r.start_is_real, r.end_is_real))
        .collect()
}

fn pose(x: f64, y: f64, yaw: f64) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(x, y), yaw)
}

fn query(c: &CompiledMap, x: f64, y: f64, yaw: f64) -> (Box<LocalMap>, QueryStats) {
    let mut out = LocalMap::new_boxed();
    let stats = c
        .query(&pose(x, y, yaw), &BevRange::PAPER, &mut out)
        .unwrap();
    (out, stats)
}

fn close(a: [f32; 2], b: [f32; 2]) -> bool {
    (a[0] - b[0]).abs() < 1e-4 && (a[1] - b[1]).abs() < 1e-4
}

#[test]
fn transforms_into_the_queried_frame() {
    let c = compile(vec![element(
        7,
        ElementClass::Pole,
        Shape::Point,
        &[&[[10.0, 5.0]]],
    )]);
    // Facing north from (10, 0): the pole 5 m north is 5 m ahead.
    let (local, stats) = query(&c, 10.0, 0.0, std::f64::consts::FRAC_PI_2);
    assert_eq!(stats.elements, 1);
    assert_eq!(local.elements()[0].id, 7);
    let runs = run_points(&local, 0);
    assert!(close(runs[0].0[0], [5.0, 0.0]), "{runs:?}");
    assert!(runs[0].1 && runs[0].2, "a pole point is a real position");
    assert!(local.has_longitudinal_cue());
    // Facing east from (0, 5): 10 m ahead. From (45, 5) it is 35 m behind, out of range.
    let (local, _) = query(&c, 0.0, 5.0, 0.0);
    assert!(close(run_points(&local, 0)[0].0[0], [10.0, 0.0]));
    let (local, stats) = query(&c, 45.0, 5.0, 0.0);
    assert!(local.is_empty());
    assert_eq!(stats.elements_in_range, 0);
    assert!(!local.has_longitudinal_cue());
}

#[test]
fn clipped_ends_are_not_real_ends() {
    let c = compile(vec![real(element(
        1,
        ElementClass::Divider,
        Shape::Polyline,
        &[&[[-80.0, 2.0], [10.0, 2.0]]],
    ))]);
    let (local, _) = query(&c, 0.0, 0.0, 0.0);
    assert_eq!(
        run_points(&local, 0),
        vec![(vec![[-30.0, 2.0], [10.0, 2.0]], false, true)]
    );
    assert!(
        local.has_longitudinal_cue(),
        "the real end at x = 10 m is in range"
    );
    // From x = -25 the real end (35 m ahead) is clipped away: no cue left.
    let (local, _) = query(&c, -25.0, 0.0, 0.0);
    assert_eq!(
        run_points(&local, 0),
        vec![(vec![[-30.0, 2.0], [30.0, 2.0]], false, false)]
    );
    assert!(!local.has_longitudinal_cue());
    // Entirely behind the box.
    let (local, _) = query(&c, 45.0, 0.0, 0.0);
    assert!(local.is_empty());
    // The real start end (-80) is exactly on the box edge from x = -50: closed box, real.
    let (local, _) = query(&c, -50.0, 0.0, 0.0);
    assert_eq!(
        run_points(&local, 0),
        vec![(vec![[-30.0, 2.0], [30.0, 2.0]], true, false)]
    );
}

#[test]
fn solid_line_inside_has_no_cue_but_dashes_do() {
    let solid = element(
        1,
        ElementClass::Boundary,
        Shape::Polyline,
        &[&[[-10.0, 5.0], [0.0, 5.0], [10.0, 6.0]]],
    );
    let c = compile(vec![solid.clone()]);
    let (local, _) = query(&c, 0.0, 0.0, 0.0);
    assert_eq!(
        run_points(&local, 0),
        vec![(vec![[-10.0, 5.0], [0.0, 5.0], [10.0, 6.0]], false, false)]
    );
    assert!(!local.has_longitudinal_cue());

    let mut dashed = real(element(
        2,
        ElementClass::Divider,
        Shape::Polyline,
        &[
            &[[-40.0, -2.0], [-34.0, -2.0]],
            &[[-31.0, -2.0], [-25.0, -2.0]],
            &[[0.0, -2.0], [6.0, -2.0]],
        ],
    ));
    dashed.dash = DashPhase::Mapped;
    let c = compile(vec![solid, dashed]);
    let (local, stats) = query(&c, 0.0, 0.0, 0.0);
    assert_eq!(stats.elements, 2);
    assert_eq!(local.elements()[1].dash, DashPhase::Mapped);
    // The first dash is out of range, the second is clipped at x = -30 (start not real).
    assert_eq!(
        run_points(&local, 1),
        vec![
            (vec![[-30.0, -2.0], [-25.0, -2.0]], false, true),
            (vec![[0.0, -2.0], [6.0, -2.0]], true, true),
        ]
    );
    assert!(local.has_longitudinal_cue());
}

#[test]
fn line_leaving_and_reentering_gives_two_runs() {
    let c = compile(vec![real(element(
        3,
        ElementClass::Boundary,
        Shape::Polyline,
        &[&[[-10.0, 0.0], [0.0, 20.0], [10.0, 0.0]]],
    ))]);
    let (local, _) = query(&c, 0.0, 0.0, 0.0);
    assert_eq!(
        run_points(&local, 0),
        vec![
            (vec![[-10.0, 0.0], [-2.5, 15.0]], true, false),
            (vec![[2.5, 15.0], [10.0, 0.0]], false, true),
        ]
    );
}

#[test]
fn polygons_clip_as_one_ring_without_real_ends() {
    let ring: &[[f64; 2]] = &[[20.0, -5.0], [40.0, -5.0], [40.0, 5.0], [20.0, 5.0]];
    let c = compile(vec![element(
        4,
        ElementClass::Crossing,
        Shape::Polygon,
        &[ring],
    )]);
    let (local, _) = query(&c, 0.0, 0.0, 0.0);
    // The stretch through vertex 0 (20, -5) is one run, from the entry at x = 30 to the exit.
    assert_eq!(
        run_points(&local, 0),
        vec![(
            vec![[30.0, 5.0], [20.0, 5.0], [20.0, -5.0], [30.0, -5.0]],
            false,
            false
        )]
    );
    assert!(local.has_longitudinal_cue(), "a crossing is a cue by class");
    // Fully inside: one closed run, the first point repeated at the end.
    let (local, _) = query(&c, 30.0, 0.0, 0.0);
    assert_eq!(
        run_points(&local, 0),
        vec![(
            vec![
                [-10.0, -5.0],
                [10.0, -5.0],
                [10.0, 5.0],
                [-10.0, 5.0],
                [-10.0, -5.0]
            ],
            false,
            false
        )]
    );
}

#[test]
fn corner_touch_and_duplicates_are_dropped() {
    // Touches the box only at its corner (30, 15), and a line with a repeated vertex.
    let c = compile(vec![
        element(
            5,
            ElementClass::Boundary,
            Shape::Polyline,
            &[&[[25.0, 20.0], [35.0, 10.0]]],
        ),
        element(
            6,
            ElementClass::Boundary,
            Shape::Polyline,
            &[&[[0.0, 1.0], [0.0, 1.0], [5.0, 1.0]]],
        ),
    ]);
    let (local, stats) = query(&c, 0.0, 0.0, 0.0);
    assert_eq!(stats.elements_in_range, 1);
    assert_eq!(local.elements()[0].id, 6);
    assert_eq!(
        run_points(&local, 0),
        vec![(vec![[0.0, 1.0], [5.0, 1.0]], false, false)]
    );
}

#[test]
fn bad_poses_and_ranges_are_errors() {
    let c = compile(vec![element(
        1,
        ElementClass::Boundary,
        Shape::Polyline,
        &[&[[0.0, 0.0], [100.0, 0.0]]],
    )]);
    let mut out = LocalMap::new_boxed();
    let err = c
        .query(&pose(f64::NAN, 0.0, 0.0), &BevRange::PAPER, &mut out)
        .unwrap_err();
    assert!(matches!(err, QueryError::NonFinitePose { .. }), "{err}");
    assert!(err.to_string().contains("x=NaN"), "{err}");
    let err = c
        .query(&pose(0.0, 0.0, f64::INFINITY), &BevRange::PAPER, &mut out)
        .unwrap_err();
    assert!(matches!(err, QueryError::NonFinitePose { .. }), "{err}");

    let err = c
        .query(&pose(50.0, 60.5, 0.0), &BevRange::PAPER, &mut out)
        .unwrap_err();
    assert_eq!(err, QueryError::OffMap { x: 50.0, y: 60.5 });
    assert!(err.to_string().contains("(50.0, 60.5)"), "{err}");
    // 40 m off the map: not an error, just nothing in range.
    let stats = c
        .query(&pose(50.0, 40.0, 0.0), &BevRange::PAPER, &mut out)
        .unwrap();
    assert_eq!(stats.elements_in_range, 0);
    assert!(out.is_empty());

    let bad = BevRange {
        x_min_m: 1.0,
        x_max_m: 1.0,
        ..BevRange::PAPER
    };
    let err = c.query(&pose(0.0, 0.0, 0.0), &bad, &mut out).unwrap_err();
    assert!(matches!(err, QueryError::InvalidRange { .. }), "{err}");
}

#[test]
fn overflow_is_reported_not_a_panic() {
    // 300 poles in range: 256 fit, 44 are dropped.
    let poles: Vec<_> = (0..300)
        .map(|i| {
            element(
                i,
                ElementClass::Pole,
                Shape::Point,
                &[&[[(i % 50) as f64 - 25.0, (i / 50) as f64]]],
            )
        })
        .collect();
    let c = compile(poles);
    let (local, stats) = query(&c, 0.0, 0.0, 0.0);
    assert_eq!(local.len(), MAX_QUERY_ELEMENTS);
    assert_eq!(stats.elements_in_range, 300);
    assert_eq!(stats.elements_dropped, 300 - MAX_QUERY_ELEMENTS as u32);
    assert!(stats.truncated && local.truncated());

    // One element with more points than the pool: dropped whole, its neighbour kept.
    let zigzag: Vec<[f64; 2]> = (0..MAX_QUERY_POINTS + 10)
        .map(|i| [-20.0 + i as f64 * 0.004, if i % 2 == 0 { 0.0 } else { 1.0 }])
        .collect();
    let c = compile(vec![
        element(1, ElementClass::Boundary, Shape::Polyline, &[&zigzag]),
        element(
            2,
            ElementClass::StopLine,
            Shape::Polyline,
            &[&[[5.0, -3.0], [5.0, 3.0]]],
        ),
    ]);
    let (local, stats) = query(&c, 0.0, 0.0, 0.0);
    assert_eq!(
        (
            stats.elements_in_range,
            stats.elements,
            stats.elements_dropped
        ),
        (2, 1, 1)
    );
    assert_eq!(local.elements()[0].id, 2);
    assert!(local.truncated());
}

#[test]
fn candidate_overflow_is_reported() {
    // More distinct parts in the cells under the box than the candidate scratch holds.
    let n = MAX_CANDIDATE_PARTS + 100;
    let poles: Vec<_> = (0..n as i64)
        .map(|i| {
            element(
                i,
                ElementClass::Pole,
                Shape::Point,
                &[&[[(i % 100) as f64 * 0.25, (i / 100) as f64 * 0.25]]],
            )
        })
        .collect();
    let c = compile(poles);
    let (_, stats) = query(&c, 0.0, 0.0, 0.0);
    assert!(stats.candidates_truncated && stats.truncated);
    assert_eq!(stats.candidate_parts as usize, MAX_CANDIDATE_PARTS);
}

#[test]
fn hand_built_overflow_names_the_pool() {
    let mut local = LocalMap::new_boxed();
    let pts = [[0.0f32, 0.0]; MAX_QUERY_POINTS + 1];
    let run = RunSpec {
        points: &pts,
        start_is_real: false,
        end_is_real: false,
    };
    let err = local
        .push_element(
            1,
            ElementClass::Boundary,
            Shape::Polyline,
            DashPhase::Solid,
            &[run],
        )
        .unwrap_err();
    assert_eq!(err, QueryError::LocalMapFull { what: "points" });
    assert!(err.to_string().contains("points"));
    assert!(local.is_empty() && local.truncated());
}

/// The grid must never lose a part: compare with clipping every part of a random map.
#[test]
fn grid_query_matches_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut elements = Vec::new();
    for id in 0..400 {
        let class = ElementClass::ALL[rng.random_range(0..5)];
        let start = [rng.random_range(0.0..500.0), rng.random_range(0.0..400.0)];
        let shape = match class {
            ElementClass::Pole => Shape::Point,
            ElementClass::Crossing => Shape::Polygon,
            _ => Shape::Polyline,
        };
        let n = match shape {
            Shape::Point => 1,
            _ => rng.random_range(3..8),
        };
        let mut pts = vec![start];
        for _ in 1..n {
            let last: [f64; 2] = pts[pts.len() - 1];
            pts.push([
                last[0] + rng.random_range(-40.0..40.0),
                last[1] + rng.random_range(-40.0..40.0),
            ]);
        }
        let mut e = element(id, class, shape, &[&pts]);
        e.ends_are_real = rng.random_bool(0.5);
        elements.push(e);
    }
    let c = compile(elements);
    let mut fast = LocalMap::new_boxed();
    let mut slow = LocalMap::new_boxed();
    let mut found = 0;
    for _ in 0..300 {
        let p = pose(
            rng.random_range(0.0..500.0),
            rng.random_range(0.0..400.0),
            rng.random_range(-3.2..3.2),
        );
        let stats = c.query(&p, &BevRange::PAPER, &mut fast).unwrap();
        slow.clear();
        slow.candidates
            .extend((0..c.part_count() as u32).take(MAX_CANDIDATE_PARTS));
        let mut slow_stats = QueryStats::default();
        c.clip_candidates(
            &p,
            &BevRange::PAPER,
            &mut slow,
            &mut slow_stats,
            Polygons::Clipped,
        );
        assert_eq!(*fast, *slow, "pose {p:?}");
        assert_eq!(stats.elements, slow_stats.elements);
        assert!(stats.candidate_parts as usize <= c.part_count());
        found += stats.elements;
        // Every point is inside the closed box (up to the f32 cast).
        for e in fast.elements() {
            for r in fast.runs(e) {
                for q in fast.points(r) {
                    assert!(
                        BevRange::PAPER.contains(q[0] as f64 / 1.000001, q[1] as f64 / 1.000001),
                        "{q:?}"
                    );
                }
            }
        }
    }
    assert!(
        found > 300,
        "the random scene must actually hit elements ({found})"
    );
}

#[test]
fn query_is_deterministic_and_reuses_the_output() {
    let c = compile(vec![
        element(
            1,
            ElementClass::Boundary,
            Shape::Polyline,
            &[&[[-50.0, 3.0], [50.0, 3.0]]],
        ),
        element(2, ElementClass::Pole, Shape::Point, &[&[[4.0, -4.0]]]),
    ]);
    let mut out = LocalMap::new_boxed();
    c.query(&pose(1.0, 0.5, 0.3), &BevRange::PAPER, &mut out)
        .unwrap();
    let first = out.clone();
    c.query(&pose(40.0, 0.0, 0.0), &BevRange::PAPER, &mut out)
        .unwrap();
    assert_ne!(out, first);
    c.query(&pose(1.0, 0.5, 0.3), &BevRange::PAPER, &mut out)
        .unwrap();
    assert_eq!(out, first);
}

#[test]
fn ragged_round_trip_and_bad_arrays() {
    let c = compile(vec![
        real(element(
            1,
            ElementClass::Divider,
            Shape::Polyline,
            &[&[[0.0, 3.0], [3.0, 3.0]], &[[9.0, 3.0], [12.0, 3.0]]],
        )),
        element(2, ElementClass::Pole, Shape::Point, &[&[[5.0, 8.0]]]),
    ]);
    let (local, _) = query(&c, 0.0, 0.0, 0.0);
    let r = local.to_ragged();
    assert_eq!(r.elements, vec![[1, 1, 1, 0, 0, 2], [2, 4, 0, 0, 2, 1]]);
    assert_eq!(r.runs, vec![[0, 2, 1, 1], [2, 2, 1, 1], [4, 1, 1, 1]]);
    assert_eq!(*LocalMap::from_ragged(&r).unwrap(), *local);

    let mut bad = r.clone();
    bad.elements[1][1] = 5;
    let e = LocalMap::from_ragged(&bad).unwrap_err();
    assert!(e.to_string().contains("elements[1].class = 5"), "{e}");
    let mut bad = r.clone();
    bad.runs[1][3] = 2;
    let e = LocalMap::from_ragged(&bad).unwrap_err();
    assert!(e.to_string().contains("runs[1].end_is_real = 2"), "{e}");
    let mut bad = r.clone();
    bad.runs[2][0] = 5;
    assert!(matches!(
        LocalMap::from_ragged(&bad),
        Err(RaggedError::OutOfBounds {
            array: "runs",
            row: 2,
            ..
        })
    ));
    let mut bad = r.clone();
    bad.elements[0][5] = -1;
    assert!(LocalMap::from_ragged(&bad).is_err());
    let mut bad = r;
    bad.points[0][0] = f32::NAN;
    assert!(matches!(
        LocalMap::from_ragged(&bad),
        Err(RaggedError::NonFinitePoint { row: 0, .. })
    ));
}

#[test]
fn reframe_moves_clips_and_keeps_only_surviving_flags() {
    let c = compile(vec![
        real(element(
            1,
            ElementClass::StopLine,
            Shape::Polyline,
            &[&[[20.0, 0.0], [40.0, 0.0]]],
        )),
        element(2, ElementClass::Pole, Shape::Point, &[&[[-29.0, 0.0]]]),
    ]);
    let margin = margin_range(&BevRange::PAPER, 2.0, 1.0, 2f64.to_radians());
    let mut stored = LocalMap::new_boxed();
    c.query(&pose(0.0, 0.0, 0.0), &margin, &mut stored).unwrap();
    // Stored: the stop line from 20 m to the margin edge (cut, not real), the pole.
    assert_eq!(run_points(&stored, 0)[0].1, true);
    assert_eq!(run_points(&stored, 0)[0].2, false);
    // The initial pose 1.5 m ahead: the line starts 18.5 m ahead and is cut at 30 m; the
    // pole at -30.5 m leaves the box.
    let delta_init = pose(1.5, 0.0, 0.0);
    let mut out = LocalMap::new_boxed();
    let stats = stored
        .reframe(&delta_init.inverse(), &BevRange::PAPER, &mut out)
        .unwrap();
    assert_eq!((stats.elements, stats.runs, stats.points), (1, 1, 2));
    assert_eq!(
        run_points(&out, 0),
        vec![(vec![[18.5, 0.0], [30.0, 0.0]], true, false)]
    );
    let bad = Isometry2::new(Vector2::new(f64::NAN, 0.0), 0.0);
    assert!(matches!(
        stored.reframe(&bad, &BevRange::PAPER, &mut out),
        Err(QueryError::NonFinitePose { .. })
    ));
}

#[test]
fn margin_query_stores_polygons_whole() {
    let ring: &[[f64; 2]] = &[[20.0, -5.0], [40.0, -5.0], [40.0, 5.0], [20.0, 5.0]];
    let c = compile(vec![element(
        4,
        ElementClass::Crossing,
        Shape::Polygon,
        &[ring],
    )]);
    let mut m = LocalMap::new_boxed();
    c.query_margin(&pose(0.0, 0.0, 0.0), &BevRange::PAPER, &mut m)
        .unwrap();
    assert_eq!(
        run_points(&m, 0),
        vec![(
            vec![
                [20.0, -5.0],
                [40.0, -5.0],
                [40.0, 5.0],
                [20.0, 5.0],
                [20.0, -5.0]
            ],
            false,
            false
        )]
    );
    // Re-framed at the same pose it is the query's clipped ring.
    let mut out = LocalMap::new_boxed();
    m.reframe(&Isometry2::identity(), &BevRange::PAPER, &mut out)
        .unwrap();
    let (direct, _) = query(&c, 0.0, 0.0, 0.0);
    assert_eq!(*out, *direct);
    // Out of range it is left out.
    c.query_margin(&pose(-20.0, 0.0, 0.0), &BevRange::PAPER, &mut m)
        .unwrap();
    assert!(m.is_empty());
}
