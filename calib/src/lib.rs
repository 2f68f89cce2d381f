//! Camera rigs for bevloc.
//!
//! A [`Rig`] is an ordered list of [`Camera`]s. Each camera carries its image size, pinhole
//! intrinsics with optional radial-tangential distortion, and `vehicle_from_camera`, its pose in
//! the vehicle frame. Frames follow the project convention:
//! - vehicle: ISO 8855, x forward, y left, z up, origin on the ground below the rear axle;
//! - camera: OpenCV, x right, y down, z forward (optical axis);
//! - pixel: OpenCV, (u, v) with the centre of the top-left pixel at (0, 0).
//!
//! Transforms are named `a_from_b`: `vehicle_from_camera` maps camera coordinates to vehicle
//! coordinates.

pub mod camera;
pub mod error;
pub mod formats;
pub mod ipm;
pub mod rig;
mod validate;
pub mod warp;

#[cfg(test)]
mod default_rig;

pub use camera::{Camera, Distortion, Intrinsics, MIN_DEPTH_M};
pub use error::CalibError;
pub use formats::Format;
pub use ipm::{IPM_MIN_DEPTH_M, IpmSpec, ipm_tables};
pub use rig::{DEFAULT_RIG_JSON, Rig, default_rig_path};
pub use validate::{
    MAX_AXIS_ELEVATION_DEG, MAX_PLAUSIBLE_HEIGHT_M, QUATERNION_NORM_TOLERANCE, SAME_PLACE_M,
};
pub use warp::{WarpSpec, WarpTables, warp_tables, warp_tables_from_poses};
