//! tract's kept packs: what a session keeps of its packed matmul operands between steps.
//!
//! tract 0.23.10 keeps each pack node's last packed operand between a session's turns so the
//! next turn refills it in place (`TRACT_KEPT_PACK_BYTES`, 64 MiB per session by default).
//! For the shipped head that was 44 MB of the decoder's correlation chunks held for good, until
//! the correlation moved to Rust ([`crate::correlation`]); what keeping packs saves is the page
//! faults of allocating them again, which the ECU binary's heap policy (`bevloc-board`'s
//! `heap`) avoids without holding every pack at once (board/README, "Memory against step
//! time").

use tract_onnx::tract_core::knobs;

/// The knob's name, as tract reads it from the environment too (the environment wins over
/// this process-wide value, so an operator can still override a deployed setting).
pub const KNOB: &str = "TRACT_KEPT_PACK_BYTES";

/// Sets the bytes each session may keep, for sessions that first run after this call.
/// Setting another value than one set before in this process fails (tract's rule: two
/// configurations in one process must agree).
pub fn set_kept_pack_bytes(bytes: usize) -> Result<(), String> {
    knobs::set_config_global(KNOB, &bytes.to_string()).map_err(|e| format!("{KNOB}: {e}"))
}
