"""Ship only what is better: compare a candidate's Tokyo metrics with the shipped model's.

    python3 model/scripts/ship_gate.py CANDIDATE/metrics.json SHIPPED/metrics.json [--tolerance 0]

Both files are ``bevloc_model.evaluate`` outputs over the *same* test pairs (ship.sh evaluates
the shipped bundle again on today's data, so a regenerated test set cannot flatter either).
The candidate is refused (exit 1) when any axis's refined MAE (lateral, longitudinal, yaw) is
worse than the shipped one's by more than ``--tolerance`` (relative, default 0) plus
``SAME_WITHIN`` (1e-6 m or deg: the same weights in a graph that sums in another order, such as
the packed splat's re-export, differ by about 1e-8 over 1,000 pairs; a model that is worse moves
these means by 1e-3). Prints the comparison as a Markdown table either way. Needs only the
standard library.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

SAME_WITHIN = 1e-6  # m or deg: float summation order, not the model
AXES = (("lat_mae", "lateral MAE (m)"), ("lon_mae", "longitudinal MAE (m)"), ("yaw_mae", "yaw MAE (deg)"))


def load(path: Path) -> dict[str, float]:
    try:
        m = json.loads(path.read_text())
        return {k: float(m["refined"][k]) for k, _ in AXES} | {"pairs": float(m["pairs"]), "data": m["data"]}
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise SystemExit(f"error: {path}: not an evaluate metrics.json with refined lat/lon/yaw MAE ({e})") from None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("candidate", type=Path)
    ap.add_argument("shipped", type=Path)
    ap.add_argument("--tolerance", type=float, default=0.0, help="relative slack per axis (0.01 = 1 %%)")
    a = ap.parse_args(argv)
    new, old = load(a.candidate), load(a.shipped)
    if new["pairs"] != old["pairs"] or new["data"] != old["data"]:
        print(f"error: the two were measured on different pairs ({new['data']} x {new['pairs']:.0f} vs "
              f"{old['data']} x {old['pairs']:.0f})", file=sys.stderr)
        return 1
    worse = []
    print("| axis | shipped | candidate | verdict |\n|---|---|---|---|")
    for key, label in AXES:
        ok = new[key] <= old[key] * (1.0 + a.tolerance) + SAME_WITHIN
        print(f"| {label} | {old[key]:.3f} | {new[key]:.3f} | {'ok' if ok else 'WORSE'} |")
        if not ok:
            worse.append(label)
    if worse:
        print(f"refused: worse than the shipped model on {', '.join(worse)}", file=sys.stderr)
        return 1
    print("accepted: no axis worse than the shipped model")
    return 0


if __name__ == "__main__":
    sys.exit(main())
