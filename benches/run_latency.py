#!/usr/bin/env python3
"""Per-stage and end-to-end latency, p50 and p99, from `bevloc run` records (JSON lines on
stdin or in a file): each localized set (status ok or degraded) carries its stage times in
`bevloc.latency`.

  taskset -c 0,1 target/release/bevloc run --config P.toml | python3 benches/run_latency.py [--skip 3]
"""

import argparse
import json
import math
import sys

STAGES = ["preprocess_ms", "trunk_ms", "map_ms", "head_ms", "view_ms", "fusion_ms", "total_ms"]


def quantile(v: list[float], q: float) -> float:
    """Nearest rank, as the runtime's own reports."""
    s = sorted(v)
    return s[max(1, math.ceil(q * len(s))) - 1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", nargs="?", type=argparse.FileType(), default=sys.stdin)
    ap.add_argument("--skip", type=int, default=3, help="warm-up sets left out")
    args = ap.parse_args()
    recs = [json.loads(l) for l in args.file if l.strip()]
    # Unconstrained sets pass the initial pose through without inference: left out.
    ran = [r for r in recs if r["bevloc"]["status"] in ("ok", "degraded")]
    lat = [r["bevloc"]["latency"] for r in ran][args.skip :]
    if not lat:
        print("no localized set")
        return 1
    print(f"{len(lat)} localized sets (after {args.skip} warm-up; {len(recs) - len(ran)} unconstrained or faults left out)\n")
    print("| stage | p50 ms | p99 ms |\n|---|---|---|")
    for k in STAGES:
        v = [l[k] for l in lat]
        print(f"| {k.removesuffix('_ms')} | {quantile(v, 0.5):.2f} | {quantile(v, 0.99):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
