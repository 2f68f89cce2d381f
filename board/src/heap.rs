//! The ECU binary's heap policy: after start-up, the steady loop takes no page faults.
//!
//! Each step allocates tract's node outputs and packed operands again (a stable count,
//! `bevloc.allocations`), megabytes of them. glibc's malloc serves a block above its mmap
//! threshold from a fresh mapping and hands freed memory at the top of a heap back to the
//! kernel past its trim threshold, so without tract's kept packs (`memory.kept_pack_mib = 0`)
//! every step faulted in ~32 MB again: 8,180 minor faults per set and +30 ms a step
//! (board/README, "Memory against step time"). [`HeapPolicy::Pinned`] returns start-up's
//! garbage to the kernel once (`malloc_trim`), then serves every block up to 32 MiB from the
//! heap and keeps what is freed there: the first steps fault their working set in, and later
//! steps reuse it, so the footprint is the step's largest live set, held, not every pack
//! node's last operand.
//!
//! Elsewhere than glibc (musl, another libc) the policy is the allocator's own and this module
//! says so once in the log.

/// What the loop asks of the C allocator once start-up is done (profile `memory.heap`,
/// written in lower case).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HeapPolicy {
    /// Trim once after start-up, then keep freed memory mapped (no faults in steady state).
    Pinned,
    /// The allocator's defaults.
    System,
}

/// Largest block glibc serves from the heap under [`HeapPolicy::Pinned`]: its own ceiling
/// for the mmap threshold on 64-bit targets (`DEFAULT_MMAP_THRESHOLD_MAX`), above any block
/// of the shipped step (the largest, a correlation chunk's unfold, is 5.2 MB).
pub const PINNED_MMAP_THRESHOLD: usize = 32 << 20;

/// Before any thread but the main one allocates (the lane worker, tract's): under
/// [`HeapPolicy::Pinned`] one malloc arena serves every thread, so the held heap is one
/// step's largest live set, not one per thread (126 against 137 MiB RSS over 300 sets of
/// the soak's replay, measured beside a training run; step time the same: the loop makes a
/// few thousand allocations a step).
pub fn prepare(policy: HeapPolicy) {
    if policy == HeapPolicy::System {
        return;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: a plain call into glibc's malloc with a valid parameter.
        if unsafe { libc::mallopt(libc::M_ARENA_MAX, 1) } != 1 {
            log::warn!("heap: glibc refused one arena (mallopt M_ARENA_MAX)");
        }
    }
}

/// Applies `policy` now; call it when start-up's allocations are done (model loaded and
/// optimized, the bundle dropped), before the first step.
pub fn settle(policy: HeapPolicy) {
    if policy == HeapPolicy::System {
        return;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: plain calls into glibc's malloc with valid parameters; neither touches
        // memory the program holds.
        let (trimmed, mmap, trim) = unsafe {
            (
                libc::malloc_trim(0),
                libc::mallopt(libc::M_MMAP_THRESHOLD, PINNED_MMAP_THRESHOLD as libc::c_int),
                libc::mallopt(libc::M_TRIM_THRESHOLD, libc::c_int::MAX),
            )
        };
        // mallopt returns 1 on success; a refusal leaves glibc's defaults, which still work.
        if mmap != 1 || trim != 1 {
            log::warn!(
                "heap: glibc refused the pinned heap (mallopt {mmap}, {trim}); steps may fault"
            );
        } else {
            log::debug!("heap: pinned (start-up trimmed: {})", trimmed == 1);
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    log::info!(
        "heap: memory.heap = \"pinned\" needs glibc; this build uses its allocator's defaults"
    );
}
