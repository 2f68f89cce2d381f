//! SE(2) pose algebra and the runtime's output.
//!
//! Frames: map x east, y north; vehicle x forward, y left (ISO 8855); yaw counter-clockwise,
//! radians. The network predicts `init_from_true` in the initial vehicle frame, so the refined
//! pose is `world_from_true = world_from_init * init_from_true`.

use nalgebra::{Isometry2, Vector2};
use serde::Serialize;

/// A pose from (x m, y m, yaw rad).
pub fn from_xyyaw(p: [f64; 3]) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(p[0], p[1]), p[2])
}

/// (x m, y m, yaw rad in (-pi, pi]) of a pose.
pub fn to_xyyaw(p: &Isometry2<f64>) -> [f64; 3] {
    [p.translation.x, p.translation.y, p.rotation.angle()]
}

/// `initial ⊕ delta`: the refined pose.
pub fn refine(world_from_init: &Isometry2<f64>, init_from_true: [f64; 3]) -> Isometry2<f64> {
    world_from_init * from_xyyaw(init_from_true)
}

/// The error of `estimate` against `truth` in the true vehicle frame: (longitudinal m along
/// vehicle x, lateral m along vehicle y, yaw rad).
pub fn error_in_vehicle(estimate: &Isometry2<f64>, truth: &Isometry2<f64>) -> [f64; 3] {
    let e = truth.inverse() * estimate;
    to_xyyaw(&e)
}

/// How far the estimate can be trusted (defined in `bevloc-core`).
pub use bevloc_core::{CameraFault, CameraFaultAt, Status};

/// Where a step's time went, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Latency {
    /// Decode, crop and resize of every camera (both cores, wall time).
    pub preprocess_ms: f64,
    /// The trunk of every camera (both cores, wall time).
    pub trunk_ms: f64,
    /// Map query and encoding.
    pub map_ms: f64,
    /// The head: view graph, view fusion and head graph.
    pub head_ms: f64,
    /// Of `head_ms`: the view graph (the cameras' View Relation maps).
    pub view_ms: f64,
    /// Of `head_ms`: the view fusion (Rust).
    pub fusion_ms: f64,
    /// The whole step.
    pub total_ms: f64,
}

/// Most cameras a step reports on.
pub use bevloc_core::MAX_CAMS;

/// The refined pose of one frame set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseEstimate {
    /// The frame set's stamp, nanoseconds.
    pub stamp_ns: u64,
    /// Refined pose in the map frame: metres, metres, radians.
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    /// The network's `init_from_true` (dx m, dy m, dyaw rad); zero when unconstrained.
    pub delta: [f64; 3],
    /// The network's per-axis one-sigma of `delta` (x m, y m, yaw rad, in the vehicle frame
    /// of the initial pose), per frame; `None` when the bundle's head has no sigma output or
    /// the estimate is unconstrained (nothing was inferred).
    pub sigma: Option<[f64; 3]>,
    pub status: Status,
    /// Cameras (rig indices) that gave no usable frame.
    pub missing_cameras: heapless::Vec<u8, MAX_CAMS>,
    /// Why each of `missing_cameras` gave none, in the same order.
    pub camera_faults: heapless::Vec<CameraFaultAt, MAX_CAMS>,
    /// Map elements in range of the initial pose.
    pub map_elements: u32,
    pub latency: Latency,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn refine_composes_in_the_initial_vehicle_frame() {
        // Facing north (yaw 90 deg), one metre forward is one metre north.
        let init = from_xyyaw([10.0, 20.0, FRAC_PI_2]);
        let p = to_xyyaw(&refine(&init, [1.0, 0.0, 0.0]));
        assert!((p[0] - 10.0).abs() < 1e-12 && (p[1] - 21.0).abs() < 1e-12);
        // One metre left of a north-facing car is one metre west.
        let p = to_xyyaw(&refine(&init, [0.0, 1.0, 0.1]));
        assert!((p[0] - 9.0).abs() < 1e-12 && (p[1] - 20.0).abs() < 1e-12);
        assert!((p[2] - (FRAC_PI_2 + 0.1)).abs() < 1e-12);
    }

    #[test]
    fn errors_are_longitudinal_then_lateral_in_the_true_frame() {
        let truth = from_xyyaw([0.0, 0.0, FRAC_PI_2]);
        // 0.5 m north of a north-facing car: longitudinal +0.5; 0.2 m east: lateral -0.2.
        let est = from_xyyaw([0.2, 0.5, FRAC_PI_2 + 0.01]);
        let e = error_in_vehicle(&est, &truth);
        assert!(
            (e[0] - 0.5).abs() < 1e-12 && (e[1] + 0.2).abs() < 1e-12,
            "{e:?}"
        );
        assert!((e[2] - 0.01).abs() < 1e-12);
    }

    #[test]
    fn yaw_wraps_into_minus_pi_pi() {
        let p = to_xyyaw(&refine(&from_xyyaw([0.0, 0.0, 3.1]), [0.0, 0.0, 0.1]));
        assert!(p[2] < 0.0 && (p[2] - (3.2 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
    }
}
