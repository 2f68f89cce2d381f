#!/usr/bin/env bash
# Guest instructions per step of the aarch64 ECU build, f32 against int8 (issue 17): the
# measurement the ECU's choice of bundle rests on, on its own instruction set. tract's x86
# int8 kernels are slower than its f32 ones on this host (docs/figures.md); whether the same
# holds on aarch64 (NEON, dot-product) is counted here, not guessed from x86.
#
#   bash board/cross/aarch64-insn-count.sh [--json docs/figures/aarch64-insns.json]
#
# How: `bevloc run` (the ECU binary, aarch64 release) on a replay of the dev profile's
# simulated route, under qemu-aarch64 (-cpu cortex-a76: NEON and the dot-product extension,
# which tract detects at run time) with a TCG plugin that counts executed guest instructions
# (board/cross/insn-count/insn.c). Each bundle runs twice, on 1 and on 1 + STEPS frames, on
# one thread (the plugin's counter is exact only on one guest thread); the difference over
# STEPS is the instructions of one step (decode, resize, map, graphs, pose), the rest is start,
# model load and check. An instruction count is not a time (a NEON multiply-accumulate counts
# as one, like a move), but between two builds of the same program on the same core it says
# which does more work.
# Needs: qemu-user (Debian's dynamic qemu-aarch64 has plugin support; qemu-user-static does
# not), gcc, gcc-aarch64-linux-gnu libc6-dev-arm64-cross, rustup target aarch64-unknown-linux-gnu.
set -euo pipefail
cd "$(dirname "$0")/../.."
json=""
[ "${1:-}" = --json ] && json="$2"
steps="${STEPS:-3}"
target=aarch64-unknown-linux-gnu
command -v qemu-aarch64 >/dev/null || { echo "needs qemu-aarch64 (apt install qemu-user)" >&2; exit 2; }

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
gcc -shared -fPIC -O2 -Wall -Wextra -Werror -o "$work/libinsn.so" board/cross/insn-count/insn.c
cargo build --quiet --release --target "$target" -p bevloc-board
cargo build --quiet --release -p bevloc-tools
for n in 1 $((1 + steps)); do
  sed -e "s#\.\./\.\./#$PWD/#" -e "s/^frames = .*/frames = $n/" -e "s/^cpus = .*/cpus = []/" \
      board/profiles/x86_64-dev.toml > "$work/sim-$n.toml"
  target/release/bevloc-host record --config "$work/sim-$n.toml" --out "$work/replay-$n" >/dev/null
done
rows=()
# int8-qop-smlal: the same int8 bundle with tract's SDOT kernel switched off
# (TRACT_DOTPROD_DISABLE=1: its SMLAL 8x8 fallback), the int8 path of a core without the
# dot-product extension (Cortex-A53, A72).
for variant in f32 int8-qop int8-qop-smlal; do
  bundle="${variant%-smlal}"
  nodot=""
  [ "$variant" != "$bundle" ] && nodot=1
  for n in 1 $((1 + steps)); do
    sed -e "s#\.\./\.\./out/replay-dev#$work/replay-$n#" -e "s#\.\./\.\./#$PWD/#" -e "s/^cpus = .*/cpus = []/" \
        -e "s/^threads = .*/threads = 1/" -e "s#model/artifacts/edge/f32#model/artifacts/edge/$bundle#" \
        board/profiles/x86_64-replay.toml > "$work/p.toml"
    env ${nodot:+TRACT_DOTPROD_DISABLE=1} qemu-aarch64 -cpu cortex-a76 -L /usr/aarch64-linux-gnu \
        -plugin "$work/libinsn.so" -d plugin -D "$work/insns-$variant-$n.log" \
        "target/$target/release/bevloc" run --config "$work/p.toml" > "$work/records-$variant-$n.jsonl"
    # Every frame must have come out localized: a failed or degraded step costs less and
    # would flatter the count.
    python3 - "$work/records-$variant-$n.jsonl" "$n" <<'PY'
import json, sys
recs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
bad = [r["bevloc"]["status"] for r in recs if r["bevloc"]["status"] != "ok"]
if len(recs) != int(sys.argv[2]) or bad:
    sys.exit(f"{sys.argv[1]}: {len(recs)} records, statuses not ok: {bad}")
PY
  done
  c1=$(sed -n 's/^insns: //p' "$work/insns-$variant-1.log")
  cn=$(sed -n 's/^insns: //p' "$work/insns-$variant-$((1 + steps)).log")
  rows+=("$variant $c1 $cn")
done
python3 - "$steps" "$json" "${rows[@]}" <<'PY'
import datetime, json, sys
sys.path.insert(0, "benches")
from ort_ratio import cpu_summary  # one CPU summary for every bench record
steps, out = int(sys.argv[1]), sys.argv[2]
res = {}
for row in sys.argv[3:]:
    name, c1, cn = row.split()
    per = (int(cn) - int(c1)) / steps
    res[name] = {"insns_per_step": per, "insns_start_and_first_step": int(c1), "insns_start": int(c1) - per}
print("| bundle | guest instructions per step | start, load and check |\n|---|---|---|")
for name, r in res.items():
    print(f"| {name} | {r['insns_per_step'] / 1e6:,.1f} M | {r['insns_start'] / 1e6:,.1f} M |")
ratio = {k: res[k]["insns_per_step"] / res["f32"]["insns_per_step"] for k in res if k != "f32"}
for k, r in ratio.items():
    print(f"{k} / f32 per step: {r:.2f}")
if out:
    rec = {"command": "bash board/cross/aarch64-insn-count.sh --json " + out,
           "host": cpu_summary(), "date": datetime.date.today().isoformat(),
           "guest": "qemu-aarch64 7.2 -cpu cortex-a76 (NEON, dot-product), bevloc run, 1 thread, "
                    "the shipped bundles (model/artifacts/edge)",
           "steps": steps, "variants": res, "over_f32": ratio,
           "note": "int8-qop-smlal: the int8-qop bundle with TRACT_DOTPROD_DISABLE=1 (tract's SMLAL 8x8 "
                   "kernel instead of SDOT: a core without the dot-product extension)"}
    with open(out, "w") as f:
        json.dump(rec, f, indent=2)
        f.write("\n")
PY
