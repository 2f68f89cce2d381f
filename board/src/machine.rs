//! The machine a figure was taken on: CPU model and the SIMD extensions tract's kernels use.
//! Every absolute latency the host tools print names it, since the same step takes 50 ms on
//! one x86-64 server and 120 ms on another (AVX-512 with AMX against AVX2 only).

/// The SIMD flags worth naming, as `/proc/cpuinfo` spells them (x86 `flags`, arm64
/// `Features`), strongest last.
const NAMED_FLAGS: &[&str] = &[
    "avx2",
    "fma",
    "avx512f",
    "avx512_vnni",
    "avx512_bf16",
    "amx_tile",
    "asimd",
    "asimddp",
    "sve",
    "sve2",
];

/// `"<model name>, <cores> cores, flags <named flags present>"` from `/proc/cpuinfo`, or the
/// architecture alone where it cannot be read.
pub fn cpu_summary() -> String {
    match std::fs::read_to_string("/proc/cpuinfo") {
        Ok(text) => summarize(&text, available_cores()),
        Err(_) => format!("{} (no /proc/cpuinfo)", std::env::consts::ARCH),
    }
}

fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

fn summarize(cpuinfo: &str, cores: usize) -> String {
    let field = |keys: &[&str]| {
        cpuinfo.lines().find_map(|l| {
            let (k, v) = l.split_once(':')?;
            keys.contains(&k.trim()).then(|| v.trim().to_string())
        })
    };
    let model = field(&["model name", "Model name", "CPU part"])
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let flags = field(&["flags", "Features"]).unwrap_or_default();
    let present: Vec<&str> = NAMED_FLAGS
        .iter()
        .copied()
        .filter(|f| flags.split_whitespace().any(|g| g == *f))
        .collect();
    let flags = if present.is_empty() {
        "none named".to_string()
    } else {
        present.join(" ")
    };
    format!("{model}, {cores} cores, flags {flags}")
}

#[cfg(test)]
mod tests {
    use super::summarize;

    #[test]
    fn names_the_model_and_only_the_simd_flags_present() {
        let x86 = "processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse avx avx2 fma\n";
        assert_eq!(summarize(x86, 2), "AMD EPYC, 2 cores, flags avx2 fma");
        let arm = "processor\t: 0\nFeatures\t: fp asimd asimddp sve\nCPU part\t: 0xd0c\n";
        assert_eq!(summarize(arm, 4), "0xd0c, 4 cores, flags asimd asimddp sve");
        assert_eq!(
            summarize("", 1),
            format!("{}, 1 cores, flags none named", std::env::consts::ARCH)
        );
    }
}
