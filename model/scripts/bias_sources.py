"""Which part of what the cameras see carries a signed error: one camera, or one region of the
BEV, left out at a time.

For the first ``--pairs`` stored pairs of a dataset (torch, CPU), the trunk runs once and the
head again for each variant: every camera; one camera left out of the view fusion (its taps
weigh zero and the cells it alone saw are empty); one region of the fused BEV zeroed (left,
right, ahead, behind, near the car's lane, away from it). Printed per variant, over the pairs
whose map holds an element: the signed lateral error's mean and median and the MAE per axis.
A bias from one camera's rendering or from one side's scenery moves with that camera or
region; one that stays in every variant is in how the network reads the whole scene.

    python model/scripts/bias_sources.py --checkpoint model/checkpoints/matching.pt \\
        --data data/tokyo-test [--pairs 400]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "model"))

NEAR_LANE_M = 4.0  # |y| of the "near" region: the car's lane and its two lines


def regions(rows: int, cols: int, x_max: float, y_max: float, cell: float) -> dict[str, np.ndarray]:
    """Boolean [rows, cols] masks of the BEV regions zeroed in turn (the grid's conventions:
    row 0 ahead, column 0 left)."""
    xs = x_max - (np.arange(rows) + 0.5) * cell
    ys = y_max - (np.arange(cols) + 0.5) * cell
    x, y = np.meshgrid(xs, ys, indexing="ij")
    return {"left (y > 0)": y > 0, "right (y < 0)": y < 0, "ahead (x > 0)": x > 0, "behind (x < 0)": x < 0,
            f"|y| < {NEAR_LANE_M:g} m": np.abs(y) < NEAR_LANE_M, f"|y| > {NEAR_LANE_M:g} m": np.abs(y) >= NEAR_LANE_M}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--pairs", type=int, default=400)
    a = ap.parse_args(argv)

    import torch

    from bevloc_model.checkpoint import load_model
    from bevloc_model.data import all_pairs, dataset_for
    from bevloc_model.inference import PairView, loader
    from bevloc_model.metrics import pose_errors

    torch.set_num_threads(2)
    model, _ = load_model(a.checkpoint)
    cfg = model.cfg
    if cfg.view != "ipm" or cfg.pose_head != "matching":
        print(f"error: {a.checkpoint}: the study reads an IPM matching model, not view {cfg.view}, "
              f"head {cfg.pose_head}", file=sys.stderr)
        return 2
    ds = dataset_for(cfg, a.data)
    cams = [str(c["name"]) for c in ds.reader.meta["cameras"]]
    b = cfg.bev
    zeroed = {k: torch.from_numpy((~r).astype(np.float32))
              for k, r in regions(b.rows, b.cols, b.x_max, b.y_max, b.cell_m).items()}
    variants = ["every camera"] + [f"without {c}" for c in cams] + [f"zero {k}" for k in zeroed]
    preds: dict[str, list[np.ndarray]] = {v: [] for v in variants}
    targets, mapped = [], []
    head = model.head
    with torch.no_grad():
        for batch in loader(PairView(ds, all_pairs(len(ds), ds.k, a.pairs)), 16, 1):
            t = model.tables(batch["vehicle_from_camera"], batch.get("intrinsics"))
            stacked = head.stacked_topviews(model.features(batch["images"]))
            m, em, vm = batch["map"], batch["element_mask"], batch["vector_mask"]
            bev = head.vfm.fuse(stacked, t.index, t.weight, t.coverage)
            preds["every camera"].append(head.from_bev(bev, m, em, vm).delta.numpy())
            for c, name in enumerate(cams):
                w = t.weight.clone()
                alone = (w[:, c].sum(1) > 0).float()  # [B, N] the cells camera c sees
                w[:, c] = 0
                cov = torch.clamp(t.coverage - alone, min=1.0)
                without = head.vfm.fuse(stacked, t.index, w, cov)
                preds[f"without {name}"].append(head.from_bev(without, m, em, vm).delta.numpy())
            for k, keep in zeroed.items():
                preds[f"zero {k}"].append(head.from_bev(bev * keep, m, em, vm).delta.numpy())
            targets.append(batch["target"].numpy())
            mapped.append((em.reshape(len(em), -1).sum(1) > 0).numpy())
    target = np.concatenate(targets)
    has_map = np.concatenate(mapped)
    print(f"{a.data}: {len(target)} pairs, {int(has_map.sum())} with a map element; {a.checkpoint}")
    print("| variant | lateral mean (m) | lateral median (m) | lateral MAE (m) | longitudinal MAE (m) | yaw MAE (deg) |")
    print("|---|---|---|---|---|---|")
    for v in variants:
        e = pose_errors(np.concatenate(preds[v]), target)[has_map]
        print(f"| {v} | {e[:, 1].mean():+.3f} | {np.median(e[:, 1]):+.3f} | {np.abs(e[:, 1]).mean():.3f} | "
              f"{np.abs(e[:, 0]).mean():.3f} | {np.degrees(np.abs(e[:, 2])).mean():.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
