//! SE(2) pose algebra and the runtime's output.
//!
//! Frames: map x east, y north; vehicle x forward, y left (ISO 8855); yaw counter-clockwise,
//! radians. The network predicts `init_from_true` in the initial vehicle frame, so the refined
//! pose is `world_from_true = world_from_init * init_from_true`.
//!
//! Poses travel from source to sink as [`Pose2`] (`world_from_vehicle`, plain data from
//! `bevloc-core`); the algebra converts to nalgebra's `Isometry2` here and nowhere else.

pub use bevloc_core::Pose2;
use nalgebra::{Isometry2, Vector2};
use serde::Serialize;

/// The isometry of a pose, for the algebra.
pub fn isometry(p: Pose2) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(p.x_m, p.y_m), p.yaw_rad)
}

/// The pose of an isometry (yaw in (-pi, pi]).
pub fn pose2(p: &Isometry2<f64>) -> Pose2 {
    Pose2::new(p.translation.x, p.translation.y, p.rotation.angle())
}

/// `initial ⊕ delta`: the refined pose.
pub fn refine(world_from_init: &Isometry2<f64>, init_from_true: [f64; 3]) -> Isometry2<f64> {
    world_from_init * isometry(Pose2::from_array(init_from_true))
}

/// `truth⁻¹ ∘ estimate`: where `estimate` lies in the vehicle frame of `truth`, as
/// `[x m, y m, yaw rad]` (for the initial pose against the truth: the delta the network should
/// predict).
pub fn relative(truth: Pose2, estimate: Pose2) -> [f64; 3] {
    pose2(&(isometry(truth).inverse() * isometry(estimate))).to_array()
}

/// The error of `estimate` against `truth` in the true vehicle frame: (longitudinal m along
/// vehicle x, lateral m along vehicle y, yaw rad).
pub fn error_in_vehicle(estimate: Pose2, truth: Pose2) -> [f64; 3] {
    relative(truth, estimate)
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
    /// The refined pose in the map frame.
    pub world_from_vehicle: Pose2,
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
        let init = isometry(Pose2::new(10.0, 20.0, FRAC_PI_2));
        let p = pose2(&refine(&init, [1.0, 0.0, 0.0]));
        assert!((p.x_m - 10.0).abs() < 1e-12 && (p.y_m - 21.0).abs() < 1e-12);
        // One metre left of a north-facing car is one metre west.
        let p = pose2(&refine(&init, [0.0, 1.0, 0.1]));
        assert!((p.x_m - 9.0).abs() < 1e-12 && (p.y_m - 20.0).abs() < 1e-12);
        assert!((p.yaw_rad - (FRAC_PI_2 + 0.1)).abs() < 1e-12);
    }

    #[test]
    fn errors_are_longitudinal_then_lateral_in_the_true_frame() {
        let truth = Pose2::new(0.0, 0.0, FRAC_PI_2);
        // 0.5 m north of a north-facing car: longitudinal +0.5; 0.2 m east: lateral -0.2.
        let est = Pose2::new(0.2, 0.5, FRAC_PI_2 + 0.01);
        let e = error_in_vehicle(est, truth);
        assert!(
            (e[0] - 0.5).abs() < 1e-12 && (e[1] + 0.2).abs() < 1e-12,
            "{e:?}"
        );
        assert!((e[2] - 0.01).abs() < 1e-12);
    }

    #[test]
    fn yaw_wraps_into_minus_pi_pi() {
        let p = pose2(&refine(
            &isometry(Pose2::new(0.0, 0.0, 3.1)),
            [0.0, 0.0, 0.1],
        ))
        .yaw_rad;
        assert!(p < 0.0 && (p - (3.2 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
    }
}
