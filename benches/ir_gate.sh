#!/usr/bin/env bash
# The latency gate (CI): benches/benches/step_ir.rs under callgrind through iai-callgrind,
# then the steady-state step's instruction count (Ir) against the committed baseline
# benches/step_ir_baseline.json; it fails when the count is more than the baseline's
# tolerance above (or below: a big drop means the baseline is stale) it.
#
#   bash benches/ir_gate.sh            # check
#   bash benches/ir_gate.sh --update   # measure and write the new baseline
#
# Needs valgrind and `cargo install --locked iai-callgrind-runner --version 0.16.1`.
set -euo pipefail
cd "$(dirname "$0")/.."
home="$PWD/target/iai"
rm -rf "$home"
IAI_CALLGRIND_HOME="$home" cargo bench --quiet -p bevloc-benches --bench step_ir -- --save-summary=json
python3 benches/ir_gate.py "$home" benches/step_ir_baseline.json "$@"
