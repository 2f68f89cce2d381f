use bevloc_calib::Rig;
use bevloc_preprocess::PreprocessSpec;
use nalgebra::{Isometry2, Point2, Vector2};

use super::*;
use crate::dataset::model_camera;
use crate::scene::test_maps::straight_road;

/// The shipped rig's cameras at model input.
fn visibility() -> Visibility {
    let rig = Rig::default_six();
    let cams = rig
        .cameras
        .iter()
        .map(|c| model_camera(c, &PreprocessSpec::EDGE_1600X900))
        .collect();
    Visibility::new(cams)
}

fn oracle() -> Oracle {
    Oracle::new(&visibility(), OracleSearch::PAPER)
}

fn eastbound(x: f64) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(x, -1.75), 0.0)
}

#[test]
fn visibility_is_fine_near_and_coarse_far() {
    let vis = visibility();
    // Beside the car the side cameras resolve the ground; 25 m ahead the front
    // camera's depth direction is far coarser than 3 px/m.
    assert!(vis.px_per_m(&Point2::new(0.0, 8.0)) > 6.0);
    assert_eq!(
        vis.px_per_m(&Point2::new(0.0, 3.0)),
        0.0,
        "under the side cameras' crop"
    );
    assert!(!vis.resolves(&Point2::new(25.0, 0.0)));
    // The crop's bottom row meets the ground about 6.3 m ahead of the rear axle.
    assert!(!vis.resolves(&Point2::new(5.0, 0.0)));
    assert!(vis.resolves(&Point2::new(9.0, 0.0)));
}

#[test]
fn a_solid_line_fixes_lateral_and_yaw_but_not_longitudinal() {
    let map = straight_road();
    let scene = Scene::new(&map);
    // The stop line at x = 50 is 28 m ahead: out of what the cameras resolve.
    let r = oracle().at(&scene, &eastbound(22.0));
    assert_eq!(r.best_mismatch, 0, "the truth matches itself");
    assert!(r.observed_paint_cells > 100, "{r:?}");
    let [lat, lon, yaw] = r.within(&OracleTolerance::TARGETS);
    assert!(lat && yaw, "{r:?}");
    assert!(!lon, "a solid line cannot fix the position along it: {r:?}");
    assert!(r.worst_longitudinal_m > 1.9, "{r:?}");
}

#[test]
fn a_stop_line_in_view_fixes_longitudinal() {
    let map = straight_road();
    let scene = Scene::new(&map);
    // The stop line 9 m ahead, in the front camera's resolved strip.
    let r = oracle().at(&scene, &eastbound(41.0));
    assert_eq!(r.best_mismatch, 0);
    assert_eq!(r.within(&OracleTolerance::TARGETS), [true; 3], "{r:?}");
    assert_eq!(r.ties, 1, "{r:?}");
}

#[test]
fn hypotheses_span_the_deviation_with_the_truth_first() {
    let o = oracle();
    let h = &o.hypotheses;
    assert_eq!(h.len(), 41 * 21 * 17);
    assert_eq!(h[0], [0.0, 0.0, 0.0]);
    let max = |a: usize| h.iter().map(|v| v[a].abs()).fold(0.0, f64::max);
    assert!((max(0) - 2.0).abs() < 1e-9 && (max(1) - 1.0).abs() < 1e-9);
    assert!((max(2) - 2f64.to_radians()).abs() < 1e-9);
}
