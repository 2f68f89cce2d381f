"""2-D positional embeddings of the BEV tokens, and the same code for map points.

``sine``: DETR's PositionEmbeddingSine (positions normalised to (0, 2 pi], temperature 1e4).
On a 15 x 8 token grid its channels hold at most one period across the grid, so neighbouring
tokens get nearly the same code (cosine similarity 0.997): attention can hardly tell them
apart by position, and the value's PE says little about *where*.

``fourier`` (the edge default): per axis, ``d / 4`` frequencies whose wavelengths run
geometrically from ``4 * max(rows, cols)`` tokens down to 2 tokens, each as sin and cos, so
neighbouring tokens differ (cosine similarity ~0.5) while far ones stay distinguishable. The
code is a function of continuous token coordinates, so a map point can be given the very
code of the place it should appear at (:func:`map_query_position`): the map query's position
and the BEV token's position are then compared in one code (Conditional-DETR's spatial query),
which is what lets the decoder read out the offset.

``learned``: a free parameter per token.

Token coordinates: token (i, j) of the reduction CNN is centred on BEV cell (stride i,
stride j) (k3 p1 stride-2 convs), and BEV cell (r, c) on x = x_max - (r + 0.5) cell,
y = y_max - (c + 0.5) cell, so a point (x, y) has token coordinates
``u = ((x_max - x) / cell - 0.5) / stride``, ``w = ((y_max - y) / cell - 0.5) / stride``.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..config import BevGridConfig

X_SCALE, Y_SCALE = 30.0, 15.0  # the map tensor's x and y attribute scaling (runtime/map/README.md)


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


def fourier_frequencies(rows: int, cols: int, d: int) -> torch.Tensor:
    """[d / 4] angular frequencies (radians per token), wavelengths 4 max(rows, cols) -> 2."""
    n = d // 4
    longest, shortest = 4.0 * max(rows, cols), 2.0
    k = torch.arange(n, dtype=torch.float64) / max(n - 1, 1)
    wavelength = longest * (shortest / longest) ** k
    return (2 * math.pi / wavelength).to(torch.float32)


def fourier_code(u: torch.Tensor, w: torch.Tensor, freqs: torch.Tensor) -> torch.Tensor:
    """Token coordinates u (row), w (column) [...] -> [..., 4 * len(freqs)]:
    sin(f u), cos(f u), sin(f w), cos(f w)."""
    au = u[..., None] * freqs
    aw = w[..., None] * freqs
    return torch.cat([au.sin(), au.cos(), aw.sin(), aw.cos()], dim=-1)


def fourier_embedding_2d(rows: int, cols: int, d: int) -> torch.Tensor:
    """[rows * cols, d]: the Fourier code of each token centre."""
    u = torch.arange(rows, dtype=torch.float32)[:, None].expand(rows, cols)
    w = torch.arange(cols, dtype=torch.float32)[None, :].expand(rows, cols)
    return fourier_code(u, w, fourier_frequencies(rows, cols, d)).reshape(rows * cols, d)


def token_coordinates(x: torch.Tensor, y: torch.Tensor, grid: BevGridConfig, stride: int
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """Metric (x, y) in the vehicle frame -> continuous token coordinates (u, w)."""
    u = ((grid.x_max - x) / grid.cell_m - 0.5) / stride
    w = ((grid.y_max - y) / grid.cell_m - 0.5) / stride
    return u, w


class PositionalEmbedding(nn.Module):
    """[1, tokens, d]: a constant buffer (``sine``, ``fourier``) or a parameter (``learned``)."""

    def __init__(self, kind: str, rows: int, cols: int, d: int) -> None:
        super().__init__()
        self.kind = kind
        if kind == "sine":
            self.register_buffer("pe", sine_embedding_2d(rows, cols, d)[None], persistent=False)
        elif kind == "fourier":
            self.register_buffer("pe", fourier_embedding_2d(rows, cols, d)[None], persistent=False)
        else:
            self.pe = nn.Parameter(torch.randn(1, rows * cols, d) * 0.02)

    def forward(self) -> torch.Tensor:
        return self.pe


class MapQueryPosition(nn.Module):
    """The positional code of each map element in the BEV tokens' own Fourier code: the mean,
    over the element's vector start and end points (initial vehicle frame), of the code at the
    point's token coordinates. [B, E, V, A] + vector mask [B, E, V] -> [B, E, d] (zero for an
    empty element). Masks multiply; nothing but Mul, Add, Sin, Cos, ReduceSum and one Div."""

    freqs: torch.Tensor

    def __init__(self, grid: BevGridConfig, token_hw: tuple[int, int], stride: int, d: int) -> None:
        super().__init__()
        self.grid, self.stride = grid, stride
        self.register_buffer("freqs", fourier_frequencies(*token_hw, d), persistent=False)

    def forward(self, m: torch.Tensor, vector_mask: torch.Tensor) -> torch.Tensor:
        xs = torch.stack([m[..., 0], m[..., 2]], dim=-1) * X_SCALE  # [B, E, V, 2] start, end
        ys = torch.stack([m[..., 1], m[..., 3]], dim=-1) * Y_SCALE
        u, w = token_coordinates(xs, ys, self.grid, self.stride)
        code = fourier_code(u, w, self.freqs)  # [B, E, V, 2, d]
        vm = vector_mask[..., None, None]
        total = (code * vm).sum(dim=(2, 3))
        count = vector_mask.sum(dim=2, keepdim=True) * 2.0
        return total / (count + 1e-6)
