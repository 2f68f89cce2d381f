"""The IPM's geometry against the renderer: the images put on the ground by the IPM tables
must show paint where the renderer's ``bev_truth`` says paint is.

For each sample of a dataset, the grey level of its six model-input images is read at every
BEV cell through :func:`bevloc_model.ipm.ipm_tables_numpy` (stride 1: the image itself is the
"feature map") and averaged over the cameras that see the cell, exactly as the view fusion
does; then the mean grey level per ``bev_truth`` class is taken over the covered cells. The
check passes when lane markings, stop lines and crossings are each brighter than the road by
``--margin`` grey levels (of 255) on average: a flipped axis, a wrong intrinsic, a frame
mix-up or an off-by-a-row in the tables puts road under the paint and fails it. numpy and
safetensors only (no torch), so CI runs it on a freshly written dataset:

  python3 model/scripts/check_ipm_alignment.py DATASET [--samples 20] [--margin 15]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "model"))
from bevloc_model.config import BevGridConfig  # noqa: E402
from bevloc_model.ipm import IpmSpec, ipm_tables_numpy  # noqa: E402
from bevloc_model.shard_reader import DatasetReader  # noqa: E402

CLASSES = ("offroad", "sidewalk", "road", "curb", "lane marking", "stop line", "crossing")
PAINT = (4, 5, 6)
ROAD = 2


def ipm_grey(images: np.ndarray, vfc: np.ndarray, intr: np.ndarray, bev: BevGridConfig) -> tuple[np.ndarray, np.ndarray]:
    """(grey level per BEV cell [rows, cols], covered [rows, cols]) of one sample's images."""
    n_cams, h, w, _ = images.shape
    t = ipm_tables_numpy(vfc, intr, IpmSpec(bev, h, w, 1))
    grey = images.astype(np.float64).mean(-1).reshape(-1)  # the stacked "feature maps", 1 channel
    acc = np.zeros(t.coverage.shape, np.float64)
    for k in range(n_cams):
        for q in range(4):
            acc += grey[t.index[k, q]] * t.weight[k, q]
    covered = (t.weight.sum(axis=1) > 0).any(axis=0)
    return (acc / t.coverage).reshape(bev.rows, bev.cols), covered.reshape(bev.rows, bev.cols)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--margin", type=float, default=15.0, help="grey levels paint must exceed road by")
    a = ap.parse_args(argv)
    reader = DatasetReader(a.data, mode="auto")
    lay = reader.meta["layout"]
    bev = BevGridConfig()
    if (lay["bev_h"], lay["bev_w"]) != (bev.rows, bev.cols):
        print(f"{a.data}: bev_truth is {lay['bev_h']} x {lay['bev_w']}, the check reads {bev.rows} x {bev.cols}")
        return 1
    count = min(a.samples, len(reader))
    sums = np.zeros(len(CLASSES))
    cells = np.zeros(len(CLASSES))
    for i in range(count):
        rows = reader.rows(i, ("vehicle_from_camera", "intrinsics", "bev_truth"))
        g, cov = ipm_grey(np.asarray(reader.images(i)), rows["vehicle_from_camera"], rows["intrinsics"], bev)
        truth = np.asarray(rows["bev_truth"])
        for c in range(len(CLASSES)):
            m = cov & (truth == c)
            sums[c] += g[m].sum()
            cells[c] += m.sum()
    mean = np.where(cells > 0, sums / np.maximum(cells, 1), np.nan)
    print(f"{a.data}: {count} samples, mean grey level per class on covered cells:")
    for c, name in enumerate(CLASSES):
        print(f"  {name:13s} {mean[c]:6.1f}  ({int(cells[c])} cells)")
    bad = [CLASSES[c] for c in PAINT if cells[c] > 0 and not mean[c] >= mean[ROAD] + a.margin]
    if cells[ROAD] == 0 or all(cells[c] == 0 for c in PAINT):
        print("no road or no paint in view: nothing to check")
        return 1
    if bad:
        print(f"misaligned: {', '.join(bad)} not {a.margin} grey levels brighter than road ({mean[ROAD]:.1f})")
        return 1
    print(f"aligned: every paint class at least {a.margin} grey levels brighter than road")
    return 0


if __name__ == "__main__":
    sys.exit(main())
