#!/usr/bin/env bash
# The aarch64 ECU build, checked on an x86-64 host (CI runs this):
#  1. the release binary for aarch64-unknown-linux-gnu (linker: Debian's gcc-aarch64-linux-gnu,
#     set in .cargo/config.toml);
#  2. the runtime's tests, built for aarch64 and run under qemu-aarch64-static;
#  3. end-to-end frames through the ECU binary (`bevloc run`) on both builds, poses compared
#     within a tolerance: the dev profile's simulated route, recorded once on the host by
#     `bevloc-host record` as a replay folder (the ECU binary has no simulator).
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
# The runtime's six crates in one cargo call (one call: selecting crates one by one changes
# the features cargo unifies and rebuilds tract each time). Left out: the tests that render
# simulated frames or repeat inference many times in the test profile, where qemu is far more
# than 17 times slower (the renderer is built at opt-level 1 there): the runtime's pipeline
# and allocation tests and the int8 golden. Kept: every unit test, the bundle error tests, the
# f32 golden parity with onnxruntime's vectors (1e-4) and the head's bit-identity on one and
# two threads (199 s here). The pipeline runs end to end below, on the release build.
# The three sigma tests (runtime/infer/tests/sigma.rs) run whole golden frames as well; what
# they check (reading the decoder's second output) does not depend on the target, and CI runs
# them natively.
skip=(int8 steady_state_allocations the_same_inputs_give_the_same_bits a_missing_camera
    nan_and_off_map too_few_map_elements frames_of_the_wrong_size a_rig_that_is_not yuyv_and_mjpeg
    a_head_with_sigma_reports_it a_negative_or_nan_sigma a_head_without_sigma)
# v4l2-sys-mit: the committed arm64 V4L2 bindings, their layout tests and the static assertions
# against the arm64 cross headers (aarch64-linux-gnu-gcc).
cargo test --quiet --target "$target" \
    -p bevloc-core -p bevloc-calib -p bevloc-preprocess -p bevloc-map-core -p bevloc-map -p bevloc-capture -p bevloc-infer -p bevloc-runtime \
    -p v4l2-sys-mit \
    -- "${skip[@]/#/--skip=}"

echo "-- $frames end-to-end frames, aarch64 (qemu) against x86-64"
cargo build --quiet --release -p bevloc-board -p bevloc-tools
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# The dev profile, with absolute paths and $frames frames, recorded once; then the ECU profile
# for that replay folder, unpinned (qemu-user passes affinity through, but the point here is
# the numbers).
sed -e "s#\.\./\.\./#$PWD/#" -e "s/^frames = .*/frames = $frames/" -e "s/^cpus = .*/cpus = []/" \
    board/profiles/x86_64-dev.toml > "$work/sim.toml"
target/release/bevloc-host record --config "$work/sim.toml" --out "$work/replay" >/dev/null
sed -e "s#\.\./\.\./out/replay-dev#$work/replay#" -e "s#\.\./\.\./#$PWD/#" -e "s/^cpus = .*/cpus = []/" \
    board/profiles/x86_64-replay.toml > "$work/p.toml"
target/release/bevloc run --config "$work/p.toml" > "$work/x86_64.jsonl"
qemu-aarch64-static -cpu cortex-a76 -L /usr/aarch64-linux-gnu "target/$target/release/bevloc" run --config "$work/p.toml" > "$work/aarch64.jsonl"
python3 board/cross/compare_poses.py "$work/x86_64.jsonl" "$work/aarch64.jsonl" --tol-m 1e-3 --tol-deg 0.01
