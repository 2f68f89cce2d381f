//! The ECU side of bevloc as a library: the board profile, the one loop every use steps the
//! localizer through ([`pipeline`]), the firmware-style run ([`run_loop`]) with its pose input
//! and record output, and the per-operator profile of a
//! bundle. The `bevloc` binary (`main.rs`) is this library plus a command line; the host tool
//! (`tools/`, `bevloc-host`) links it too and adds the simulated camera source through
//! [`run_loop::SimSource`], so the ECU binary links no simulator.

pub mod affinity;
pub mod alloc_count;
pub mod args;
pub mod clock;
pub mod exit;
pub mod heap;
pub mod inputs;
pub mod machine;
pub mod output;
pub mod pipeline;
pub mod pose_in;
pub mod pose_out;
pub mod profile;
pub mod profile_bundle;
pub mod run_loop;
pub mod session;
