"""Pose decoder: shared MLP over the transformed queries, masked max-pool, MLP to 3 values.

The max-pool makes the pose a permutation-invariant function of the map elements. Padded
queries are excluded by multiplying with the element mask after a ReLU (features >= 0, so a
zeroed slot never wins the max). The raw output is in units of the target ranges (dx/2 m,
dy/1 m, dyaw/2 deg), the scale the loss works in; ``delta = raw * scale`` gives metres and
radians, which is what the exported head returns.
"""

from __future__ import annotations

import torch
from torch import nn


class PoseDecoder(nn.Module):
    scale: torch.Tensor

    def __init__(self, d: int, hidden: int, scale: tuple[float, float, float]) -> None:
        super().__init__()
        self.shared = nn.Sequential(nn.Linear(d, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 3))
        self.register_buffer("scale", torch.tensor(scale, dtype=torch.float32).view(1, 3), persistent=False)

    def forward(self, q: torch.Tensor, element_mask: torch.Tensor) -> torch.Tensor:
        """q [B, E, d] -> raw [B, 3] in target-range units (``delta = raw * self.scale``)."""
        h = self.shared(q) * element_mask.unsqueeze(-1)
        return self.head(torch.amax(h, dim=1))
