#!/usr/bin/env python3
"""The instruction-count gate: reads iai-callgrind's summary.json files under HOME, takes each
benchmark's instruction count (Ir) and compares it with the committed baseline file. A count
more than `tolerance_pct` away from the baseline fails (exit 1): above it is a regression,
below it means the baseline is stale and must be updated with --update, in the same commit as
the speed-up. Also prints a labelled aarch64 latency estimate from the count and the
baseline's stated IPC and clock.

  python3 benches/ir_gate.py target/iai benches/step_ir_baseline.json [--update]
"""

import argparse
import json
import sys
from pathlib import Path


def counts(home: Path) -> dict[str, int]:
    """Benchmark id (module::function.id) -> Ir, from every summary.json under home."""
    out: dict[str, int] = {}
    for path in sorted(home.rglob("summary.json")):
        s = json.loads(path.read_text())
        name = f"{s['module_path']}.{s['id']}"
        for profile in s["profiles"]:
            if profile["tool"] == "Callgrind":
                ir = profile["summaries"]["total"]["summary"]["Callgrind"]["Ir"]["metrics"]
                out[name] = int(ir["Left"]["Int"])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("home", type=Path, help="IAI_CALLGRIND_HOME of the run")
    ap.add_argument("baseline", type=Path)
    ap.add_argument("--update", action="store_true", help="write the measured counts as the baseline")
    args = ap.parse_args()
    measured = counts(args.home)
    if not measured:
        print(f"no callgrind summary under {args.home}")
        return 1
    base = json.loads(args.baseline.read_text())
    if args.update:
        base["ir"] = measured
        args.baseline.write_text(json.dumps(base, indent=2) + "\n")
        print(f"baseline {args.baseline} updated: {measured}")
        return 0
    tol = float(base["tolerance_pct"])
    ok = True
    for name, ir in measured.items():
        want = base["ir"].get(name)
        if want is None:
            print(f"{name}: {ir} instructions, no baseline (run with --update)")
            ok = False
            continue
        pct = 100.0 * (ir - want) / want
        verdict = "ok" if abs(pct) <= tol else ("REGRESSION" if pct > 0 else "STALE BASELINE (faster: update it)")
        ok &= abs(pct) <= tol
        print(f"{name}: {ir} instructions, baseline {want}, {pct:+.3f}% (tolerance ±{tol}%): {verdict}")
        est = base["aarch64_estimate"]
        ms = ir * est["instruction_ratio"] / (est["ipc"] * est["ghz"] * 1e9) * 1e3
        print(
            f"  aarch64 ESTIMATE (a time not measured): {ms:.0f} ms per step on one core, from "
            f"{est['instruction_ratio']}x the x86-64 instructions ({est.get('instruction_ratio_source', 'assumed')}), "
            f"IPC {est['ipc']}, {est['ghz']} GHz ({est['core']})"
        )
    for name in base["ir"]:
        if name not in measured:
            print(f"{name}: in the baseline but not measured")
            ok = False
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
