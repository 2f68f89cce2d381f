//! The pose of the vehicle in the map frame.

/// `world_from_vehicle`: where the vehicle is in the map frame (metres east and north of the
/// map origin, yaw counter-clockwise from the map's x axis, radians). The same type carries
/// the initial pose from the source, the truth of a simulated set and the refined pose to the
/// sink; SE(2) algebra on it lives in the runtime (nalgebra), not here.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

impl Pose2 {
    pub const fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Pose2 {
        Pose2 { x_m, y_m, yaw_rad }
    }

    /// `[x m, y m, yaw rad]`, the order of the records and of the network's delta.
    pub const fn to_array(self) -> [f64; 3] {
        [self.x_m, self.y_m, self.yaw_rad]
    }

    pub const fn from_array(p: [f64; 3]) -> Pose2 {
        Pose2::new(p[0], p[1], p[2])
    }

    /// True when every component is finite (a pose from outside is checked before use).
    pub fn is_finite(self) -> bool {
        self.x_m.is_finite() && self.y_m.is_finite() && self.yaw_rad.is_finite()
    }
}

impl From<[f64; 3]> for Pose2 {
    fn from(p: [f64; 3]) -> Pose2 {
        Pose2::from_array(p)
    }
}

impl From<Pose2> for [f64; 3] {
    fn from(p: Pose2) -> [f64; 3] {
        p.to_array()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_round_trip_in_record_order() {
        let p = Pose2::new(1.5, -2.0, 0.25);
        assert_eq!(p.to_array(), [1.5, -2.0, 0.25]);
        assert_eq!(Pose2::from(p.to_array()), p);
    }

    #[test]
    fn a_nan_component_is_not_finite() {
        assert!(Pose2::new(0.0, 0.0, 0.0).is_finite());
        assert!(!Pose2::new(0.0, f64::NAN, 0.0).is_finite());
        assert!(!Pose2::new(f64::INFINITY, 0.0, 0.0).is_finite());
    }
}
