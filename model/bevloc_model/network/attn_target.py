"""Auxiliary cross-attention supervision (training only; never exported).

Why: a DETR-style decoder learns *where to look* and *what to read there* at once, and at
initialisation its attention is uniform, so a query reads the mean of all BEV tokens and the
pose loss has no gradient that points at the right token: the "predict zero" plateau. The
renderer knows the true pose, so the place where each map element shows up in the BEV is
known exactly in training. This module turns it into a target distribution over the BEV
tokens, per map query, and the loss asks the decoder's cross-attention (mean over heads) to
match it. The pose head, its loss and the exported graph are unchanged.

Geometry. The map tensor holds each vector's start and end point in the *initial* vehicle
frame, scaled (x / ``X_SCALE``, y / ``Y_SCALE``, runtime/map/README.md). The target
``init_from_true`` = (dx, dy, dyaw) maps them into the true frame, the frame the cameras
saw: ``p_true = R(dyaw)^T (p_init - t)``. BEV cell (r, c) has its centre at
``x = x_max - (r + 0.5) cell``, ``y = y_max - (c + 0.5) cell`` (:class:`BevGridConfig`), and
token (i, j) of the reduction CNN (``stride`` cells per token, k3 p1 stride-2 convs) is
centred on cell (stride i, stride j). Each point is splatted bilinearly onto the four nearest
token centres, so the target keeps sub-token position; an element's target is its splat
normalised to sum 1. Elements with no point inside the grid are left out of the loss.
"""

from __future__ import annotations

import torch

from ..config import BevGridConfig
from .posenc import X_SCALE, Y_SCALE, token_coordinates


def attention_target(m: torch.Tensor, vector_mask: torch.Tensor, element_mask: torch.Tensor,
                     target: torch.Tensor, grid: BevGridConfig, token_hw: tuple[int, int],
                     stride: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(target [B, E, rows * cols] summing to 1 per valid element, valid [B, E] in {0, 1}).

    ``m`` [B, E, V, A], ``vector_mask`` [B, E, V], ``element_mask`` [B, E], ``target``
    [B, 3] (m, m, rad)."""
    b, e, v, _ = m.shape
    rows, cols = token_hw
    m = m.float()
    pts = torch.stack([
        torch.stack([m[..., 0] * X_SCALE, m[..., 1] * Y_SCALE], -1),
        torch.stack([m[..., 2] * X_SCALE, m[..., 3] * Y_SCALE], -1),
    ], dim=3).reshape(b, e, v * 2, 2)  # start and end points, initial frame
    w_pt = (vector_mask.float() * element_mask.float()[..., None]).repeat_interleave(2, dim=2)
    t = target.float()
    c, s = torch.cos(t[:, 2]), torch.sin(t[:, 2])
    px = pts[..., 0] - t[:, 0, None, None]
    py = pts[..., 1] - t[:, 1, None, None]
    x = c[:, None, None] * px + s[:, None, None] * py  # R^T (p - t)
    y = -s[:, None, None] * px + c[:, None, None] * py
    u, w = token_coordinates(x, y, grid, stride)  # token i is centred on cell stride * i
    u0, w0 = torch.floor(u), torch.floor(w)
    fu, fw = u - u0, w - w0
    out = torch.zeros(b, e, rows * cols, device=m.device)
    for du, dw, wt in ((0, 0, (1 - fu) * (1 - fw)), (1, 0, fu * (1 - fw)),
                       (0, 1, (1 - fu) * fw), (1, 1, fu * fw)):
        r, cc = u0 + du, w0 + dw
        inside = (r >= 0) & (r < rows) & (cc >= 0) & (cc < cols)
        idx = (r.clamp(0, rows - 1) * cols + cc.clamp(0, cols - 1)).long()
        out.scatter_add_(2, idx, wt * w_pt * inside.float())
    total = out.sum(-1)
    valid = (total > 1e-3).float()
    return out / total.clamp_min(1e-6)[..., None], valid


def attention_loss(probs: list[torch.Tensor], target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of each layer's head-mean attention [B, h, E, N] against ``target``
    [B, E, N], averaged over valid elements and over layers."""
    n = valid.sum().clamp_min(1.0)
    losses = []
    for p in probs:
        pm = p.float().mean(1).clamp_min(1e-6)
        ce = -(target * pm.log()).sum(-1)
        losses.append((ce * valid).sum() / n)
    return torch.stack(losses).mean()
