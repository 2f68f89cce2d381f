//! Pinning the process to the profile's cores (`cpus`), through nix's safe wrapper of
//! sched_setaffinity. Called before any thread starts, so every thread inherits the mask.

use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
use nix::unistd::Pid;

use crate::inputs::BadInput;

/// Pins the calling thread (and the threads it starts) to `cpus`; empty leaves it unpinned.
/// A core this process may not run on is bad input naming `cpus[i]`.
pub fn pin(cpus: &[usize]) -> anyhow::Result<()> {
    if cpus.is_empty() {
        return Ok(());
    }
    let allowed = sched_getaffinity(Pid::from_raw(0))?;
    let mut set = CpuSet::new();
    for (i, &c) in cpus.iter().enumerate() {
        if !allowed.is_set(c).unwrap_or(false) {
            let list: Vec<usize> = (0..CpuSet::count())
                .filter(|&k| allowed.is_set(k).unwrap_or(false))
                .collect();
            return Err(BadInput(format!(
                "key `cpus[{i}]`: core {c} is not available to this process (allowed: {list:?})"
            ))
            .into());
        }
        set.set(c)?;
    }
    sched_setaffinity(Pid::from_raw(0), &set)?;
    log::info!("pinned to cores {cpus:?}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_core_that_is_not_there_is_named() {
        let e = pin(&[0, 1000]).unwrap_err().to_string();
        assert!(e.contains("cpus[1]") && e.contains("core 1000"), "{e}");
    }
}
