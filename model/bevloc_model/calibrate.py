"""Re-validate a matching checkpoint and re-fit its sigma calibration on held-out towns.

    python -m bevloc_model.calibrate --checkpoint model/checkpoints/matching.pt \
        --val data/towns-val [--val-bev data/towns-val.ipm] [--set matching.window=2] \
        --out runs/calibrated.pt

Without ``--val-bev`` an IPM checkpoint's BEV is computed from the images with its own trunk
(the only way for one whose trunk trained end to end); a given IPM cache is checked against
that trunk first (:func:`bevloc_model.train_head.check_cache_trunk`).

For a checkpoint whose weights stay but whose readout changed (the blend of the peak window
and the full mean, :meth:`MatchingHead.readout`): the held-out figures (``val``, also the
resumable ``train_state.best``, so a resumed run compares like with like) and the per-axis
sigma scale are measured again with the current code, on the same pairs as training's
validation (key 0 of the first ``--val-max`` samples). The weights are not touched; ``--set``
changes the config where the weights allow it (the readout's ``matching.window``), and the
saved checkpoint carries the changed config.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from .checkpoint import load_checkpoint, save_atomic
from .config import ConfigError, model_config_from_dict, parse_overrides
from .network import build_model
from .ipm import IpmSpec
from .train_head import MapPairs, _fp16_payload, calibrate_sigma, check_cache_trunk, summarize


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="a matching checkpoint (best.pt, last.pt or committed)")
    ap.add_argument("--val", required=True)
    ap.add_argument("--val-bev", default=None, help="the BEV cache (default for an IPM checkpoint: from the images)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--val-max", type=int, default=1000, help="pairs (the trainer's default)")
    ap.add_argument("--seed", type=int, default=7, help="the trainer's seed (deviation draws)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--set", action="append", default=[],
                    help="model config override the weights allow, e.g. matching.window=2 (the readout)")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    ck = load_checkpoint(a.checkpoint)
    try:
        cfg = model_config_from_dict(dict(ck["model_config"]), f"{a.checkpoint}:model_config", parse_overrides(a.set))
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if cfg.pose_head != "matching":
        print(f"error: {a.checkpoint}: pose_head is {cfg.pose_head!r}; sigma calibration needs the matching head",
              file=sys.stderr)
        return 2
    model = build_model(cfg)
    model.load_state_dict(ck["model"], strict=False)
    model.float().eval()
    if a.val_bev is None and cfg.view != "ipm":
        print(f"error: {a.checkpoint}: view {cfg.view} needs --val-bev (its BEV cache)", file=sys.stderr)
        return 2
    try:
        if a.val_bev is not None and cfg.view == "ipm":
            check_cache_trunk(model, a.val, a.val_bev, a.checkpoint)
        val = MapPairs(a.val, a.val_bev, a.seed, ipm=IpmSpec.from_model(cfg) if a.val_bev is None else None)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    pairs = [(i, 0) for i in range(min(val.count, a.val_max))]
    loader = DataLoader(val, batch_size=32, sampler=pairs, num_workers=0)
    calib, pred = calibrate_sigma(model, loader)
    s = summarize(pred)
    old = ck.get("val", {})
    s.update({k: old[k] for k in ("step", "samples", "minutes") if k in old})
    state = dict(ck.get("train_state", {}))
    state["best"] = s
    keep = {k: ck[k] for k in ("step", "samples_seen", "train_config", "earlier_runs", "optimizer") if k in ck}
    save_atomic({**_fp16_payload(model), **keep, "train_state": state, "val": s, "sigma_calibration": calib},
                Path(a.out))
    print(f"val score {old.get('score', float('nan')):.4f} -> {s['score']:.4f}; "
          + " ".join(f"mae_{ax} {s[f'mae_{ax}']:.3f}" for ax in ("x", "y", "yaw")))
    r3 = lambda xs: [round(float(v), 3) for v in xs]  # noqa: E731
    print(f"sigma scale without a cue {r3(calib['scale'][0])}, with one {r3(calib['scale'][1])} -> coverage on val "
          f"{r3(calib['coverage_val'])} (no cue {r3(calib['coverage_val_no_cue'])}, {calib['pairs'] - calib['pairs_cue']} "
          f"pairs; cue {r3(calib['coverage_val_cue'])}, {calib['pairs_cue']} pairs)")
    one = calib["one_scale"]
    print(f"one scale for all {r3(one['scale'])} would cover: no cue {r3(one['coverage_val_no_cue'])}, "
          f"cue {r3(one['coverage_val_cue'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
