"""Learning curves of a training run, from its ``log.jsonl``.

    python model/scripts/plot_curves.py runs/edge/log.jsonl runs/edge/curves.png

Plots the training pose loss (and the auxiliary segmentation loss) against samples seen, and
the validation MAE of lateral, longitudinal and yaw error beside the unrefined initial pose's,
so a run on the "predict zero" plateau is seen at a glance (model and initial curves overlap).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_events(path: Path) -> list[dict[str, Any]]:
    """All events of a log; a torn last line (a run killed mid-write) is skipped."""
    events: list[dict[str, Any]] = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        try:
            events.append(json.loads(line))
        except json.JSONDecodeError:
            if n != len(path.read_text().splitlines()):
                raise SystemExit(f"{path}:{n}: not a JSON line")
    return events


def plot(events: list[dict[str, Any]], out: Path) -> None:
    train = [e for e in events if e.get("event") == "train"]
    val = [e for e in events if e.get("event") == "val"]
    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    ax = axes[0]
    ax.plot([e["samples"] for e in train], [e["pose"] for e in train], label="pose loss")
    if train and "seg" in train[0]:
        ax.plot([e["samples"] for e in train], [e["seg"] for e in train], label="aux seg loss")
    ax.set_xlabel("training samples")
    ax.set_title("training loss")
    ax.legend()
    for ax, key, unit in zip(axes[1:], ("lat", "lon", "yaw"), ("m", "m", "deg")):
        xs = [e["samples"] for e in val]
        ax.plot(xs, [e[f"val_{key}_mae"] for e in val], "o-", label="model")
        ax.plot(xs, [e[f"val_init_{key}_mae"] for e in val], "--", label="initial pose")
        ax.set_xlabel("training samples")
        ax.set_title(f"validation {key} MAE ({unit})")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=80)


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    log, out = Path(argv[1]), Path(argv[2])
    if not log.is_file():
        print(f"{log}: no such log", file=sys.stderr)
        return 2
    plot(read_events(log), out)
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
