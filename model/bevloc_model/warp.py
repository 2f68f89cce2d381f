"""View Fusion Module tables: where each ego BEV cell lies in each camera's top-view grid.

The View Relation Module of camera ``k`` outputs a top-view grid in that camera's own ground
frame (:class:`bevloc_model.config.TopViewConfig`). The View Fusion Module resamples those
grids into the ego BEV grid with bilinear taps and averages the cameras covering a cell. The
taps depend only on the rig (``vehicle_from_camera``), so they are computed here, outside the
network, and enter the exported head as data: the rig is never baked into the weights, and an
extrinsic jitter (or a recalibrated car) changes only the tables.

The Rust runtime reimplements :func:`warp_tables_numpy` and must match it bit for bit, so every
step is IEEE-754 double arithmetic with a fixed order of operations, one correctly rounded
``sqrt`` and no transcendental function (those differ between maths libraries). The exact
formulas are in ``docs/formats/warp-tables.md``; this module is their reference.

The numpy reference is in :mod:`bevloc_model.warp_np` (torch-free) and re-exported here; the
torch version below is tested to equal it exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .warp_np import (
    CORNERS,
    MIN_GROUND_AXIS,
    RigError,
    WarpSpec,
    WarpTablesNp,
    ground_axes_numpy,
    topview_coords_numpy,
    warp_tables_numpy,
)

__all__ = [
    "CORNERS",
    "MIN_GROUND_AXIS",
    "RigError",
    "WarpSpec",
    "WarpTables",
    "WarpTablesNp",
    "ground_axes_numpy",
    "topview_coords_numpy",
    "warp_tables_numpy",
    "warp_tables_torch",
]


@dataclass(frozen=True)
class WarpTables:
    """Torch version of :class:`WarpTablesNp` (same shapes and dtypes)."""

    index: torch.Tensor
    weight: torch.Tensor
    coverage: torch.Tensor


# --------------------------------------------------------------------------------------------
# torch (batched, for training; no gradient needed)
# --------------------------------------------------------------------------------------------


@torch.no_grad()
def warp_tables_torch(vfc: torch.Tensor, spec: WarpSpec) -> WarpTables:
    """Same as :func:`warp_tables_numpy` on a f64 tensor ``[B, C, 7]``, on its device."""
    if vfc.dtype != torch.float64:
        raise TypeError(f"vehicle_from_camera must be float64 for exact tables, got {vfc.dtype}")
    dev = vfc.device
    b, t = spec.bev, spec.topview
    r = torch.arange(b.rows, dtype=torch.float64, device=dev)
    c = torch.arange(b.cols, dtype=torch.float64, device=dev)
    x = (b.x_max - (r + 0.5) * b.cell_m).repeat_interleave(b.cols)
    y = (b.y_max - (c + 0.5) * b.cell_m).repeat(b.rows)
    qx, qy, qz, qw = vfc[..., 3], vfc[..., 4], vfc[..., 5], vfc[..., 6]
    ax = 2.0 * (qx * qz + qw * qy)
    ay = 2.0 * (qy * qz - qw * qx)
    n = torch.sqrt(ax * ax + ay * ay)
    if bool(torch.any(~(n > MIN_GROUND_AXIS))):
        raise RigError("a camera's optical axis is vertical (or NaN): no ground direction")
    ct = (ax / n)[..., None]
    st = (ay / n)[..., None]
    tx = vfc[..., 0][..., None]
    ty = vfc[..., 1][..., None]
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
    zero = torch.zeros((), dtype=torch.float64, device=dev)
    rho = torch.where(inside, rho, zero)
    kap = torch.where(inside, kap, zero)
    i0f = torch.floor(rho)
    j0f = torch.floor(kap)
    a = rho - i0f
    bb = kap - j0f
    i0 = i0f.to(torch.int64)
    j0 = j0f.to(torch.int64)
    n_cams = vfc.shape[-2]
    base = (torch.arange(n_cams, dtype=torch.int64, device=dev) * (t.rows * t.cols))[:, None]
    i0w = i0 * t.cols
    idx = torch.stack(
        [base + i0w + j0, base + i0w + (j0 + 1), base + (i0w + t.cols) + j0, base + (i0w + t.cols) + (j0 + 1)],
        dim=-2,
    )
    one_a = 1.0 - a
    one_b = 1.0 - bb
    w = torch.stack([one_a * one_b, one_a * bb, a * one_b, a * bb], dim=-2)
    ins = inside.unsqueeze(-2)
    idx = torch.where(ins, idx, torch.zeros((), dtype=torch.int64, device=dev))
    w = torch.where(ins, w, zero).to(torch.float32)
    count = inside.sum(dim=-2).to(torch.float32)
    coverage = torch.clamp(count, min=1.0)
    return WarpTables(idx, w, coverage)
