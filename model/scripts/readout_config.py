"""A checkpoint with its model config changed where its weights stay as they are.

For an A/B of a readout without training: the same weights under another readout key, such as
``matching.symmetric_shifts`` (model/doc/experiments.md, "A symmetric hypothesis set"). The
changed config must build a model that loads the checkpoint's weights strictly (same names,
same shapes), else nothing is written (exit 1); the copy records what changed under
``train_config.readout_of``.

    python model/scripts/readout_config.py model/checkpoints/matching.pt runs/sym/zero.pt \\
        --set matching.symmetric_shifts=true
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "model"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("out")
    ap.add_argument("--set", action="append", required=True, help="KEY=VALUE of the model config")
    a = ap.parse_args(argv)

    from bevloc_model.checkpoint import CheckpointError, load_checkpoint, save_atomic, weights_misfit
    from bevloc_model.config import ConfigError, apply_overrides, model_config_from_dict, parse_overrides

    try:
        ck = load_checkpoint(a.checkpoint)
        overrides = parse_overrides(a.set)
        mc = copy.deepcopy(ck["model_config"])
        apply_overrides(mc, overrides)
        cfg = model_config_from_dict(mc, f"{a.checkpoint}:model_config")
    except (CheckpointError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    misfit = weights_misfit(cfg, ck["model"])
    if misfit is not None:
        print(f"error: {a.checkpoint}: its weights do not load under {a.set} ({misfit})", file=sys.stderr)
        return 1
    out = {k: v for k, v in ck.items() if k not in ("format", "version")}
    out["model_config"] = mc
    out["train_config"] = {**ck.get("train_config", {}), "readout_of": {"checkpoint": a.checkpoint, "set": a.set}}
    save_atomic(out, a.out)
    print(f"{a.out}: {a.checkpoint} with {', '.join(a.set)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
