#!/usr/bin/env bash
# The aarch64 ECU build, checked on an x86-64 host (CI runs this):
#  1. the release binary for aarch64-unknown-linux-gnu (linker: Debian's gcc-aarch64-linux-gnu,
#     set in .cargo/config.toml);
#  2. the runtime's tests, built for aarch64 and run under qemu-aarch64-static;
#  3. end-to-end frames through `bevloc run` on both builds, poses compared within a tolerance.
# Needs: rustup target aarch64-unknown-linux-gnu, apt gcc-aarch64-linux-gnu
# libc6-dev-arm64-cross qemu-user-static (see .ci/run), and the x86-64 release binary.
set -euo pipefail
cd "$(dirname "$0")/../.."
target=aarch64-unknown-linux-gnu
frames="${FRAMES:-2}"

echo "-- aarch64 release binary"
cargo build --quiet --release --target "$target" -p bevloc-board
ls -l "target/$target/release/bevloc"
file "target/$target/release/bevloc" 2>/dev/null || true

echo "-- the runtime's tests under qemu-aarch64-static"
# Every unit and integration test of the crates without inference, then the inference tests
# that check the numbers and determinism: the f32 golden parity against onnxruntime's vectors
# (1e-4) and the bit-identity across runs and thread counts. The int8 golden, the allocation
# count and the rest of the pipeline tests pass under qemu too (board/README.md) but take
# about 20 minutes there, so CI leaves them to the x86-64 run.
tq() { cargo test --quiet --target "$target" "$@"; }
tq -p bevloc-calib -p bevloc-preprocess -p bevloc-map -p bevloc-capture
tq -p bevloc-infer --lib --test bundle_errors
tq -p bevloc-infer --test golden f32_bundle_matches_onnxruntime
tq -p bevloc-runtime --lib
tq -p bevloc-runtime --test pipeline the_same_inputs_give_the_same_bits

echo "-- $frames end-to-end frames, aarch64 (qemu) against x86-64"
cargo build --quiet --release -p bevloc-board
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# The dev profile, with absolute paths, unpaced and unpinned (qemu-user passes affinity through,
# but the point here is the numbers).
sed -e "s#\.\./\.\./#$PWD/#" -e "s/^frames = .*/frames = $frames/" -e "s/^rate_hz = .*/rate_hz = 0.0/" \
    -e "s/^cpus = .*/cpus = []/" board/profiles/x86_64-dev.toml > "$work/p.toml"
target/release/bevloc run --config "$work/p.toml" > "$work/x86_64.jsonl"
qemu-aarch64-static -L /usr/aarch64-linux-gnu "target/$target/release/bevloc" run --config "$work/p.toml" > "$work/aarch64.jsonl"
python3 board/cross/compare_poses.py "$work/x86_64.jsonl" "$work/aarch64.jsonl" --tol-m 1e-3 --tol-deg 0.01
