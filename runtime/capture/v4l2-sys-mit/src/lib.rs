//! Raw V4L2 bindings: upstream `v4l2-sys-mit` 0.3.0's `bindgen` output for
//! `<linux/videodev2.h>`, generated once per target and committed (see `Cargo.toml`).
#![allow(clippy::all)]
#![allow(deref_nullptr)]
#![allow(non_camel_case_types)]
#![allow(non_snake_case)]
#![allow(non_upper_case_globals)]

#[cfg(all(target_os = "linux", target_arch = "x86_64"))]
include!("bindings/x86_64-linux-gnu.rs");
#[cfg(all(target_os = "linux", target_arch = "aarch64"))]
include!("bindings/aarch64-linux-gnu.rs");
#[cfg(not(all(
    target_os = "linux",
    any(target_arch = "x86_64", target_arch = "aarch64")
)))]
compile_error!(
    "v4l2-sys-mit (bevloc's patched copy) has bindings for x86_64 and aarch64 Linux only: \
     add this target's with runtime/capture/v4l2-sys-mit/regenerate.sh"
);
