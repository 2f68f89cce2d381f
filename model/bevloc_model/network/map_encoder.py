"""Semantic map encoder (VectorNet / PointNet style): one query per map element.

Each vector goes through a shared MLP; a max-pool over the element's vectors gives the
element's global feature; the next round sees each vector's feature plus that global one,
repeated ``len(channels)`` times. The final pooled feature, projected to d, is the element's
map query.

Masks are applied by multiplication, never by a -1e9 fill: a -1e9 that reaches a quantized op
wrecks int8 calibration. Each round ends in ReLU, so every feature is >= 0 and a zeroed
(padded) vector can never win a max-pool: ``max(h * mask)`` is the max over the real vectors
(0 for an empty element). Padded slots are zeroed at the input, so whatever they hold
cannot change the output. ``Linear(cat[h, pool])`` is written as ``La(h) + Lb(pool)`` with a
broadcast add (the concat form crashes tract's optimiser).
"""

from __future__ import annotations

import torch
from torch import nn

from ..config import MapEncoderConfig


class MapRound(nn.Module):
    """ReLU(LN(La(h) + Lb(pool))) * mask, then the masked max-pool over vectors."""

    def __init__(self, cin: int, cout: int, with_pool: bool) -> None:
        super().__init__()
        self.la = nn.Linear(cin, cout)
        self.lb = nn.Linear(cin, cout, bias=False) if with_pool else None
        self.norm = nn.LayerNorm(cout)
        self.act = nn.ReLU()

    def forward(self, h: torch.Tensor, pool: torch.Tensor | None, vmask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """h [B, E, V, cin], pool [B, E, 1, cin] or None, vmask [B, E, V, 1]."""
        y = self.la(h)
        if self.lb is not None and pool is not None:
            y = y + self.lb(pool)
        y = self.act(self.norm(y)) * vmask
        return y, torch.amax(y, dim=2, keepdim=True)


class MapEncoder(nn.Module):
    """map [B, E, V, A], element_mask [B, E], vector_mask [B, E, V] -> queries [B, E, d]
    (zero for padded elements)."""

    def __init__(self, attrs: int, cfg: MapEncoderConfig, d_model: int) -> None:
        super().__init__()
        rounds: list[MapRound] = []
        cin = attrs
        for i, c in enumerate(cfg.channels):
            rounds.append(MapRound(cin, c, with_pool=i > 0))
            cin = c
        self.rounds = nn.ModuleList(rounds)
        self.proj = nn.Linear(cin, d_model)

    def forward(self, m: torch.Tensor, element_mask: torch.Tensor, vector_mask: torch.Tensor) -> torch.Tensor:
        vm = vector_mask.unsqueeze(-1)
        h = m * vm
        pool: torch.Tensor | None = None
        for r in self.rounds:
            h, pool = r(h, pool, vm)
        assert pool is not None
        q = self.proj(pool.squeeze(2))
        return q * element_mask.unsqueeze(-1)
