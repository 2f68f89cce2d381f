//! What every bevloc crate agrees on, in one `no_std` crate with no allocation:
//!
//! - [`Pose2`]: the one pose type, `world_from_vehicle` in the map frame (ISO 8855 vehicle
//!   frame: x forward, y left; yaw counter-clockwise, radians);
//! - [`limits`]: every fixed capacity (cameras, map tensor) with one definition, which the
//!   capture, map, inference and runtime crates re-export instead of repeating;
//! - [`Status`] and [`CameraFault`]: how far an estimate can be trusted and why, as `Copy` data
//!   that a record reports without strings;
//! - [`ErrorKind`]: the closed set of kinds every library error reports through `kind()`, which
//!   the binaries map to exit codes.
//!
//! It has no dependency but serde's derive (without std), so it builds for bare-metal targets.

#![no_std]

pub mod error_kind;
pub mod fault;
pub mod limits;
pub mod pose;

pub use error_kind::ErrorKind;
pub use fault::{CameraFault, CameraFaultAt, Status};
pub use limits::{MAP_ATTRS, MAP_ELEMENTS, MAP_VECTORS, MAX_CAMS};
pub use pose::Pose2;
