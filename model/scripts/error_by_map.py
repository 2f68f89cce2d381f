"""Where a checkpoint's error is: by how much map the pair holds, its signed bias and its shrinkage
(model/doc/experiments.md, "Where Tokyo's error is").

    python model/scripts/error_by_map.py --checkpoint model/checkpoints/matching.pt \
        --data data/tokyo-test [--dump out/study/tokyo.npz]

Per pair (the dataset's stored deviations, every pair unless ``--max-pairs``), the torch model's
error is binned by the boundaries and dividers its map tensor holds (an element counted as the
class of most of its written vectors, as `map_class_counts.py` does). Only pairs with a map
element count (the runtime passes the others through unconstrained). Also printed: the mean
and median signed error per axis (a bias the whole city shares shows here), the slope of
predicted against true offset (below 1: the estimate shrinks toward the initial pose) and the
share of lateral error in the worst tenth of the pairs. ``--dump`` keeps the per-pair arrays
(``--from-dump`` reads them back instead of running the model).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from map_class_counts import class_counts

BINS = ((1, 4), (4, 8), (8, 12), (12, 18), (18, 1000))
AXES = ("lon", "lat", "yaw")


def predict_pairs(checkpoint: str, data: str, max_pairs: int | None) -> dict[str, np.ndarray]:
    """delta, target, err [N, 3], mapped [N] and the map tensors of every pair (torch, CPU)."""
    import torch

    from bevloc_model.checkpoint import load_model
    from bevloc_model.data import all_pairs, dataset_for
    from bevloc_model.inference import PairView, loader, predict
    from bevloc_model.metrics import pose_errors

    torch.set_num_threads(2)
    model, _ = load_model(checkpoint)
    cfg = model.cfg
    ds = dataset_for(cfg, data)
    pairs = all_pairs(len(ds), ds.k, max_pairs)
    out = predict(model, loader(PairView(ds, pairs), 16, 1), torch.device("cpu"), False)
    maps, emask, vmask = [], [], []
    for i, k in pairs:
        r = ds.read(i, ("map", "element_mask", "vector_mask"))
        maps.append(r["map"][k].astype(np.float16))
        emask.append(r["element_mask"][k])
        vmask.append(r["vector_mask"][k])
    return {"delta": out["delta"], "target": out["target"], "mapped": out["mapped"],
            "err": pose_errors(out["delta"], out["target"]), "map": np.stack(maps),
            "element_mask": np.stack(emask), "vector_mask": np.stack(vmask)}


def lines_per_pair(r: dict[str, np.ndarray]) -> np.ndarray:
    """Boundaries plus dividers in each pair's map tensor."""
    return np.array([class_counts(r["map"][i].astype(np.float32), r["element_mask"][i], r["vector_mask"][i])[0][:2].sum()
                     for i in range(len(r["map"]))])


def report(r: dict[str, np.ndarray]) -> str:
    m = r["mapped"].astype(bool)
    e, t, d = r["err"][m], r["target"][m].astype(np.float64), r["delta"][m].astype(np.float64)
    deg = np.array([1.0, 1.0, 180.0 / np.pi])
    lines = lines_per_pair(r)[m]
    out = [f"{m.sum()} of {len(m)} pairs hold a map element; MAE lon / lat / yaw "
           f"{' / '.join(f'{v:.3f}' for v in np.abs(e).mean(0) * deg)} (m, m, deg)",
           "", "| boundaries + dividers | pairs | lateral MAE [p90] (m) | longitudinal MAE (m) | yaw MAE (deg) | share of lateral error |",
           "|---|---|---|---|---|---|"]
    total = np.abs(e[:, 1]).sum()
    for lo, hi in BINS:
        s = (lines >= lo) & (lines < hi)
        if not s.any():
            continue
        a = np.abs(e[s])
        label = f"{lo}-{hi - 1}" if hi < 1000 else f"{lo} or more"
        out.append(f"| {label} | {s.sum()} | {a[:, 1].mean():.3f} [{np.percentile(a[:, 1], 90):.3f}] | "
                   f"{a[:, 0].mean():.3f} | {np.degrees(a[:, 2]).mean():.3f} | {a[:, 1].sum() / total:.0%} |")
    out.append("")
    for j, name in enumerate(AXES):
        slope, icpt = np.polyfit(t[:, j], d[:, j], 1)
        out.append(f"{name}: signed error mean {e[:, j].mean() * deg[j]:+.4f}, median {np.median(e[:, j]) * deg[j]:+.4f}; "
                   f"predicted = {slope:.3f} x true {icpt * deg[j]:+.4f}")
    lat = np.sort(np.abs(e[:, 1]))[::-1]
    out.append(f"worst tenth of the pairs: {lat[: len(lat) // 10].sum() / lat.sum():.0%} of the lateral error; "
               f"lateral MAE with the mean bias removed {np.abs(e[:, 1] - e[:, 1].mean()).mean():.4f}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint")
    src.add_argument("--from-dump", type=Path, help="the arrays a --dump wrote")
    ap.add_argument("--data", help="the dataset (with --checkpoint)")
    ap.add_argument("--max-pairs", type=int, default=None)
    ap.add_argument("--dump", type=Path, help="write the per-pair arrays here (.npz)")
    a = ap.parse_args(argv)
    if a.from_dump:
        r = dict(np.load(a.from_dump))
    else:
        if not a.data:
            ap.error("--checkpoint needs --data")
        r = predict_pairs(a.checkpoint, a.data, a.max_pairs)
        if a.dump:
            a.dump.parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(a.dump, **r)
    print(report(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
