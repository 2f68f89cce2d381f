"""Inverse perspective mapping: a view module that is geometry, not weights.

The shipped View Relation Module is one Linear per camera from the 8 x 20 trunk cells (1/16)
to a 64 x 64 top view: at most 160 independent values per channel spread over 4,096 ground
cells, so a stop line (0.4 m) or a dash end is smeared over metres along the road, which is
the longitudinal axis (issue 13). Here every ego BEV cell's centre, a point of the ground
plane z = 0, is projected into each camera with its extrinsics and its model-input
intrinsics, and the camera's feature map is read there with bilinear taps. Nothing is
learned, so nothing has to transfer between cities, and the feature map can be as fine as the
trunk makes it: the features are the trunk's 1/8 stage concatenated with its 1/16 output
brought to 1/8 (:func:`fine_features`).

The taps have the layout of :mod:`bevloc_model.warp_np` (``index``/``weight`` [C, 4, N],
``coverage`` [N]), with the stacked top views replaced by the stacked feature maps
``[cams * h * w, ch]``, so :meth:`bevloc_model.network.view.ViewFusion.fuse` (and the runtime's
Rust fusion) applies them unchanged. Like the warp tables: IEEE-754 binary64 in a fixed order,
one rounding to binary32 at the end, no transcendental function, so a Rust twin can match bit
for bit.

Conventions: vehicle x forward, y left, z up; ``vehicle_from_camera`` (tx, ty, tz, qx, qy, qz,
qw) maps camera (OpenCV: x right, y down, z forward) to vehicle; intrinsics (fx, fy, cx, cy)
in pixels of the model-input image with pixel centres at integers. A stride-``s`` feature cell
``(i, j)`` is centred on pixel ``(s * i, s * j)``: conv3x3 with padding 1 and stride 2 centres
output ``j`` on input ``2 j``, and 1 x 1 convs keep it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .config import BevGridConfig, ModelConfig
from .warp_np import WarpTablesNp, bilinear_taps_numpy

# A ground point must be this far in front of the camera (m, along its optical axis): closer
# (or behind) it is not imaged, or imaged so obliquely that the taps mean nothing.
MIN_DEPTH_M = 0.5


@dataclass(frozen=True)
class IpmSpec:
    """The BEV grid and the feature map the taps read (rows, cols and stride in pixels)."""

    bev: BevGridConfig
    feat_rows: int
    feat_cols: int
    stride: int

    @staticmethod
    def from_model(cfg: ModelConfig) -> "IpmSpec":
        s = fine_stride(cfg)
        h, w = cfg.input.image_h, cfg.input.image_w
        return IpmSpec(cfg.bev, _ceil_div(h, s), _ceil_div(w, s), s)

    @property
    def feat_cells(self) -> int:
        return self.feat_rows * self.feat_cols


def _ceil_div(n: int, s: int) -> int:
    return -(-n // s)


def fine_stride(cfg: ModelConfig) -> int:
    """The stride of the trunk stage the IPM reads (1/8 for the edge trunk)."""
    return 2 ** fine_stage(cfg)[1]


def fine_stage(cfg: ModelConfig) -> tuple[int, int]:
    """(index of the last trunk layer before the final halving, halvings up to it)."""
    strides = cfg.trunk.strides
    last_halving = max(i for i, s in enumerate(strides) if s == 2)
    return last_halving - 1, sum(1 for s in strides[:last_halving] if s == 2)


def ground_in_camera_numpy(
    vfc: NDArray[np.float64], bev: BevGridConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Camera-frame (x, y, z) of every BEV cell centre on the ground, ``[..., C, N]``."""
    r = np.arange(bev.rows, dtype=np.float64)
    c = np.arange(bev.cols, dtype=np.float64)
    x = np.repeat(bev.x_max - (r + 0.5) * bev.cell_m, bev.cols)  # flat cell n = r * cols + c
    y = np.tile(bev.y_max - (c + 0.5) * bev.cell_m, bev.rows)
    tx, ty, tz = (vfc[..., k][..., None] for k in range(3))
    qx, qy, qz, qw = (vfc[..., k][..., None] for k in range(3, 7))
    # The rotation's columns are the camera axes in the vehicle frame; camera = R^T (p - t).
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r10 = 2.0 * (qx * qy + qw * qz)
    r20 = 2.0 * (qx * qz - qw * qy)
    r01 = 2.0 * (qx * qy - qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r21 = 2.0 * (qy * qz + qw * qx)
    r02 = 2.0 * (qx * qz + qw * qy)
    r12 = 2.0 * (qy * qz - qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    dx = x - tx
    dy = y - ty
    dz = 0.0 - tz
    xc = r00 * dx + r10 * dy + r20 * dz
    yc = r01 * dx + r11 * dy + r21 * dz
    zc = r02 * dx + r12 * dy + r22 * dz
    return xc, yc, zc


def ipm_coords_numpy(
    vfc: NDArray[np.float64], intrinsics: NDArray[np.float64], spec: IpmSpec
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Continuous feature-map (row, col) of every BEV cell for every camera, and whether all
    four taps lie in the map with the point in front of the camera; ``[..., C, N]``."""
    vfc = np.asarray(vfc, dtype=np.float64)
    k = np.asarray(intrinsics, dtype=np.float64)
    xc, yc, zc = ground_in_camera_numpy(vfc, spec.bev)
    fx, fy, cx, cy = (k[..., j][..., None] for j in range(4))
    front = zc > MIN_DEPTH_M
    z = np.where(front, zc, 1.0)
    # Normalised coordinates first: a lens model (the Rust twin's `Distortion`) acts on them.
    u = fx * (xc / z) + cx
    v = fy * (yc / z) + cy
    s = float(spec.stride)
    rho = v / s
    kap = u / s
    inside = front & (rho >= 0.0) & (rho < spec.feat_rows - 1) & (kap >= 0.0) & (kap < spec.feat_cols - 1)
    return rho, kap, inside


def ipm_tables_numpy(vfc: NDArray[np.float64], intrinsics: NDArray[np.float64], spec: IpmSpec) -> WarpTablesNp:
    """The taps for one rig (``[C, 7]``, ``[C, 4]``) or a batch (``[B, C, 7]``, ``[B, C, 4]``)."""
    rho, kap, inside = ipm_coords_numpy(vfc, intrinsics, spec)
    return bilinear_taps_numpy(rho, kap, inside, spec.feat_rows, spec.feat_cols)
