#!/usr/bin/env bash
# Regenerates src/bindings/*.rs exactly as upstream v4l2-sys-mit 0.3.0's build.rs does (bindgen
# 0.65.1 on wrapper.h), for x86-64 and aarch64 Linux, and shows the diff against the committed
# files. Needs libclang (apt: libclang1-14), the arm64 cross headers (libc6-dev-arm64-cross)
# and the aarch64 Rust target. With --write it replaces the committed files.
#   bash runtime/capture/v4l2-sys-mit/regenerate.sh [--write]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# A throwaway crate outside the workspace, so the upstream crate (not this patch) is built.
mkdir -p "$work/gen/src"
cat > "$work/gen/Cargo.toml" <<'TOML'
[package]
name = "v4l2-bindings-gen"
version = "0.0.0"
edition = "2021"
[dependencies]
v4l2-sys-mit = "=0.3.0"
TOML
echo > "$work/gen/src/lib.rs"
status=0
for pair in x86_64-unknown-linux-gnu:x86_64-linux-gnu aarch64-unknown-linux-gnu:aarch64-linux-gnu; do
    target="${pair%%:*}"; name="${pair##*:}"
    BINDGEN_EXTRA_CLANG_ARGS_aarch64_unknown_linux_gnu="--sysroot=/usr/aarch64-linux-gnu" \
        cargo build --quiet --manifest-path "$work/gen/Cargo.toml" --target "$target" --target-dir "$work/target"
    out="$(ls "$work"/target/"$target"/debug/build/v4l2-sys-mit-*/out/v4l2_bindings.rs)"
    if [ "${1:-}" = "--write" ]; then
        cp "$out" "$here/src/bindings/$name.rs"
        echo "wrote src/bindings/$name.rs"
    elif diff -u "$here/src/bindings/$name.rs" "$out" > "$work/$name.diff"; then
        echo "$name: the committed bindings are what bindgen generates from this machine's headers"
    else
        echo "$name: differs from a fresh bindgen run (rerun with --write to take it):"
        head -40 "$work/$name.diff"
        status=1
    fi
done
exit $status
