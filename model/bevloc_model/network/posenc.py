"""2-D positional embedding of the BEV tokens (DETR's sine embedding, or learned)."""

from __future__ import annotations

import math

import torch
from torch import nn


def sine_embedding_2d(rows: int, cols: int, d: int, temperature: float = 10000.0) -> torch.Tensor:
    """[rows * cols, d]: the first d/2 channels encode the row, the last d/2 the column, each as
    interleaved sin/cos of the position normalised to (0, 2 pi] (DETR's PositionEmbeddingSine)."""
    half = d // 2
    y = torch.arange(1, rows + 1, dtype=torch.float64) / rows * 2 * math.pi
    x = torch.arange(1, cols + 1, dtype=torch.float64) / cols * 2 * math.pi
    dim_t = temperature ** (2 * (torch.arange(half, dtype=torch.float64) // 2) / half)
    py = y[:, None] / dim_t  # [rows, half]
    px = x[:, None] / dim_t  # [cols, half]
    py = torch.stack([py[:, 0::2].sin(), py[:, 1::2].cos()], dim=2).flatten(1)
    px = torch.stack([px[:, 0::2].sin(), px[:, 1::2].cos()], dim=2).flatten(1)
    pos = torch.cat([py[:, None, :].expand(rows, cols, half), px[None, :, :].expand(rows, cols, half)], dim=2)
    return pos.reshape(rows * cols, d).to(torch.float32)


class PositionalEmbedding(nn.Module):
    """[1, tokens, d]: a constant buffer (``sine``) or a parameter (``learned``)."""

    def __init__(self, kind: str, rows: int, cols: int, d: int) -> None:
        super().__init__()
        self.kind = kind
        if kind == "sine":
            self.register_buffer("pe", sine_embedding_2d(rows, cols, d)[None], persistent=False)
        else:
            self.pe = nn.Parameter(torch.randn(1, rows * cols, d) * 0.02)

    def forward(self) -> torch.Tensor:
        return self.pe
