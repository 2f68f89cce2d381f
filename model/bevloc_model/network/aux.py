"""Auxiliary BEV segmentation head (training only; never exported).

A 1x1 conv on the fused BEV features predicts the ground class of each cell, supervised by
``bev_truth`` (the map rasterised at the true pose, the frame the cameras see). The renderer
knows every cell's class, so this supervision is free; the prototype found it cheap but not
shown to matter, so it is a switch (``aux.seg``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..config import BevGridConfig

# bev_truth's grid (docs/formats/shard.md.
TRUTH_X_MAX, TRUTH_Y_MAX, TRUTH_CELL = 30.0, 15.0, 0.5


def truth_lookup(grid: BevGridConfig, truth_rows: int, truth_cols: int) -> tuple[np.ndarray, np.ndarray]:
    """For each model grid cell, the bev_truth (row, col) containing its centre (clipped)."""
    x = grid.x_max - (np.arange(grid.rows) + 0.5) * grid.cell_m
    y = grid.y_max - (np.arange(grid.cols) + 0.5) * grid.cell_m
    r = np.clip(np.floor((TRUTH_X_MAX - x) / TRUTH_CELL), 0, truth_rows - 1).astype(np.int64)
    c = np.clip(np.floor((TRUTH_Y_MAX - y) / TRUTH_CELL), 0, truth_cols - 1).astype(np.int64)
    return r, c


class SegHead(nn.Module):
    def __init__(self, cin: int, classes: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, classes, 1)

    def forward(self, bev: torch.Tensor) -> torch.Tensor:
        return self.conv(bev)


def resample_truth(truth: torch.Tensor, grid: BevGridConfig) -> torch.Tensor:
    """bev_truth u8 [B, 120, 60] -> i64 [B, rows, cols] on the model's BEV grid (nearest)."""
    r, c = truth_lookup(grid, truth.shape[1], truth.shape[2])
    if len(r) == truth.shape[1] and len(c) == truth.shape[2] and (r == np.arange(len(r))).all() \
            and (c == np.arange(len(c))).all():
        return truth.long()
    rt = torch.from_numpy(r).to(truth.device)
    ct = torch.from_numpy(c).to(truth.device)
    return truth[:, rt][:, :, ct].long()
