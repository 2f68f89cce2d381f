"""View transformer phi_V: View Relation Module (VRM) and View Fusion Module (VFM).

VRM (VPN / HDMapNet style): per camera, a Linear over the flattened feature map, H*W image
cells -> the camera's top-view cells, shared across channels. It learns the image-to-ground
relation of its camera, so there is one per camera.

VFM: the top views are resampled into the ego BEV grid with the precomputed bilinear taps of
:mod:`bevloc_model.warp` and averaged over the cameras that cover each cell. Only Gather, Mul,
Add and one Div appear in the graph: no GridSample (a slow reference loop in tract) and no
reduction over the small camera axis (a slow generic path in tract).
"""

from __future__ import annotations

import torch
from torch import nn

from ..warp import CORNERS


def _as(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """``x`` in ``like``'s dtype (bf16 under autocast), without a no-op Cast in the graph."""
    return x if x.dtype == like.dtype else x.to(like.dtype)


class ViewRelation(nn.Module):
    """``n_cams`` Linear(h*w -> topview cells) maps, each followed by ReLU."""

    def __init__(self, n_cams: int, feat_hw: tuple[int, int], topview_cells: int) -> None:
        super().__init__()
        self.hw = feat_hw[0] * feat_hw[1]
        self.maps = nn.ModuleList(nn.Linear(self.hw, topview_cells) for _ in range(n_cams))
        self.act = nn.ReLU()

    def forward(self, feats: list[torch.Tensor]) -> list[torch.Tensor]:
        """[B, C, h, w] per camera -> [B, C, topview_cells] per camera."""
        # Constant target shapes (no Shape ops in the exported graph).
        return [self.act(m(f.reshape(-1, f.shape[1], self.hw))) for m, f in zip(self.maps, feats)]


class ViewFusion(nn.Module):
    """Top views [B, C, T] x n_cams + tables -> ego BEV [B, C, rows, cols]."""

    def __init__(self, n_cams: int, bev_rows: int, bev_cols: int) -> None:
        super().__init__()
        self.n_cams, self.rows, self.cols = n_cams, bev_rows, bev_cols

    def forward(self, topviews: list[torch.Tensor], index: torch.Tensor, weight: torch.Tensor,
                coverage: torch.Tensor) -> torch.Tensor:
        """``index`` i64 [B, n_cams, 4, N] (flat into the concatenated top views of one sample),
        ``weight`` f32 [B, n_cams, 4, N], ``coverage`` f32 [B, N] (>= 1)."""
        return self.fuse(self.stack(topviews), index, weight, coverage)

    def stack(self, topviews: list[torch.Tensor]) -> torch.Tensor:
        """Top views [B, C, T] x n_cams -> [B, cams*T, C]: rows of C contiguous floats, so that
        each tap is one row gather. This is the exported view graph's output; the runtime does
        the fusion below in Rust (tract's Gather was a third of the head)."""
        return torch.cat(topviews, dim=2).transpose(1, 2)

    def fuse(self, stacked: torch.Tensor, index: torch.Tensor, weight: torch.Tensor,
             coverage: torch.Tensor) -> torch.Tensor:
        """[B, cams*T, C] + tables -> ego BEV [B, C, rows, cols]."""
        b, rows_in, ch = stacked.shape
        t = rows_in // self.n_cams
        n = index.shape[-1]
        src = stacked.reshape(b * self.n_cams * t, ch)
        offset = (torch.arange(b, device=index.device, dtype=index.dtype) * (self.n_cams * t)).view(b, 1, 1, 1)
        flat = index + offset
        if self.training:
            # One gather of all taps and a sum over the tap axis: the same values (summed in a
            # different order, ~1e-7), but one backward scatter instead of 4 x n_cams.
            g = torch.index_select(src, 0, flat.reshape(-1)).reshape(b, self.n_cams * CORNERS, n, ch)
            acc = (g * _as(weight.reshape(b, self.n_cams * CORNERS, n, 1), src)).sum(1).reshape(b * n, ch)
        else:
            # The exported form: Gather, Mul and Add per tap, no reduction over a small axis.
            acc = torch.zeros((), dtype=src.dtype, device=src.device)
            for cam in range(self.n_cams):
                for k in range(CORNERS):
                    idx = flat[:, cam, k, :].reshape(b * n)
                    w = _as(weight[:, cam, k, :].reshape(b * n, 1), src)
                    acc = acc + torch.index_select(src, 0, idx) * w
        bev = acc / _as(coverage.reshape(b * n, 1), src)
        return bev.reshape(b, n, ch).transpose(1, 2).reshape(b, ch, self.rows, self.cols)
