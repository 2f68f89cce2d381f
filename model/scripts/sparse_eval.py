"""A checkpoint on a dataset whose maps are cut to a few elements (the images untouched): how it
localizes when the map holds much less than the cameras see, as on Tokyo's unpainted roads
whose edges are not mapped (model/doc/experiments.md, "Where Tokyo's error is").

    python model/scripts/sparse_eval.py --checkpoint model/checkpoints/matching.pt \
        --data data/towns-val --pairs 300 [--keep 0.05 0.3] [--seed 5]

Each pair's deviation is the reader's fixed one (``deviations="fixed"``, the same for every
checkpoint), and its margin map keeps a share of its elements uniform in ``--keep`` (at least
one; `map_dropout.ElementDropout` with probability 1 and ``--seed``), so two checkpoints are
measured on the same sparse maps. ``--keep 1 1`` is the full map at the same deviations.
Prints MAE per axis and the lateral p90 on the pairs whose cut map still holds an element.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--pairs", type=int, default=300, help="evenly spread samples")
    ap.add_argument("--keep", type=float, nargs=2, default=(0.05, 0.3), metavar=("LOW", "HIGH"))
    ap.add_argument("--seed", type=int, default=5)
    a = ap.parse_args(argv)

    import torch

    from bevloc_model.checkpoint import load_model
    from bevloc_model.data import all_pairs, dataset_for
    from bevloc_model.inference import PairView, loader, predict
    from bevloc_model.map_dropout import ElementDropout
    from bevloc_model.metrics import pose_errors

    torch.set_num_threads(2)
    model, _ = load_model(a.checkpoint)
    cfg = model.cfg
    try:
        enc = ElementDropout(1.0, (a.keep[0], a.keep[1]), seed=a.seed)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    ds = dataset_for(cfg, a.data, deviations="fixed", encoder=enc)
    out = predict(model, loader(PairView(ds, all_pairs(len(ds), ds.k, a.pairs)), 16, 1), torch.device("cpu"), False)
    e = np.abs(pose_errors(out["delta"], out["target"]))
    m = out["mapped"].astype(bool)
    print(f"{a.checkpoint} on {a.data}, elements kept {a.keep[0]}-{a.keep[1]}: {m.sum()} of {len(m)} pairs mapped; "
          f"MAE lon {e[m, 0].mean():.3f} m, lat {e[m, 1].mean():.3f} m [p90 {np.percentile(e[m, 1], 90):.3f}], "
          f"yaw {np.degrees(e[m, 2]).mean():.3f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
