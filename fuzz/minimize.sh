#!/usr/bin/env bash
# Minimizes each target's working corpus (out/fuzz/corpus/<target>, grown by run.sh) into the
# committed one (fuzz/corpus/<target>): the smallest set of inputs that keeps every coverage
# edge libFuzzer saw (`cargo fuzz cmin`, which names them by content hash), without any input
# over 64 KiB (the bundled maps: run.sh seeds them from the tree anyway), so the committed
# corpora stay small. -use_counters=0 keeps one input per edge rather than one per edge and
# hit-count bucket: the same 2,824 edges of rig_native in 749 inputs instead of 2,221 (the
# working corpus, minimized in place, is scratch; the next run regrows the counts).
#
#   bash fuzz/minimize.sh [TARGET ...]      (default: every target with a working corpus)
set -euo pipefail
cd "$(dirname "$0")"
root="$(cd .. && pwd)"
work="$root/out/fuzz/corpus"
targets=("$@")
if [ "${#targets[@]}" -eq 0 ]; then
    mapfile -t targets < <(ls "$work")
fi
printf '| target | working corpus | minimized | committed (<= 64 KiB) |\n|---|---|---|---|\n'
for t in "${targets[@]}"; do
    n_work=$(ls "$work/$t" | wc -l)
    cargo +nightly fuzz cmin --release "$t" "$work/$t" -- -rss_limit_mb=2048 -timeout=10 -use_counters=0 \
        >"$root/out/fuzz/$t.cmin.log" 2>&1
    n_min=$(ls "$work/$t" | wc -l)
    rm -rf "corpus/$t"
    mkdir -p "corpus/$t"
    find "$work/$t" -type f -size -65k -exec cp {} "corpus/$t/" \;
    printf '| %s | %s | %s | %s |\n' "$t" "$n_work" "$n_min" "$(ls "corpus/$t" | wc -l)"
done
