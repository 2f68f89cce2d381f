//! Unit tests of the encoding: known values, masks, flags, ordering, splitting, pose shifts.

use super::*;
use crate::compiled::CompiledMap;
use crate::compiled::test_support::{element, map};
use crate::element::DashPhase;
use crate::query::RunSpec;
use nalgebra::{Isometry2, Point2, Vector2};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::prelude::rust_2024::*;
use std::vec;

fn run(points: &[[f32; 2]], start_is_real: bool, end_is_real: bool) -> RunSpec<'_> {
    RunSpec {
        points,
        start_is_real,
        end_is_real,
    }
}

/// One straight boundary, one dashed divider with two real-ended dashes, one pole.
fn three_elements() -> Box<LocalMap> {
    let mut local = LocalMap::new_boxed();
    let line = [[-10.5, 2.0], [9.5, 2.0]];
    let dash1 = [[0.5, -2.0], [3.5, -2.0]];
    let dash2 = [[9.5, -2.0], [12.5, -2.0]];
    let pole = [[5.0, 5.0]];
    local
        .push_element(
            10,
            ElementClass::Boundary,
            Shape::Polyline,
            DashPhase::Solid,
            &[run(&line, false, false)],
        )
        .unwrap();
    local
        .push_element(
            20,
            ElementClass::Divider,
            Shape::Polyline,
            DashPhase::Mapped,
            &[run(&dash1, true, true), run(&dash2, true, true)],
        )
        .unwrap();
    local
        .push_element(
            30,
            ElementClass::Pole,
            Shape::Point,
            DashPhase::Solid,
            &[run(&pole, true, true)],
        )
        .unwrap();
    local
}

fn approx(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)
}

#[test]
fn known_values_of_three_elements() {
    let mut t = MapTensor::new_boxed();
    let stats = encode(&three_elements(), &BevRange::PAPER, &mut t);
    assert_eq!(stats.elements_written, 3);
    assert_eq!(stats.slots_used, 3);
    assert_eq!(stats.vectors_written, 6 + 1 + 20);
    assert_eq!((stats.cue_elements_in, stats.cue_elements_written), (2, 2));
    // Slot order: tier 1 (dashed at 2.06 m, pole at 7.07 m), then tier 2 (the line at 2 m).
    assert_eq!(
        [t.vector_count(0), t.vector_count(1), t.vector_count(2)],
        [6, 1, 20]
    );

    let dashed = t.vectors(0);
    let y = -2.0 / 15.0;
    assert!(
        approx(
            &dashed[0],
            &[0.5 / 30.0, y, 1.5 / 30.0, y, 0.5, 0.25, 1.0, 0.0]
        ),
        "{:?}",
        dashed[0]
    );
    assert!(
        approx(
            &dashed[1],
            &[1.5 / 30.0, y, 2.5 / 30.0, y, 0.5, 0.25, 0.0, 0.0]
        ),
        "{:?}",
        dashed[1]
    );
    assert!(
        approx(
            &dashed[2],
            &[2.5 / 30.0, y, 3.5 / 30.0, y, 0.5, 0.25, 0.0, 1.0]
        ),
        "{:?}",
        dashed[2]
    );
    // The gap between the dashes is no vector: the next one starts at the second dash.
    assert!(
        approx(
            &dashed[3],
            &[9.5 / 30.0, y, 10.5 / 30.0, y, 0.5, 0.25, 1.0, 0.0]
        ),
        "{:?}",
        dashed[3]
    );
    assert!(
        approx(
            &dashed[5],
            &[11.5 / 30.0, y, 12.5 / 30.0, y, 0.5, 0.25, 0.0, 1.0]
        ),
        "{:?}",
        dashed[5]
    );
    let start_flags: Vec<f32> = dashed.iter().map(|v| v[attr::START_IS_REAL]).collect();
    let end_flags: Vec<f32> = dashed.iter().map(|v| v[attr::END_IS_REAL]).collect();
    assert_eq!(start_flags, [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
    assert_eq!(end_flags, [0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);

    assert!(approx(
        &t.vectors(1)[0],
        &[
            5.0 / 30.0,
            5.0 / 15.0,
            5.0 / 30.0,
            5.0 / 15.0,
            0.0,
            1.0,
            1.0,
            1.0
        ]
    ));

    let line = t.vectors(2);
    let y = 2.0 / 15.0;
    assert!(
        approx(
            &line[0],
            &[-10.5 / 30.0, y, -9.5 / 30.0, y, 0.5, 0.0, 0.0, 0.0]
        ),
        "{:?}",
        line[0]
    );
    assert!(
        approx(
            &line[19],
            &[8.5 / 30.0, y, 9.5 / 30.0, y, 0.5, 0.0, 0.0, 0.0]
        ),
        "{:?}",
        line[19]
    );
}

#[test]
fn masks_mark_exactly_the_written_vectors() {
    let mut t = MapTensor::new_boxed();
    // A dirty tensor must come out the same as a fresh one.
    t.data[31][127] = [9.0; ATTRS];
    t.element_mask[20] = 1.0;
    t.vector_mask[5][100] = 1.0;
    encode(&three_elements(), &BevRange::PAPER, &mut t);
    let counts = [6, 1, 20];
    for e in 0..MAX_ELEMENTS {
        let n = counts.get(e).copied().unwrap_or(0);
        assert_eq!(
            t.element_mask[e],
            if n > 0 { 1.0 } else { 0.0 },
            "element {e}"
        );
        for v in 0..MAX_VECTORS {
            assert_eq!(
                t.vector_mask[e][v],
                if v < n { 1.0 } else { 0.0 },
                "element {e} vector {v}"
            );
            if v >= n {
                assert_eq!(
                    t.data[e][v], [0.0; ATTRS],
                    "padding at {e}/{v} must be zero"
                );
            }
        }
    }
    let flat = t.as_flat();
    assert_eq!(flat.data.len(), DATA_SHAPE.iter().product::<usize>());
    assert_eq!(flat.element_mask.len(), MAX_ELEMENTS);
    assert_eq!(flat.vector_mask.len(), MAX_ELEMENTS * MAX_VECTORS);
    // C order: element 1 vector 0 attribute 5 (the pole's class).
    assert_eq!(flat.data[MAX_VECTORS * ATTRS + attr::CLASS], 1.0);
    assert_eq!(flat.vector_mask[2 * MAX_VECTORS + 19], 1.0);
}

#[test]
fn normalization_maps_the_box_to_unit_square() {
    let mut local = LocalMap::new_boxed();
    let corners = [[-30.0, -15.0], [30.0, -15.0], [30.0, 15.0]];
    local
        .push_element(
            1,
            ElementClass::Crossing,
            Shape::Polygon,
            DashPhase::Solid,
            &[run(&corners, false, false)],
        )
        .unwrap();
    let mut t = MapTensor::new_boxed();
    encode(&local, &BevRange::PAPER, &mut t);
    let v = t.vectors(0);
    assert_eq!(v.len(), 60 + 30);
    assert_eq!(&v[0][..4], &[-1.0, -1.0, -29.0 / 30.0, -1.0]);
    assert_eq!(&v[59][2..4], &[1.0, -1.0]);
    assert_eq!(&v[89][2..4], &[1.0, 1.0]);
    assert_eq!(v[0][attr::SHAPE], 1.0);
    assert_eq!(v[0][attr::CLASS], 0.75);
    // An off-centre range normalizes around its own centre.
    let range = BevRange {
        x_min_m: 0.0,
        x_max_m: 40.0,
        y_min_m: -10.0,
        y_max_m: 30.0,
    };
    encode(&local, &range, &mut t);
    assert_eq!(
        &t.vectors(0)[0][..2],
        &[(-30.0 - 20.0) / 20.0, (-15.0 - 10.0) / 20.0]
    );
}

#[test]
fn invalid_range_writes_nothing() {
    let mut t = MapTensor::new_boxed();
    let range = BevRange {
        x_min_m: f64::NAN,
        ..BevRange::PAPER
    };
    let stats = encode(&three_elements(), &range, &mut t);
    assert!(stats.range_invalid);
    assert_eq!((stats.elements_written, stats.elements_dropped), (0, 3));
    assert_eq!(*t, MapTensor::zeroed());
}

#[test]
fn resampling_keeps_bends_and_drops_collinear_vertices() {
    // 10 m along x with a vertex every 0.3 m, a 2 cm wiggle, then a corner and 5 m along y.
    let mut pts: Vec<[f32; 2]> = (0..=33).map(|i| [i as f32 * 0.3, 0.0]).collect();
    pts[10][1] = 0.02;
    pts.push([10.0, 0.0]);
    pts.push([10.0, 5.0]);
    let mut local = LocalMap::new_boxed();
    local
        .push_element(
            1,
            ElementClass::Boundary,
            Shape::Polyline,
            DashPhase::Solid,
            &[run(&pts, false, false)],
        )
        .unwrap();
    let mut t = MapTensor::new_boxed();
    encode(&local, &BevRange::PAPER, &mut t);
    let v = t.vectors(0);
    assert_eq!(v.len(), 15, "10 x 1 m then 5 x 1 m");
    let corner = [10.0 / 30.0, 0.0];
    assert!(
        approx(&v[9][2..4], &corner),
        "the corner is a vector end: {:?}",
        v[9]
    );
    assert!(approx(&v[10][0..2], &corner));
    for w in v {
        let len = ((w[2] - w[0]) * 30.0).hypot((w[3] - w[1]) * 15.0);
        assert!(
            len <= MAX_VECTOR_LENGTH_M * 1.0002 && len > 0.5,
            "vector length {len}"
        );
    }
    // A bend larger than the tolerance is kept.
    let bent = [[0.0, 0.0], [5.0, 0.2], [10.0, 0.0]];
    let mut local = LocalMap::new_boxed();
    local
        .push_element(
            1,
            ElementClass::Boundary,
            Shape::Polyline,
            DashPhase::Solid,
            &[run(&bent, false, false)],
        )
        .unwrap();
    encode(&local, &BevRange::PAPER, &mut t);
    let v = t.vectors(0);
    assert_eq!(v.len(), 12, "two 5.004 m segments of 6 vectors each");
    assert!(approx(&v[5][2..4], &[5.0 / 30.0, 0.2 / 15.0]));
}

#[test]
fn long_element_is_split_and_last_slot_cut() {
    // A zigzag of 150 bent 0.9 m segments needs 150 vectors: 128 + 22.
    let zigzag: Vec<[f32; 2]> = (0..=150)
        .map(|i| [-20.0 + i as f32 * 0.2, if i % 2 == 0 { 0.0 } else { 0.88 }])
        .collect();
    let mut local = LocalMap::new_boxed();
    local
        .push_element(
            1,
            ElementClass::Boundary,
            Shape::Polyline,
            DashPhase::Solid,
            &[run(&zigzag, true, true)],
        )
        .unwrap();
    let mut t = MapTensor::new_boxed();
    let stats = encode(&local, &BevRange::PAPER, &mut t);
    assert_eq!(
        (
            stats.elements_split,
            stats.slots_used,
            stats.vectors_written
        ),
        (1, 2, 150)
    );
    assert_eq!((t.vector_count(0), t.vector_count(1)), (128, 22));
    assert_eq!(t.vectors(0)[0][attr::START_IS_REAL], 1.0);
    assert_eq!(t.vectors(0)[127][attr::END_IS_REAL], 0.0);
    assert_eq!(t.vectors(1)[21][attr::END_IS_REAL], 1.0);
    assert_eq!(
        t.vectors(1)[0][..2],
        t.vectors(0)[127][2..4],
        "the continuation starts where the cut is"
    );

    // 31 poles nearer than the zigzag take 31 slots first: the zigzag gets one slot, cut short.
    // (Poles are tier 1 and the zigzag too, by its real ends; the poles are nearer.)
    let mut local2 = LocalMap::new_boxed();
    for i in 0..31 {
        local2
            .push_element(
                100 + i,
                ElementClass::Pole,
                Shape::Point,
                DashPhase::Solid,
                &[run(&[[0.0, 0.0]], true, true)],
            )
            .unwrap();
    }
    local2
        .push_element(
            1000,
            ElementClass::Boundary,
            Shape::Polyline,
            DashPhase::Solid,
            &[run(&zigzag, true, true)],
        )
        .unwrap();
    let stats = encode(&local2, &BevRange::PAPER, &mut t);
    assert_eq!(
        (
            stats.elements_partial,
            stats.vectors_dropped,
            stats.slots_used
        ),
        (1, 22, 32)
    );
}

/// 50 elements: 40 boundaries near the vehicle, 10 cues farther away. All cues must survive.
#[test]
fn fifty_elements_keep_cues_then_nearest() {
    let mut local = LocalMap::new_boxed();
    let mut expected_cues = Vec::new();
    for i in 0..40i64 {
        let y = 1.0 + i as f32 * 0.3;
        let pts = [[-5.0, y], [5.0, y]];
        local
            .push_element(
                i,
                ElementClass::Boundary,
                Shape::Polyline,
                DashPhase::Solid,
                &[run(&pts, false, false)],
            )
            .unwrap();
    }
    for i in 0..10i64 {
        let x = 20.0 + i as f32;
        let id = 1000 + i;
        match i % 4 {
            0 => local.push_element(
                id,
                ElementClass::StopLine,
                Shape::Polyline,
                DashPhase::Solid,
                &[run(&[[x, -2.0], [x, 2.0]], true, true)],
            ),
            1 => local.push_element(
                id,
                ElementClass::Pole,
                Shape::Point,
                DashPhase::Solid,
                &[run(&[[x, 0.0]], true, true)],
            ),
            2 => local.push_element(
                id,
                ElementClass::Crossing,
                Shape::Polygon,
                DashPhase::Solid,
                &[run(
                    &[[x, -3.0], [x + 0.5, -3.0], [x + 0.5, 3.0], [x, -3.0]],
                    false,
                    false,
                )],
            ),
            _ => local.push_element(
                id,
                ElementClass::Divider,
                Shape::Polyline,
                DashPhase::Mapped,
                &[run(&[[x, 0.0], [x + 2.0, 0.0]], true, false)],
            ),
        }
        .unwrap();
        expected_cues.push(x);
    }
    let mut t = MapTensor::new_boxed();
    let stats = encode(&local, &BevRange::PAPER, &mut t);
    assert_eq!(stats.elements_in, 50);
    assert_eq!(
        (stats.cue_elements_in, stats.cue_elements_written),
        (10, 10)
    );
    assert_eq!(
        (
            stats.elements_written,
            stats.elements_dropped,
            stats.slots_used
        ),
        (32, 18, 32)
    );
    // Slots 0..10: the cues, nearest first.
    for (slot, x) in expected_cues.iter().enumerate() {
        let v = t.vectors(slot);
        let nearest = v
            .iter()
            .map(|w| w[0].min(w[2]) * 30.0)
            .fold(f32::INFINITY, f32::min);
        assert!(
            (nearest - x).abs() < 1e-4,
            "slot {slot}: nearest x {nearest}, expected {x}"
        );
    }
    // Slots 10..32: the 22 boundaries nearest the vehicle, in order of lateral offset.
    for slot in 10..32 {
        let y = t.vectors(slot)[0][1] * 15.0;
        let expected = 1.0 + (slot - 10) as f32 * 0.3;
        assert!(
            (y - expected).abs() < 1e-4,
            "slot {slot}: y {y}, expected {expected}"
        );
    }
}

#[test]
fn encoding_is_deterministic_and_order_independent() {
    let mut elements: Vec<(i64, ElementClass, Vec<[f32; 2]>)> = (0..60)
        .map(|i| {
            let a = i as f32 * 0.37;
            // Pairs of elements share a distance: the id must break the tie.
            let r = 3.0 + (i / 2) as f32;
            (
                i,
                ElementClass::ALL[(i % 5) as usize],
                vec![
                    [r * a.cos(), r * a.sin()],
                    [r * a.cos() + 0.7, r * a.sin() + 0.7],
                ],
            )
        })
        .collect();
    let build = |elements: &[(i64, ElementClass, Vec<[f32; 2]>)]| {
        let mut local = LocalMap::new_boxed();
        for (id, class, pts) in elements {
            local
                .push_element(
                    *id,
                    *class,
                    Shape::Polyline,
                    DashPhase::Solid,
                    &[run(pts, false, false)],
                )
                .unwrap();
        }
        let mut t = MapTensor::new_boxed();
        let stats = encode(&local, &BevRange::PAPER, &mut t);
        (t, stats)
    };
    let (a, sa) = build(&elements);
    let (b, sb) = build(&elements);
    let bits = |t: &MapTensor| {
        t.as_flat()
            .data
            .iter()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(sa, sb);
    elements.shuffle(&mut ChaCha8Rng::seed_from_u64(5));
    let (c, _) = build(&elements);
    assert_eq!(bits(&a), bits(&c), "input order must not matter");
    assert_eq!(a.element_mask, c.element_mask);
}

/// A query at a pose shifted (or turned) in the vehicle frame moves every encoded point by
/// exactly the inverse motion.
#[test]
fn perturbed_pose_shifts_the_encoding() {
    let world_from_a = Isometry2::new(Vector2::new(1200.0, -340.0), 0.7);
    let to_world = |pts: &[[f64; 2]]| -> Vec<[f64; 2]> {
        pts.iter()
            .map(|p| world_from_a.transform_point(&Point2::new(p[0], p[1])))
            .map(|p| [p.x, p.y])
            .collect()
    };
    // Vehicle-frame geometry at pose A, all well inside the box at both poses.
    let stop = to_world(&[[3.1, -3.3], [3.1, 3.3]]);
    // Distances to the vehicle differ enough that the slot order survives every perturbation.
    let dash1 = to_world(&[[-24.2, -1.8], [-21.2, -1.8]]);
    let dash2 = to_world(&[[-15.2, -1.8], [-12.2, -1.8]]);
    let pole = to_world(&[[20.3, 6.2]]);
    let curb = to_world(&[[-20.3, 5.6], [-4.1, 5.8], [10.37, 7.1], [19.6, 9.3]]);
    let mut stop_el = element(1, ElementClass::StopLine, Shape::Polyline, &[&stop]);
    stop_el.ends_are_real = true;
    let mut dash_el = element(2, ElementClass::Divider, Shape::Polyline, &[&dash1, &dash2]);
    dash_el.ends_are_real = true;
    dash_el.dash = DashPhase::Mapped;
    let c = CompiledMap::from_map(&map(vec![
        stop_el,
        dash_el,
        element(3, ElementClass::Pole, Shape::Point, &[&pole]),
        element(4, ElementClass::Boundary, Shape::Polyline, &[&curb]),
    ]))
    .unwrap();

    let mut local = LocalMap::new_boxed();
    let mut ta = MapTensor::new_boxed();
    let mut tb = MapTensor::new_boxed();
    c.query(&world_from_a, &BevRange::PAPER, &mut local)
        .unwrap();
    let sa = encode(&local, &BevRange::PAPER, &mut ta);
    assert_eq!(sa.elements_written, 4);

    for (dx, dy, dyaw_deg) in [
        (1.7, -0.6, 0.0),
        (-2.0, 1.0, 0.0),
        (0.0, 0.0, 2.0),
        (-1.3, 0.8, -2.0),
    ] {
        let a_from_b = Isometry2::new(Vector2::new(dx, dy), f64::to_radians(dyaw_deg));
        let b_from_a = a_from_b.inverse();
        c.query(&(world_from_a * a_from_b), &BevRange::PAPER, &mut local)
            .unwrap();
        encode(&local, &BevRange::PAPER, &mut tb);
        assert_eq!(ta.element_mask, tb.element_mask);
        assert!(
            ta.vector_mask == tb.vector_mask,
            "same vectors at ({dx}, {dy}, {dyaw_deg}): {ta:?} vs {tb:?}"
        );
        for e in 0..MAX_ELEMENTS {
            for (va, vb) in ta.vectors(e).iter().zip(tb.vectors(e)) {
                for k in [0, 2] {
                    let p = b_from_a.transform_point(&Point2::new(
                        f64::from(va[k]) * 30.0,
                        f64::from(va[k + 1]) * 15.0,
                    ));
                    let (ex, ey) = ((p.x / 30.0) as f32, (p.y / 15.0) as f32);
                    assert!(
                        (vb[k] - ex).abs() < 1e-5 && (vb[k + 1] - ey).abs() < 1e-5,
                        "element {e}: {vb:?} vs ({ex}, {ey})"
                    );
                }
                assert_eq!(va[4..], vb[4..], "codes and flags unchanged");
            }
        }
    }
}

/// Encoding into borrowed flat buffers (as the localizer does, into the head's inputs) writes
/// exactly what encoding into a MapTensor writes, over stale contents; buffers of another
/// layout are refused.
#[test]
fn encode_into_flat_buffers_equals_encode() {
    let mut t = MapTensor::new_boxed();
    let stats = encode(&three_elements(), &BevRange::PAPER, &mut t);
    let n_data: usize = DATA_SHAPE.iter().product();
    let (mut data, mut em, mut vm) = (
        vec![7.0f32; n_data],
        vec![7.0f32; MAX_ELEMENTS],
        vec![7.0f32; MAX_ELEMENTS * MAX_VECTORS],
    );
    let view = MapTensorMut::from_flat(&mut data, &mut em, &mut vm).unwrap();
    assert_eq!(
        encode_into(&three_elements(), &BevRange::PAPER, view),
        stats
    );
    let flat = t.as_flat();
    assert_eq!(
        (&data[..], &em[..], &vm[..]),
        (flat.data, flat.element_mask, flat.vector_mask)
    );
    assert!(MapTensorMut::from_flat(&mut data[1..], &mut em, &mut vm).is_none());
    assert!(MapTensorMut::from_flat(&mut data, &mut em[1..], &mut vm).is_none());
    let mut short = vec![0.0f32; MAX_ELEMENTS * MAX_VECTORS - MAX_VECTORS];
    assert!(MapTensorMut::from_flat(&mut data, &mut em, &mut short).is_none());
}
