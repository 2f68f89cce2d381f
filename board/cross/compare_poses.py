#!/usr/bin/env python3
"""Compares the poses of two `bevloc run` outputs (JSON lines), set by set: the aarch64 build
against the x86-64 one. Their kernels differ (NEON vs AVX, other summation orders), so the
poses agree within a tolerance, not bit for bit. Prints the largest differences; exits 1 if
any set differs by more than the tolerance, or if the sets or statuses differ."""

import argparse
import json
import math
import sys
from pathlib import Path


def poses(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("reference", type=Path)
    ap.add_argument("other", type=Path)
    ap.add_argument("--tol-m", type=float, default=1e-3, help="position tolerance, metres")
    ap.add_argument("--tol-deg", type=float, default=0.01, help="yaw tolerance, degrees")
    args = ap.parse_args()
    ref, oth = poses(args.reference), poses(args.other)
    if len(ref) != len(oth) or not ref:
        print(f"set counts differ or are empty: {len(ref)} vs {len(oth)}")
        return 1
    worst_m, worst_deg = 0.0, 0.0
    for a, b in zip(ref, oth):
        if a["bevloc"]["status"] != b["bevloc"]["status"] or "pose" not in a or "pose" not in b:
            print(f"set {a['bevloc']['set']}: status {a['bevloc']['status']} vs {b['bevloc']['status']}")
            return 1
        pa, pb = a["pose"]["pose"], b["pose"]["pose"]
        dm = math.dist(
            (pa["position"]["x"], pa["position"]["y"]), (pb["position"]["x"], pb["position"]["y"])
        )
        ya = 2 * math.atan2(pa["orientation"]["z"], pa["orientation"]["w"])
        yb = 2 * math.atan2(pb["orientation"]["z"], pb["orientation"]["w"])
        dd = abs(math.degrees(math.remainder(ya - yb, 2 * math.pi)))
        worst_m, worst_deg = max(worst_m, dm), max(worst_deg, dd)
    ok = worst_m <= args.tol_m and worst_deg <= args.tol_deg
    print(
        f"{len(ref)} sets: largest difference {worst_m:.2e} m, {worst_deg:.2e} deg "
        f"(tolerance {args.tol_m:g} m, {args.tol_deg:g} deg): {'ok' if ok else 'FAILED'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
