//! The initial pose message (one UDP datagram, or one line of a pose file): any bytes give a
//! finite pose in radians or a `PoseRejected`, never a pose with a NaN or infinity in it.
#![no_main]

use bevloc_board::pose_in::decode_pose_message;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((_, pose)) = decode_pose_message(data) {
        assert!(pose.is_finite());
    }
});
