//! The committed bindings against this machine's kernel headers, without libclang: every
//! `v4l2_*` struct's size, alignment and field offsets that bindgen recorded (its layout tests,
//! which also run here, check Rust against the same numbers), and every `V4L2_*` constant and
//! `v4l2_*` enumerator, become C static assertions that the C compiler checks against
//! `<linux/videodev2.h>` for the target. A header that changed an ABI fails here by name.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::Command;

#[cfg(target_arch = "x86_64")]
const BINDINGS: &str = include_str!("../src/bindings/x86_64-linux-gnu.rs");
#[cfg(target_arch = "aarch64")]
const BINDINGS: &str = include_str!("../src/bindings/aarch64-linux-gnu.rs");

/// Rust keywords bindgen renamed with a trailing underscore (C's `type` is `type_`).
const RENAMED: &[&str] = &[
    "type", "match", "ref", "move", "fn", "loop", "in", "where", "impl", "box", "mod", "use",
    "priv", "abstract", "final", "override", "virtual", "yield", "async", "await", "dyn", "try",
    "macro", "typeof", "become", "do",
];

/// The first `<digits>usize` literal in `s` (not a digit inside a name such as `u8`).
fn first_usize(s: &str) -> Option<usize> {
    let mut rest = s;
    while let Some(start) = rest.find(|c: char| c.is_ascii_digit()) {
        let digits: String = rest[start..]
            .chars()
            .take_while(char::is_ascii_digit)
            .collect();
        let after = &rest[start + digits.len()..];
        let in_name = rest[..start].ends_with(|c: char| c.is_alphanumeric() || c == '_');
        if after.starts_with("usize") && !in_name {
            return digits.parse().ok();
        }
        rest = after;
    }
    None
}

/// `struct` or `union`, as the bindings declare `name`.
fn c_kind(name: &str) -> Option<&'static str> {
    if BINDINGS.contains(&format!("pub struct {name} {{")) {
        Some("struct")
    } else if BINDINGS.contains(&format!("pub union {name} {{")) {
        Some("union")
    } else {
        None
    }
}

/// C assertions for every named `v4l2_*` layout test; returns how many types it covered.
fn layout_asserts(c: &mut String) -> usize {
    let mut types = 0;
    for chunk in BINDINGS.split("fn bindgen_test_layout_").skip(1) {
        let name: String = chunk
            .chars()
            .take_while(|ch| ch.is_alphanumeric() || *ch == '_')
            .collect();
        if !name.starts_with("v4l2_") || name.contains("__bindgen") {
            continue;
        }
        let body = &chunk[..chunk.find("\n}\n").unwrap_or(chunk.len())];
        let kind = c_kind(&name)
            .unwrap_or_else(|| panic!("{name}: a layout test without a struct or union"));
        let ty = format!("{kind} {name}");
        types += 1;
        for check in body.split("assert_eq!(").skip(1) {
            let value = first_usize(check)
                .unwrap_or_else(|| panic!("{name}: a layout check without a number"));
            if check.contains("::std::mem::size_of::<") {
                writeln!(
                    c,
                    "_Static_assert(sizeof({ty}) == {value}, \"size of {ty}\");"
                )
                .unwrap();
            } else if check.contains("::std::mem::align_of::<") {
                writeln!(
                    c,
                    "_Static_assert(_Alignof({ty}) == {value}, \"alignment of {ty}\");"
                )
                .unwrap();
            } else if let Some(at) = check.find("addr_of!((*ptr).") {
                let field: String = check[at + 16..]
                    .chars()
                    .take_while(|ch| ch.is_alphanumeric() || *ch == '_')
                    .collect();
                let field = match field.strip_suffix('_') {
                    Some(base) if RENAMED.contains(&base) => base.to_string(),
                    _ => field,
                };
                if field.starts_with("__bindgen") || field.starts_with("_bitfield") {
                    continue; // anonymous members have no C name
                }
                writeln!(c, "_Static_assert(offsetof({ty}, {field}) == {value}, \"offset of {ty}::{field}\");").unwrap();
            }
        }
    }
    types
}

/// C assertions for the `V4L2_*` macros and `v4l2_*` enumerators; returns how many.
fn constant_asserts(c: &mut String) -> usize {
    let mut count = 0;
    for line in BINDINGS.lines() {
        let Some(decl) = line.strip_prefix("pub const ") else {
            continue;
        };
        let Some((name, rest)) = decl.split_once(": ") else {
            continue;
        };
        let Some((ty, value)) = rest.split_once(" = ") else {
            continue;
        };
        let value = value.trim_end_matches(';');
        if value.parse::<i64>().is_err() {
            continue;
        }
        let c_name = if name.starts_with("V4L2_") && matches!(ty, "u32" | "i32" | "u64" | "i64") {
            name
        } else if ty.starts_with("v4l2_") && name.starts_with(&format!("{ty}_")) {
            &name[ty.len() + 1..]
        } else {
            continue;
        };
        writeln!(c, "_Static_assert(({c_name}) == {value}, \"{c_name}\");").unwrap();
        count += 1;
    }
    count
}

/// The C compiler for the target: `V4L2_CHECK_CC`, else the arm64 cross gcc for an aarch64
/// test binary (it runs under qemu on the x86 host), else `cc`.
fn compiler() -> String {
    if let Ok(cc) = std::env::var("V4L2_CHECK_CC") {
        return cc;
    }
    if cfg!(target_arch = "aarch64")
        && Command::new("aarch64-linux-gnu-gcc")
            .arg("--version")
            .output()
            .is_ok()
    {
        return "aarch64-linux-gnu-gcc".into();
    }
    "cc".into()
}

#[test]
fn committed_bindings_match_the_kernel_headers() {
    let mut c = String::from("#include <stddef.h>\n#include <linux/videodev2.h>\n");
    let types = layout_asserts(&mut c);
    let constants = constant_asserts(&mut c);
    // The parser found what bindgen wrote (a format change would otherwise check nothing).
    assert!(
        types >= 100,
        "only {types} v4l2 layouts found in the bindings"
    );
    assert!(
        constants >= 300,
        "only {constants} v4l2 constants found in the bindings"
    );
    let path: PathBuf =
        std::env::temp_dir().join(format!("v4l2-bindings-check-{}.c", std::process::id()));
    std::fs::write(&path, &c).unwrap();
    let cc = compiler();
    let out = Command::new(&cc)
        .args(["-std=gnu11", "-fsyntax-only", "-Wno-error"])
        .arg(&path)
        .output()
        .unwrap_or_else(|e| panic!("{cc}: cannot run the C compiler ({e}); set V4L2_CHECK_CC"));
    let _ = std::fs::remove_file(&path);
    assert!(
        out.status.success(),
        "{cc}: the committed bindings disagree with <linux/videodev2.h> ({types} types, {constants} constants checked):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
