#!/usr/bin/env python3
"""The step's cost against the work (issue 17): criterion's medians of the scaling bench as
one JSON record, the table of docs/figures.md ("Sizing an ECU").

    taskset -c 0,1 cargo bench -p bevloc-benches --bench scaling
    python3 benches/scaling_table.py [--note TEXT] [--json docs/figures/scaling.json]

Reads target/criterion/scaling/e<elements>_c<cameras>_t<threads>/new/estimates.json (the
bench's point names); exits 1, naming it, if a point is missing (the bench did not run whole).
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ort_ratio import cpu_summary  # noqa: E402  (one CPU summary for every bench record)

ROOT = Path(__file__).resolve().parent.parent
# The bench's points (benches/benches/scaling.rs): the element sweep at six cameras, the
# camera sweep at 32 elements, each at one and two threads.
POINTS = [(e, 6) for e in (0, 8, 16, 32)] + [(32, c) for c in (5, 3)]


def median_ms(elements: int, cameras: int, threads: int) -> float:
    path = ROOT / "target" / "criterion" / "scaling" / f"e{elements}_c{cameras}_t{threads}" / "new" / "estimates.json"
    if not path.is_file():
        raise SystemExit(f"scaling_table: {path.relative_to(ROOT)} missing: run "
                         "taskset -c 0,1 cargo bench -p bevloc-benches --bench scaling")
    return json.loads(path.read_text())["median"]["point_estimate"] / 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(ROOT / "docs" / "figures" / "scaling.json"))
    ap.add_argument("--note", default=None, help="what else ran on the machine, or anything a reader must know")
    a = ap.parse_args(argv)
    rows = [{"elements": e, "cameras": c, "ms_1t": median_ms(e, c, 1), "ms_2t": median_ms(e, c, 2)} for e, c in POINTS]
    record = {"command": "cargo bench -p bevloc-benches --bench scaling", "pinned": "taskset -c 0,1",
              "cpu": cpu_summary(), "date": datetime.date.today().isoformat(), "bundle": "model/artifacts/edge/f32",
              "rows": rows}
    if a.note:
        record["note"] = a.note
    Path(a.json).write_text(json.dumps(record, indent=1) + "\n")
    for r in rows:
        print(f"{r['elements']:>2} elements, {r['cameras']} cameras: {r['ms_1t']:.1f} ms 1 thread, {r['ms_2t']:.1f} ms 2 threads")
    print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
