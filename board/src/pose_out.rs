//! What `bevloc run` sends per frame set: the fields of ROS 2
//! `geometry_msgs/PoseWithCovarianceStamped` (header with the images' stamp and the frame id,
//! pose, 6x6 covariance) plus bevloc's own (status, Δ, latency), as one JSON object. Every
//! set gives one record, faults included; where records go is [`crate::output`].

use bevloc_runtime::{CameraFaultAt, Latency, Pose2, PoseEstimate, Status};
use serde::Serialize;

use crate::profile::{OutputProfile, Sigma};

/// `builtin_interfaces/Time`.
#[derive(Debug, Serialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Time {
        Time {
            // ROS 2 stamps are int32 seconds: a monotonic camera clock is far inside that.
            sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Serialize)]
pub struct Header<'a> {
    pub stamp: Time,
    pub frame_id: &'a str,
}

#[derive(Debug, Serialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Serialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Debug, Serialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// `geometry_msgs/PoseWithCovariance`: covariance row-major over (x, y, z, rot x, rot y, rot z).
#[derive(Debug, Serialize)]
pub struct PoseWithCovariance<'a> {
    pub pose: Pose,
    pub covariance: &'a [f64],
}

/// The set's outcome beyond the ROS fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Ok,
    Degraded,
    Unconstrained,
    /// The initial pose was too old: the set was not localized.
    StaleInitial,
    /// No initial pose yet.
    NoInitial,
    /// The set could not be captured or localized (see `error`).
    Error,
}

impl From<Status> for Outcome {
    fn from(s: Status) -> Outcome {
        match s {
            Status::Ok => Outcome::Ok,
            Status::Degraded => Outcome::Degraded,
            Status::Unconstrained => Outcome::Unconstrained,
        }
    }
}

#[derive(Debug, Serialize)]
pub struct Extras<'a> {
    /// The set's index since start.
    pub set: u64,
    pub status: Outcome,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial: Option<[f64; 3]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delta: Option<[f64; 3]>,
    #[serde(skip_serializing_if = "<[u8]>::is_empty")]
    pub missing_cameras: &'a [u8],
    /// Why each missing camera gave no features (`no_frame`, `decode`, `resize`,
    /// `inference`), as data rather than only a log line.
    #[serde(skip_serializing_if = "<[CameraFaultAt]>::is_empty")]
    pub camera_faults: &'a [CameraFaultAt],
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map_elements: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_age_ms: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency: Option<Latency>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<&'a str>,
    /// Allocations the loop made since the previous record (capture, step, output; every
    /// thread), when the binary counts them (`bevloc` does: `alloc_count`). Constant from
    /// set to set in steady state: the allocation bound, visible in the field.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub allocations: Option<u64>,
}

/// One output record. Faults carry no `pose`.
#[derive(Debug, Serialize)]
pub struct Record<'a> {
    pub header: Header<'a>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose: Option<PoseWithCovariance<'a>>,
    pub bevloc: Extras<'a>,
}

/// Variance given to what a planar localizer does not observe (z, roll, pitch): large, so a
/// fusing consumer ignores those axes.
pub const UNOBSERVED_VARIANCE: f64 = 1e6;

/// The 6x6 covariance of a pose at `yaw` whose errors have the vehicle-frame sigmas `s`: the
/// longitudinal/lateral block rotated into the map frame.
pub fn covariance(s: &Sigma, yaw: f64) -> [f64; 36] {
    covariance_of([s.longitudinal_m, s.lateral_m, s.yaw_deg.to_radians()], yaw)
}

/// [`covariance`] from one-sigmas (x m, y m, yaw rad) in a vehicle frame at `yaw`.
pub fn covariance_of(s: [f64; 3], yaw: f64) -> [f64; 36] {
    let (sin, cos) = yaw.sin_cos();
    let (a, b) = (s[0].powi(2), s[1].powi(2));
    let mut c = [0.0; 36];
    c[0] = cos * cos * a + sin * sin * b; // xx
    c[1] = cos * sin * (a - b); // xy
    c[6] = c[1]; // yx
    c[7] = sin * sin * a + cos * cos * b; // yy
    c[14] = UNOBSERVED_VARIANCE;
    c[21] = UNOBSERVED_VARIANCE;
    c[28] = UNOBSERVED_VARIANCE;
    c[35] = s[2].powi(2);
    c
}

/// The covariance of a localized set that started from `initial` (x, y, yaw rad).
///
/// A refined pose takes the network's own per-frame sigma when the bundle's head gives one;
/// it is the sigma of `delta`, which is expressed in the initial vehicle frame, so its x/y
/// block turns with the initial yaw (refined position = initial position + R(initial yaw)
/// delta). Without it, the profile's `output.sigma`, constants measured in the true vehicle
/// frame, turn with the refined yaw. An unconstrained pose is the initial one passed through:
/// it has the initial pose's error (`output.initial_sigma`).
pub fn pose_covariance(out: &OutputProfile, initial: Pose2, est: &PoseEstimate) -> [f64; 36] {
    let yaw = est.world_from_vehicle.yaw_rad;
    match (est.status, est.sigma) {
        (Status::Unconstrained, _) => covariance(&out.initial_sigma, yaw),
        (Status::Ok | Status::Degraded, Some(s)) => covariance_of(s, initial.yaw_rad),
        (Status::Ok | Status::Degraded, None) => covariance(&out.sigma, yaw),
    }
}

/// The record of a localized set. `initial` is the pose it started from. The ROS message
/// shapes (position, quaternion) exist only here, at the edge.
pub fn pose_record<'a>(
    out: &'a OutputProfile,
    set: u64,
    initial: Pose2,
    est: &'a PoseEstimate,
    cov: &'a mut [f64; 36],
) -> Record<'a> {
    *cov = pose_covariance(out, initial, est);
    let p = est.world_from_vehicle;
    let half = p.yaw_rad / 2.0;
    Record {
        header: Header {
            stamp: Time::from_ns(est.stamp_ns),
            frame_id: &out.frame_id,
        },
        pose: Some(PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: p.x_m,
                    y: p.y_m,
                    z: 0.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: half.sin(),
                    w: half.cos(),
                },
            },
            covariance: &cov[..],
        }),
        bevloc: Extras {
            set,
            status: est.status.into(),
            initial: Some(initial.to_array()),
            delta: Some(est.delta),
            missing_cameras: &est.missing_cameras,
            camera_faults: &est.camera_faults,
            map_elements: Some(est.map_elements),
            initial_age_ms: None,
            latency: Some(est.latency),
            error: None,
            allocations: None,
        },
    }
}

/// The record of a set that was not localized.
pub fn fault_record<'a>(
    out: &'a OutputProfile,
    set: u64,
    stamp_ns: u64,
    status: Outcome,
    initial_age_ms: Option<f64>,
    error: &'a str,
) -> Record<'a> {
    Record {
        header: Header {
            stamp: Time::from_ns(stamp_ns),
            frame_id: &out.frame_id,
        },
        pose: None,
        bevloc: Extras {
            set,
            status,
            initial: None,
            delta: None,
            missing_cameras: &[],
            camera_faults: &[],
            map_elements: None,
            initial_age_ms,
            latency: None,
            error: Some(error),
            allocations: None,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevloc_runtime::CameraFault;

    #[test]
    fn the_covariance_turns_with_the_car() {
        let s = Sigma {
            longitudinal_m: 2.0,
            lateral_m: 1.0,
            yaw_deg: 1.0,
        };
        // Facing east: longitudinal is map x.
        let c = covariance(&s, 0.0);
        assert!((c[0] - 4.0).abs() < 1e-12 && (c[7] - 1.0).abs() < 1e-12 && c[1].abs() < 1e-12);
        // Facing north: longitudinal is map y.
        let c = covariance(&s, std::f64::consts::FRAC_PI_2);
        assert!((c[0] - 1.0).abs() < 1e-12 && (c[7] - 4.0).abs() < 1e-12 && c[1].abs() < 1e-12);
        // At 45 degrees the axes correlate; the trace is kept.
        let c = covariance(&s, std::f64::consts::FRAC_PI_4);
        assert!((c[1] - 1.5).abs() < 1e-12 && (c[0] + c[7] - 5.0).abs() < 1e-12);
        assert_eq!(c[1], c[6]);
        assert!((c[35] - 1f64.to_radians().powi(2)).abs() < 1e-15);
    }

    #[test]
    fn a_pose_record_has_the_ros_fields() {
        let out = OutputProfile::default();
        let est = PoseEstimate {
            stamp_ns: 3_250_000_000,
            world_from_vehicle: Pose2::new(1.0, 2.0, std::f64::consts::PI),
            delta: [0.1, 0.2, 0.0],
            sigma: None,
            status: Status::Degraded,
            missing_cameras: heapless::Vec::from_slice(&[4]).unwrap(),
            camera_faults: heapless::Vec::from_slice(&[CameraFaultAt {
                camera: 4,
                fault: CameraFault::Decode,
            }])
            .unwrap(),
            map_elements: 12,
            latency: Latency::default(),
        };
        let mut cov = [0.0; 36];
        let r = pose_record(&out, 7, Pose2::new(1.0, 2.0, 3.0), &est, &mut cov);
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["header"]["stamp"]["sec"], 3);
        assert_eq!(v["header"]["stamp"]["nanosec"], 250_000_000);
        assert_eq!(v["header"]["frame_id"], "map");
        assert!((v["pose"]["pose"]["orientation"]["z"].as_f64().unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(v["pose"]["covariance"].as_array().unwrap().len(), 36);
        assert_eq!(v["bevloc"]["status"], "degraded");
        assert_eq!(v["bevloc"]["missing_cameras"][0], 4);
        assert_eq!(v["bevloc"]["camera_faults"][0]["camera"], 4);
        assert_eq!(v["bevloc"]["camera_faults"][0]["fault"], "decode");
        let f = fault_record(&out, 8, 5, Outcome::StaleInitial, Some(300.0), "stale");
        let v = serde_json::to_value(&f).unwrap();
        assert!(v.get("pose").is_none());
        assert_eq!(v["bevloc"]["status"], "stale_initial");
        assert_eq!(v["bevloc"]["initial_age_ms"], 300.0);
    }

    #[test]
    fn the_networks_sigma_gives_the_covariance_when_there_is_one() {
        let out = OutputProfile::default();
        // Started facing north; refined 0.05 rad further left.
        let initial = Pose2::new(5.0, 6.0, std::f64::consts::FRAC_PI_2);
        let mut est = PoseEstimate {
            stamp_ns: 0,
            world_from_vehicle: Pose2::new(5.5, 6.5, initial.yaw_rad + 0.05),
            delta: [0.5, 0.5, 0.05],
            sigma: Some([2.0, 1.0, 0.1]),
            status: Status::Ok,
            missing_cameras: heapless::Vec::new(),
            camera_faults: heapless::Vec::new(),
            map_elements: 12,
            latency: Latency::default(),
        };
        for status in [Status::Ok, Status::Degraded] {
            est.status = status;
            let c = pose_covariance(&out, initial, &est);
            // Facing north, the initial frame's x (sigma 2 m) is map y, its y (1 m) map x.
            assert!(
                (c[0] - 1.0).abs() < 1e-12 && (c[7] - 4.0).abs() < 1e-12,
                "{c:?}"
            );
            // Turned by the initial yaw (the frame of delta), not the refined one: no xy term.
            assert!(c[1].abs() < 1e-12 && c[1] == c[6]);
            assert!((c[35] - 0.01).abs() < 1e-15);
            assert_eq!(c[14], UNOBSERVED_VARIANCE);
            let mut cov = [0.0; 36];
            let r = pose_record(&out, 1, initial, &est, &mut cov);
            assert_eq!(r.pose.unwrap().covariance, &c[..]);
        }
        // No sigma from the network: the profile's constants, as before.
        est.sigma = None;
        assert_eq!(
            pose_covariance(&out, initial, &est),
            covariance(&out.sigma, est.world_from_vehicle.yaw_rad)
        );
        // Unconstrained: the initial pose's error, whatever the estimate carries.
        est.status = Status::Unconstrained;
        est.sigma = Some([2.0, 1.0, 0.1]);
        assert_eq!(
            pose_covariance(&out, initial, &est),
            covariance(&out.initial_sigma, est.world_from_vehicle.yaw_rad)
        );
    }
}
