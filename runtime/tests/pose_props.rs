//! Properties of the SE(2) algebra over generated poses (runtime/src/pose.rs): composing with
//! the relative pose gives the other pose back, a pose is zero away from itself, the relative
//! pose inverts when the two swap, and a pose survives the trip through the isometry with its
//! yaw wrapped into (-pi, pi].

use std::f64::consts::PI;

use bevloc_runtime::{Pose2, isometry, pose2, refine, relative};
use proptest::prelude::*;

/// Poses over a city-sized map and every heading, some well outside (-pi, pi].
fn pose() -> impl Strategy<Value = Pose2> {
    (-5e3f64..5e3, -5e3f64..5e3, -4.0 * PI..4.0 * PI).prop_map(|(x, y, yaw)| Pose2::new(x, y, yaw))
}

/// The same angle, up to a whole turn.
fn same_angle(a: f64, b: f64) -> bool {
    let d = (a - b).rem_euclid(2.0 * PI);
    d.min(2.0 * PI - d) < 1e-9
}

fn close(a: Pose2, b: Pose2) -> bool {
    (a.x_m - b.x_m).abs() < 1e-8 && (a.y_m - b.y_m).abs() < 1e-8 && same_angle(a.yaw_rad, b.yaw_rad)
}

proptest! {
    // A fixed seed: the same cases on every run, so CI cannot be flaky; change the seed to
    // explore further.
    #![proptest_config(ProptestConfig {
        cases: 2000,
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261220),
        ..ProptestConfig::default()
    })]

    #[test]
    fn refining_by_the_relative_pose_reaches_the_other(a in pose(), b in pose()) {
        let d = relative(a, b);
        prop_assert!(close(pose2(&refine(&isometry(a), d)), b), "{a:?} + {d:?} is not {b:?}");
    }

    #[test]
    fn a_pose_is_zero_away_from_itself(a in pose()) {
        let d = relative(a, a);
        prop_assert!(d[0].abs() < 1e-9 && d[1].abs() < 1e-9 && same_angle(d[2], 0.0), "{d:?}");
    }

    #[test]
    fn swapping_the_poses_inverts_the_relative_pose(a in pose(), b in pose()) {
        let ab = isometry(Pose2::from_array(relative(a, b)));
        let ba = isometry(Pose2::from_array(relative(b, a)));
        prop_assert!(close(pose2(&(ab * ba)), Pose2::new(0.0, 0.0, 0.0)));
    }

    #[test]
    fn a_pose_round_trips_through_its_isometry(a in pose()) {
        let back = pose2(&isometry(a));
        prop_assert!(close(back, a));
        prop_assert!(back.yaw_rad > -PI - 1e-12 && back.yaw_rad <= PI + 1e-12, "{}", back.yaw_rad);
    }
}
