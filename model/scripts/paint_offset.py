"""Where the paint is in a dataset's images, against its map's lines, across vehicle y.

A lateral bias of the network could be the data's: paint drawn beside the line the map holds.
This measures it without the network. Per sample, the six model-input images are put on a
2 cm ground grid by the IPM tables (:func:`check_ipm_alignment.ipm_grey`, the true pose, flat
ground), and each boundary or divider segment of the stored margin map (true vehicle frame)
that runs within 11.3 deg of the x axis, 1 to 6.5 m to the side, is read across y at offsets
of -0.30 to +0.30 m every 1 cm. The grey profiles (each less its own mean) are averaged per
class and side; the paint's offset from the map is the profile's peak (a parabola through its
three highest steps). numpy and safetensors only.

    python model/scripts/paint_offset.py data/tokyo-test [--samples 40]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "model"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bevloc_model.config import BevGridConfig  # noqa: E402
from bevloc_model.shard_reader import DatasetReader, MarginMap  # noqa: E402
from check_ipm_alignment import ipm_grey  # noqa: E402

GRID = BevGridConfig(x_min=-12.0, x_max=12.0, y_min=-7.0, y_max=7.0, cell_m=0.02)
OFFSETS = np.arange(-0.30, 0.3001, 0.01)
LINE_CLASSES = (0, 1)  # boundary, divider (the ragged layout's classes)
POLYLINE = 1
MAX_SLOPE = 0.2  # |dy| / length: within 11.3 deg of the x axis, so y is across the line
SIDE_M = (1.0, 6.5)  # |y| of the points read: beside the car, inside the grid
STEP_M = 0.2  # points along a segment


def segments(mm: MarginMap) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(class, a, b) of every boundary and divider polyline segment, true vehicle frame."""
    out = []
    for el in mm.elements:
        cls, shape = int(el[1]), int(el[2])
        if cls not in LINE_CLASSES or shape != POLYLINE:
            continue
        for ri in range(int(el[4]), int(el[4] + el[5])):
            p0, count = int(mm.runs[ri, 0]), int(mm.runs[ri, 1])
            pts = mm.points[p0 : p0 + count].astype(np.float64)
            out.extend((cls, a, b) for a, b in zip(pts[:-1], pts[1:]))
    return out


def profiles(grey: np.ndarray, covered: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """Grey across y at ``OFFSETS`` for points along a near-parallel segment beside the car,
    each row less its mean; None where the segment does not qualify."""
    d = b - a
    length = float(np.hypot(*d))
    if length < 0.5 or abs(d[1]) / length > MAX_SLOPE:
        return None
    t = np.arange(0.25, length - 0.25, STEP_M) / length
    q = a + t[:, None] * d
    q = q[(np.abs(q[:, 0]) < GRID.x_max - 0.5) & (np.abs(q[:, 1]) > SIDE_M[0]) & (np.abs(q[:, 1]) < SIDE_M[1])]
    if len(q) == 0:
        return None
    rows = np.clip(np.round((GRID.x_max - q[:, :1]) / GRID.cell_m - 0.5).astype(int), 0, GRID.rows - 1)
    cols = np.clip(np.round((GRID.y_max - (q[:, 1:2] + OFFSETS)) / GRID.cell_m - 0.5).astype(int), 0, GRID.cols - 1)
    rows = np.broadcast_to(rows, cols.shape)
    ok = covered[rows, cols].all(1)
    if not ok.any():
        return None
    v = grey[rows[ok], cols[ok]]
    return v - v.mean(1, keepdims=True)


def peak(profile: np.ndarray) -> float:
    """The offset of a profile's maximum, refined by a parabola through its neighbours."""
    k = int(np.argmax(profile))
    at = float(OFFSETS[k])
    if 0 < k < len(profile) - 1:
        den = profile[k - 1] - 2 * profile[k] + profile[k + 1]
        if den < 0:
            at += 0.01 * 0.5 * float(profile[k - 1] - profile[k + 1]) / float(den)
    return at


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--samples", type=int, default=40, help="evenly spread over the dataset")
    a = ap.parse_args(argv)
    reader = DatasetReader(a.data, mode="auto")
    sums: dict[tuple[int, str], np.ndarray] = {}
    counts: dict[tuple[int, str], int] = {}
    step = max(1, len(reader) // max(a.samples, 1))
    for i in list(range(0, len(reader), step))[: a.samples]:
        rows = reader.rows(i, ("vehicle_from_camera", "intrinsics"))
        grey, covered = ipm_grey(np.asarray(reader.images(i)), rows["vehicle_from_camera"], rows["intrinsics"], GRID)
        for cls, p0, p1 in segments(reader.margin_map(i)):
            v = profiles(grey, covered, p0, p1)
            if v is None:
                continue
            key = (cls, "left" if (p0[1] + p1[1]) > 0 else "right")
            sums[key] = sums.get(key, np.zeros(len(OFFSETS))) + v.sum(0)
            counts[key] = counts.get(key, 0) + len(v)
    if not sums:
        print(f"{a.data}: no line beside the car in {a.samples} samples")
        return 1
    print(f"{a.data}: paint against the map's lines across vehicle y (+ left), {a.samples} samples")
    for key in sorted(sums):
        name = ("boundary", "divider")[key[0]]
        print(f"  {name:8s} {key[1]:5s}: {counts[key]:6d} points, paint peak at {peak(sums[key] / counts[key]):+.4f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
