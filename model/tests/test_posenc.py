"""Positional codes: the Fourier code separates neighbouring tokens, and a map element's code
peaks at the token it lies on."""

import torch

from bevloc_model.config import BevGridConfig
from bevloc_model.network.posenc import (X_SCALE, Y_SCALE, MapQueryPosition, fourier_embedding_2d,
                                         sine_embedding_2d)


def _cos(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.nn.functional.cosine_similarity(a, b, dim=0))


def test_fourier_separates_neighbours_where_sine_does_not() -> None:
    sine = sine_embedding_2d(15, 8, 128).reshape(15, 8, 128)
    four = fourier_embedding_2d(15, 8, 128).reshape(15, 8, 128)
    assert _cos(sine[7, 4], sine[8, 4]) > 0.99  # DETR's code: neighbours look alike
    assert _cos(four[7, 4], four[8, 4]) < 0.8
    assert _cos(four[7, 4], four[7, 5]) < 0.8
    sims = four.reshape(-1, 128) @ four[7, 4]
    assert int(torch.argmax(sims)) == 7 * 8 + 4


def test_map_query_position_peaks_at_its_token() -> None:
    grid = BevGridConfig()
    qp = MapQueryPosition(grid, (15, 8), 8, 128)
    pe = fourier_embedding_2d(15, 8, 128)
    for i, j in ((2, 1), (9, 6), (14, 0)):
        x = grid.x_max - (8 * i + 0.5) * grid.cell_m
        y = grid.y_max - (8 * j + 0.5) * grid.cell_m
        m = torch.zeros(1, 32, 128, 8)
        m[0, 0, :3, :4] = torch.tensor([x / X_SCALE, y / Y_SCALE, x / X_SCALE, y / Y_SCALE])
        vm = torch.zeros(1, 32, 128)
        vm[0, 0, :3] = 1
        code = qp(m, vm)
        assert torch.allclose(code[0, 0], pe[i * 8 + j], atol=1e-5)
        assert code[0, 1].abs().max() == 0  # an empty element has no position
