"""Readouts of a matching checkpoint's posterior, compared on held-out towns (not Tokyo).

The head's hypothesis logits are computed once from the cached BEV grids; each readout turns
the same posterior into a pose, and the MAE per axis (longitudinal split by cue) is printed
with the selection score of ``train_head`` (each axis relative to its initial error, averaged).
Used to choose the readout on validation data before anything is measured on Tokyo.

    python model/scripts/readout_study.py --checkpoint model/checkpoints/matching.pt \
        --data data/towns-val --bev data/towns-val.bev [--set 'matching.shift_phases=[1,2]']
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import torch
from torch.utils.data import DataLoader

from bevloc_model.config import model_config_from_dict, parse_overrides
from bevloc_model.network.matching import Grid
from bevloc_model.network.model import build_model
from bevloc_model.train_head import MapPairs


def logits_of(checkpoint: str, data: str, bev: str, overrides: list[str] | None = None
              ) -> tuple[Grid, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(grid, logits [N, H], targets [N, 3], has_cue [N]) over the first stored pair of each
    sample; ``overrides`` (``--set``) change the head's config where the weights allow it (the
    hypothesis grid: ``matching.shift_phases``, ``matching.yaw_steps``)."""
    ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    cfg = model_config_from_dict(dict(ck["model_config"]), f"{checkpoint}:model_config", parse_overrides(overrides))
    model = build_model(cfg)
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ck["model"].items()}, strict=False)
    model.eval()
    head = model.head.matching
    if head is None:
        raise SystemExit(f"{checkpoint}: not a matching-head checkpoint")
    pairs = MapPairs(data, bev, seed=7)
    out: list[torch.Tensor] = []
    tgt: list[torch.Tensor] = []
    cue: list[torch.Tensor] = []
    with torch.no_grad():
        for b in DataLoader(pairs, batch_size=32, sampler=[(i, 0) for i in range(pairs.count)]):
            out.append(head(b["bev"], b["map"], b["element_mask"], b["vector_mask"]).logits)
            tgt.append(b["target"])
            cue.append(b["has_cue"])
    return Grid.of(cfg), torch.cat(out).double(), torch.cat(tgt).double(), torch.cat(cue).reshape(-1).bool()


def readouts(grid: Grid, logits: torch.Tensor) -> dict[str, torch.Tensor]:
    """Each candidate readout's pose [N, 3] (x m, y m, yaw rad)."""
    coords, units = grid.coords().double(), grid.units().double()
    p = torch.softmax(logits, 1)
    at = units[logits.argmax(1)]

    def window(w: int) -> tuple[torch.Tensor, torch.Tensor]:
        steps = torch.tensor(grid.window_steps(w), dtype=torch.float64)  # as the head's window
        near = (torch.abs(units[None] - at[:, None]) <= steps + 0.5).all(-1).double()
        pw = p * near
        return (pw @ coords) / pw.sum(1, keepdim=True), pw.sum(1, keepdim=True)

    full = p @ coords
    win1, mass1 = window(1)
    win2, mass2 = window(2)
    out = {"window 0 (the peak cell)": window(0)[0], "window 1": win1,
           "window 2": win2, "full posterior mean": full,
           # The exported form is the blend with the checkpoint's matching.window (1 or 2).
           "blend: mass(window 1) * window 1 + rest * full mean": mass1 * win1 + (1 - mass1) * full,
           "blend: mass(window 2) * window 2 + rest * full mean": mass2 * win2 + (1 - mass2) * full}
    return out


def report(name: str, est: torch.Tensor, target: torch.Tensor, cue: torch.Tensor) -> None:
    deg: Callable[[torch.Tensor], torch.Tensor] = torch.rad2deg
    e = (est - target).abs()
    e[:, 2] = deg(e[:, 2])
    init = target.abs().clone()
    init[:, 2] = deg(init[:, 2])
    score = float((e.mean(0) / init.mean(0)).mean())
    print(f"| {name} | {e[:, 0].mean():.3f} | {e[cue, 0].mean():.3f} / {e[~cue, 0].mean():.3f} | "
          f"{e[:, 1].mean():.3f} | {e[:, 2].mean():.3f} | {score:.4f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--bev", required=True)
    ap.add_argument("--set", action="append", default=[],
                    help="head config override the weights allow, e.g. 'matching.shift_phases=[1,2]'")
    a = ap.parse_args()
    torch.set_num_threads(2)
    grid, logits, target, cue = logits_of(a.checkpoint, a.data, a.bev, a.set)
    print(f"{len(target)} pairs of {a.data}, {int(cue.sum())} with a cue in range\n")
    print("| readout | longitudinal (m) | with a cue / without | lateral (m) | yaw (deg) | score |")
    print("|---|---|---|---|---|---|")
    report("initial pose (zero)", torch.zeros_like(target), target, cue)
    for name, est in readouts(grid, logits).items():
        report(name, est, target, cue)


if __name__ == "__main__":
    main()
