#!/usr/bin/env bash
# Fuzzes bevloc's parsers of outside input with cargo fuzz (libFuzzer, nightly toolchain).
#
#   bash fuzz/run.sh [SECONDS] [TARGET ...]      (default: 60 s each, every target)
#
# Each target's corpus starts from fuzz/seeds/<target> and the bundled files that target
# reads (maps, the default rig, the committed corpus in fuzz/corpus/<target>); new inputs are
# kept under out/fuzz/corpus (ignored), crashes under fuzz/artifacts/<target>. It prints one
# line per target: seconds, executions, corpus size, and whether it crashed; it exits 1 if
# any target crashed, leaked, hung (10 s per input) or ran out of memory (2 GiB).
set -euo pipefail
cd "$(dirname "$0")"
secs="${1:-60}"
shift || true
all=(osm rig_native rig_nuscenes rig_ros bevmap replay_index frame_decode manifest profile pose_message)
targets=("${@:-${all[@]}}")
if [ "$#" -eq 0 ]; then targets=("${all[@]}"); fi

command -v cargo-fuzz >/dev/null || cargo +nightly install --locked cargo-fuzz --version 0.13.2
root="$(cd .. && pwd)"
work="$root/out/fuzz"
mkdir -p "$work"

# Where each target's seeds come from beyond fuzz/seeds/<target>.
bundled() {
    case "$1" in
        osm) echo "$root"/runtime/map/maps/*/*.osm ;;
        rig_native) echo "$root/calib/rigs/nuscenes_like.json" ;;
        bevmap) [ -f "$work/tokyo.bevmap" ] && echo "$work/tokyo.bevmap" ;;
        manifest) find "$root/model/artifacts" -name manifest.json ;;
        profile) echo "$root"/board/profiles/*.toml ;;
        *) ;;
    esac
}

# The compiled Tokyo map as a bevmap seed, when the host tool is built.
if [ ! -f "$work/tokyo.bevmap" ] && [ -x "$root/target/debug/bevloc-host" ]; then
    "$root/target/debug/bevloc-host" map --map "$root/runtime/map/maps/tokyo_tier4/lanelet2_map.osm" \
        --compile "$work/tokyo.bevmap" >/dev/null
fi

failed=0
printf '| target | seconds | executions | corpus | result |\n|---|---|---|---|---|\n'
for t in "${targets[@]}"; do
    corpus="$work/corpus/$t"
    mkdir -p "$corpus" "artifacts/$t"
    cp -n seeds/"$t"/* "$corpus"/ 2>/dev/null || true
    cp -n corpus/"$t"/* "$corpus"/ 2>/dev/null || true
    # Named by folder and file: the bundles' manifests are all manifest.json.
    for f in $(bundled "$t"); do cp -n "$f" "$corpus/$(basename "$(dirname "$f")")_$(basename "$f")"; done
    log="$work/$t.log"
    set +e
    cargo +nightly fuzz run --release "$t" "$corpus" -- \
        -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -max_len=1048576 \
        -print_final_stats=1 >"$log" 2>&1
    rc=$?
    set -e
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo '?')
    size=$(ls "$corpus" | wc -l)
    if [ "$rc" -eq 0 ]; then result="no crash"; else result="FAILED (rc $rc, see $log)"; failed=1; fi
    printf '| %s | %s | %s | %s | %s |\n' "$t" "$secs" "$execs" "$size" "$result"
done
exit "$failed"
