"""Compare training runs by their lateral and yaw loss terms, from their ``log.jsonl`` files.

    python model/scripts/compare_runs.py OUT.png runs/edge-plateau/log.jsonl runs/edge/log.jsonl ...

Each run is labelled by its folder name. Plots the lateral (``y``) and yaw terms of the
normalized pose loss against the samples the run has seen (its own count, from its own start),
and prints, per run, the mean of each term over windows of 4,000 samples: a run on the
"predict zero" plateau stays at ~0.45 in every term.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plot_curves import read_events  # noqa: E402

WINDOW = 4000


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    out, logs = Path(argv[1]), [Path(a) for a in argv[2:]]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    print(f"| run | samples | lateral term | yaw term | longitudinal term |\n|---|---|---|---|---|")
    for log in logs:
        if not log.is_file():
            print(f"{log}: no such log", file=sys.stderr)
            return 2
        train = [e for e in read_events(log) if e.get("event") == "train"]
        if not train:
            continue
        start = train[0]["samples"] - 400  # count from the run's own start (init-from runs too)
        xs = [e["samples"] - start for e in train]
        for ax, key in zip(axes, ("y", "yaw")):
            ax.plot(xs, [e[key] for e in train], label=log.parent.name)
        hi = xs[-1]
        for lo in range(0, hi, WINDOW):
            w = [e for e, x in zip(train, xs) if lo < x <= lo + WINDOW]
            if w:
                m = {k: sum(e[k] for e in w) / len(w) for k in ("y", "yaw", "x")}
                print(f"| {log.parent.name} | {lo}-{lo + WINDOW} | {m['y']:.3f} | {m['yaw']:.3f} | {m['x']:.3f} |")
    for ax, key in zip(axes, ("lateral (y)", "yaw")):
        ax.set_xlabel("training samples of the run")
        ax.set_title(f"training loss term: {key}")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
