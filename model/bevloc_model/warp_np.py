"""The warp tables' reference, in numpy alone: where each ego BEV cell lies in each camera's
top-view grid (the View Fusion Module's bilinear taps), as :mod:`bevloc_model.warp` describes.

Torch-free, so the runtime's parity checks run where torch is not installed (CI:
``model/scripts/check_warp_random.py``). The Rust runtime reimplements
:func:`warp_tables_numpy` and must match it bit for bit: IEEE-754 double arithmetic in a fixed
order, one correctly rounded ``sqrt``, no transcendental function
(``docs/formats/warp-tables.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .config import BevGridConfig, ModelConfig, TopViewConfig

CORNERS = 4
# Below this the optical axis is (nearly) vertical and has no ground direction.
MIN_GROUND_AXIS = 1e-6


class RigError(ValueError):
    """A rig whose cameras cannot be placed on the ground plane."""


@dataclass(frozen=True)
class WarpSpec:
    """The two grids that define the tables; everything else follows from the rig."""

    bev: BevGridConfig
    topview: TopViewConfig

    @staticmethod
    def from_model(cfg: ModelConfig) -> "WarpSpec":
        return WarpSpec(cfg.bev, cfg.topview)

    @property
    def topview_cells(self) -> int:
        return self.topview.rows * self.topview.cols


@dataclass(frozen=True)
class WarpTablesNp:
    """``index`` i64 [..., C, 4, N], ``weight`` f32 [..., C, 4, N], ``coverage`` f32 [..., N]."""

    index: NDArray[np.int64]
    weight: NDArray[np.float32]
    coverage: NDArray[np.float32]


# --------------------------------------------------------------------------------------------
# numpy (the reference)
# --------------------------------------------------------------------------------------------


def ground_axes_numpy(vfc: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(cos, sin) of the optical axis projected onto the ground, from ``[..., 7]`` poses."""
    qx, qy, qz, qw = vfc[..., 3], vfc[..., 4], vfc[..., 5], vfc[..., 6]
    ax = 2.0 * (qx * qz + qw * qy)  # R[0, 2]: camera z (optical axis) in vehicle x
    ay = 2.0 * (qy * qz - qw * qx)  # R[1, 2]
    n = np.sqrt(ax * ax + ay * ay)
    if np.any(~(n > MIN_GROUND_AXIS)):
        raise RigError("a camera's optical axis is vertical (or NaN): no ground direction")
    return ax / n, ay / n


def topview_coords_numpy(
    vfc: NDArray[np.float64], spec: WarpSpec
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Continuous top-view (row, col) of every BEV cell for every camera, and coverage.

    ``vfc``: f64 ``[..., C, 7]``. Returns ``rho``, ``kap`` f64 ``[..., C, N]`` and ``inside``
    bool ``[..., C, N]``, with N = rows * cols of the BEV grid in row-major order.
    """
    vfc = np.asarray(vfc, dtype=np.float64)
    b, t = spec.bev, spec.topview
    r = np.arange(b.rows, dtype=np.float64)
    c = np.arange(b.cols, dtype=np.float64)
    x = b.x_max - (r + 0.5) * b.cell_m  # [R]
    y = b.y_max - (c + 0.5) * b.cell_m  # [Cc]
    x = np.repeat(x, b.cols)  # row-major flat cell n = r * cols + c
    y = np.tile(y, b.rows)
    ct, st = ground_axes_numpy(vfc)
    tx = vfc[..., 0][..., None]
    ty = vfc[..., 1][..., None]
    ct = ct[..., None]
    st = st[..., None]
    dx = x - tx
    dy = y - ty
    f = ct * dx + st * dy
    lft = ct * dy - st * dx
    rho = (t.depth_m - f) / t.cell_m - 0.5
    kap = (t.half_width_m - lft) / t.cell_m - 0.5
    sf = t.wedge_slope * f
    inside = (
        (f > 0.0)
        & (lft <= sf)
        & (-lft <= sf)
        & (rho >= 0.0)
        & (rho < t.rows - 1)
        & (kap >= 0.0)
        & (kap < t.cols - 1)
    )
    return rho, kap, inside


def warp_tables_numpy(vfc: NDArray[np.float64], spec: WarpSpec) -> WarpTablesNp:
    """The reference tables for one rig ``[C, 7]`` or a batch ``[B, C, 7]`` (see README)."""
    rho, kap, inside = topview_coords_numpy(vfc, spec)
    return bilinear_taps_numpy(rho, kap, inside, spec.topview.rows, spec.topview.cols)


def bilinear_taps_numpy(
    rho: NDArray[np.float64], kap: NDArray[np.float64], inside: NDArray[np.bool_], rows: int, cols: int
) -> WarpTablesNp:
    """Four bilinear taps per cell into ``C`` stacked ``rows x cols`` grids from continuous
    (row, col) ``[..., C, N]``; cells not ``inside`` get index 0 and weight 0. Shared by the
    top-view warp and the IPM (:mod:`bevloc_model.ipm`)."""
    tv_rows, tv_cols = rows, cols
    n_cams = rho.shape[-2]
    rho = np.where(inside, rho, 0.0)
    kap = np.where(inside, kap, 0.0)
    i0f = np.floor(rho)
    j0f = np.floor(kap)
    a = rho - i0f
    bb = kap - j0f
    i0 = i0f.astype(np.int64)
    j0 = j0f.astype(np.int64)
    base = (np.arange(n_cams, dtype=np.int64) * (tv_rows * tv_cols))[:, None]
    i0w = i0 * tv_cols
    idx = np.stack(
        [base + i0w + j0, base + i0w + (j0 + 1), base + (i0w + tv_cols) + j0, base + (i0w + tv_cols) + (j0 + 1)],
        axis=-2,
    )
    one_a = 1.0 - a
    one_b = 1.0 - bb
    w = np.stack([one_a * one_b, one_a * bb, a * one_b, a * bb], axis=-2)
    ins = inside[..., None, :]
    idx64: NDArray[np.int64] = np.where(ins, idx, 0).astype(np.int64)
    w32: NDArray[np.float32] = np.where(ins, w, 0.0).astype(np.float32)
    count = inside.sum(axis=-2).astype(np.float32)
    coverage: NDArray[np.float32] = np.maximum(count, np.float32(1.0)).astype(np.float32)
    return WarpTablesNp(idx64, w32, coverage)
