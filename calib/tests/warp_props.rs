//! Properties of the warp tables over random extrinsics (calib/src/warp.rs): each camera's
//! four taps are all zero (the cell is outside its top view) or non-negative weights summing
//! to one that point into that camera's own top view; the coverage is the number of cameras
//! covering a cell, at least one; and a camera's taps depend on that camera alone, so swapping
//! two cameras swaps their blocks bit for bit. (The Python reference is checked bit for bit on
//! random rigs by model/scripts/check_warp_random.py, which needs numpy.)

use std::f64::consts::PI;

use bevloc_calib::warp::CORNERS;
use bevloc_calib::{WarpSpec, WarpTables, warp_tables_from_poses};
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

/// An OpenCV camera (x right, y down, z forward) on a car: anywhere within 3 m of the rear
/// axle, 0.5 to 3 m up, any heading, up to 12 deg below the horizon, rolled up to 5 deg.
fn camera() -> impl Strategy<Value = Isometry3<f64>> {
    (
        -1.0f64..3.0,
        -1.5f64..1.5,
        0.5f64..3.0,
        -PI..PI,
        0.0f64..12f64.to_radians(),
        -5f64.to_radians()..5f64.to_radians(),
    )
        .prop_map(|(x, y, z, yaw, pitch, roll)| {
            // Camera to a vehicle-aligned optical frame (z forward = vehicle x), then roll about
            // the optical axis, pitch down about vehicle y, heading about vehicle z.
            let optical = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
                0.0, 0.0, 1.0, //
                -1.0, 0.0, 0.0, //
                0.0, -1.0, 0.0,
            ));
            let r = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
                * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch)
                * optical
                * Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
            Isometry3::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_rotation_matrix(&r),
            )
        })
}

fn tables(poses: &[Isometry3<f64>]) -> WarpTables {
    let named: Vec<(&str, Isometry3<f64>)> = poses.iter().map(|p| ("random", *p)).collect();
    warp_tables_from_poses(&named, &WarpSpec::EDGE).expect("a camera looking below the horizon")
}

proptest! {
    // A fixed seed: the same rigs on every run (change it to explore further).
    #![proptest_config(ProptestConfig {
        cases: 64,
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261221),
        ..ProptestConfig::default()
    })]

    #[test]
    fn taps_are_empty_or_a_partition_of_one_into_the_cameras_own_view(
        poses in prop::collection::vec(camera(), 1..=6)
    ) {
        let t = tables(&poses);
        let spec = WarpSpec::EDGE;
        let per_view = (spec.topview_rows().unwrap() * spec.topview_cols().unwrap()) as i64;
        for cell in 0..t.n_cells {
            let mut covering = 0;
            for k in 0..t.n_cams {
                let w: Vec<f32> = (0..CORNERS).map(|q| t.weight[t.offset(k, q, cell)]).collect();
                prop_assert!(w.iter().all(|&x| x >= 0.0), "camera {k} cell {cell}: {w:?}");
                let sum: f32 = w.iter().sum();
                if sum == 0.0 {
                    continue;
                }
                covering += 1;
                prop_assert!((sum - 1.0).abs() < 1e-5, "camera {k} cell {cell}: {w:?} sums to {sum}");
                for q in 0..CORNERS {
                    let i = t.index[t.offset(k, q, cell)];
                    prop_assert!(
                        (k as i64 * per_view..(k as i64 + 1) * per_view).contains(&i),
                        "camera {k} cell {cell} corner {q}: index {i} outside its view"
                    );
                }
            }
            prop_assert_eq!(t.coverage[cell], covering.max(1) as f32, "cell {}", cell);
        }
    }

    #[test]
    fn swapping_two_cameras_swaps_their_blocks_bit_for_bit(
        a in camera(), b in camera(), c in camera()
    ) {
        let t = tables(&[a, b, c]);
        let s = tables(&[c, b, a]);
        let spec = WarpSpec::EDGE;
        let per_view = (spec.topview_rows().unwrap() * spec.topview_cols().unwrap()) as i64;
        prop_assert_eq!(&t.coverage, &s.coverage);
        for (k, j) in [(0, 2), (1, 1), (2, 0)] {
            for q in 0..CORNERS {
                for cell in 0..t.n_cells {
                    let (wt, ws) = (t.weight[t.offset(k, q, cell)], s.weight[s.offset(j, q, cell)]);
                    prop_assert_eq!(wt.to_bits(), ws.to_bits());
                    if wt > 0.0 {
                        let shift = (j as i64 - k as i64) * per_view;
                        prop_assert_eq!(t.index[t.offset(k, q, cell)] + shift, s.index[s.offset(j, q, cell)]);
                    }
                }
            }
        }
    }
}
