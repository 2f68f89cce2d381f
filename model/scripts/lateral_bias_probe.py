"""Whether a city's signed lateral error follows its road geometry: by curvature and by lane
width, from the per-pair arrays `error_by_map.py --dump` writes (model/doc/experiments.md,
"Where Tokyo's error is").

    python model/scripts/lateral_bias_probe.py out/study/tokyo.npz

Curvature: per pair, the median over its boundary and divider elements near the car (points
within 8 m laterally, spanning 10 m or more along x) of the quadratic term of y = a + b x + c x^2,
vehicle frame; left above +2e-3 1/m, right below -2e-3. Lane width: the nearest line either
side of the car where the lines cross x = 2 m, shifted into the true frame by the pair's
lateral offset; pairs with a width between 2 and 5 m.
"""

from __future__ import annotations

import sys

import numpy as np

from map_class_counts import CLASS_ATTR, CLASSES

X_M, Y_M = 30.0, 15.0  # the map tensor's half-ranges (docs/formats/map-tensor.md)
LINE_CLASSES = 1  # boundary 0, divider 1


def _lines(r: dict[str, np.ndarray], i: int) -> tuple[np.ndarray, np.ndarray]:
    m = r["map"][i].astype(np.float32)
    keep = (r["vector_mask"][i] > 0.5) & (np.rint(m[..., CLASS_ATTR] * (len(CLASSES) - 1)).astype(int) <= LINE_CLASSES)
    return m, keep


def curvature(r: dict[str, np.ndarray], i: int) -> float:
    m, keep = _lines(r, i)
    cs = []
    for el in range(m.shape[0]):
        s = keep[el]
        if s.sum() < 4:
            continue
        x = np.concatenate([m[el, s, 0], m[el, s, 2]]) * X_M
        y = np.concatenate([m[el, s, 1], m[el, s, 3]]) * Y_M
        if np.ptp(x) < 10 or np.abs(y).min() > 8:
            continue
        cs.append(np.polyfit(x, y, 2)[0])
    return float(np.median(cs)) if cs else float("nan")


def lane_width(r: dict[str, np.ndarray], i: int, at_x: float = 2.0) -> float:
    m, keep = _lines(r, i)
    x0, y0, x1, y1 = (m[..., k][keep] * f for k, f in ((0, X_M), (1, Y_M), (2, X_M), (3, Y_M)))
    cross = (x0 - at_x) * (x1 - at_x) <= 0
    if not cross.any():
        return float("nan")
    f = (at_x - x0[cross]) / np.where(x1[cross] == x0[cross], 1e-6, x1[cross] - x0[cross])
    y = y0[cross] + f * (y1[cross] - y0[cross]) + float(r["target"][i, 1])
    left, right = y[y > 0.3], y[y < -0.3]
    return float(left.min() - right.max()) if len(left) and len(right) else float("nan")


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    r = dict(np.load(argv[0]))
    mapped = r["mapped"].astype(bool)
    lat = r["err"][:, 1]
    idx = np.flatnonzero(mapped)
    c = np.full(len(lat), np.nan)
    w = np.full(len(lat), np.nan)
    for i in idx:
        c[i], w[i] = curvature(r, i), lane_width(r, i)
    print(f"{mapped.sum()} mapped pairs, signed lateral error mean {lat[mapped].mean():+.4f} m")
    has_c = mapped & np.isfinite(c)
    for name, s in (("curving left", has_c & (c > 2e-3)), ("straight", has_c & (np.abs(c) <= 2e-3)),
                    ("curving right", has_c & (c < -2e-3))):
        if s.any():
            print(f"{name}: {s.sum()} pairs, signed lateral {lat[s].mean():+.4f} m")
    has_w = mapped & np.isfinite(w) & (w > 2.0) & (w < 5.0)
    for lo, hi in ((2.0, 3.0), (3.0, 3.3), (3.3, 3.6), (3.6, 5.0)):
        s = has_w & (w >= lo) & (w < hi)
        if s.any():
            print(f"lane width {lo:.1f}-{hi:.1f} m: {s.sum()} pairs, signed lateral {lat[s].mean():+.4f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
