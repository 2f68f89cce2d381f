"""The auxiliary cross-attention target: geometry, normalisation, and the head's probabilities."""

import math

import torch

from bevloc_model.config import BevGridConfig
from bevloc_model.network import build_model
from bevloc_model.network.attn_target import X_SCALE, Y_SCALE, attention_loss, attention_target

GRID = BevGridConfig()  # 120 x 60 cells of 0.5 m
TOKENS, STRIDE = (15, 8), 8


def _one_point_map(x: float, y: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One element holding one vector whose start and end are both (x, y) in the initial frame."""
    m = torch.zeros(1, 32, 128, 8)
    m[0, 0, 0, :4] = torch.tensor([x / X_SCALE, y / Y_SCALE, x / X_SCALE, y / Y_SCALE])
    vm = torch.zeros(1, 32, 128)
    vm[0, 0, 0] = 1
    em = torch.zeros(1, 32)
    em[0, 0] = 1
    return m, vm, em


def _token_centre(i: int, j: int) -> tuple[float, float]:
    return GRID.x_max - (STRIDE * i + 0.5) * GRID.cell_m, GRID.y_max - (STRIDE * j + 0.5) * GRID.cell_m


def test_point_on_a_token_centre_puts_all_mass_there() -> None:
    x, y = _token_centre(4, 3)
    m, vm, em = _one_point_map(x, y)
    t, valid = attention_target(m, vm, em, torch.zeros(1, 3), GRID, TOKENS, STRIDE)
    assert valid[0, 0] == 1 and valid[0, 1:].sum() == 0
    assert torch.argmax(t[0, 0]) == 4 * 8 + 3
    assert float(t[0, 0, 4 * 8 + 3]) > 0.999


def test_target_moves_the_point_into_the_true_frame() -> None:
    """A point at token (4, 3) in the initial frame; the true pose is 2 m ahead and 2 m to the
    left of the initial one, so in the true frame the point lies 2 m behind and 2 m to the right:
    half a token further down (+0.5 rows) and half a token right (+0.5 columns)."""
    x, y = _token_centre(4, 3)
    m, vm, em = _one_point_map(x, y)
    t, _ = attention_target(m, vm, em, torch.tensor([[2.0, 2.0, 0.0]]), GRID, TOKENS, STRIDE)
    for i, j in ((4, 3), (5, 3), (4, 4), (5, 4)):
        assert math.isclose(float(t[0, 0, i * 8 + j]), 0.25, abs_tol=1e-5)


def test_rotation_about_the_vehicle_origin() -> None:
    """A true pose turned 90 degrees left sees a point ahead (10 m, 0) on its right (0, -10)."""
    m, vm, em = _one_point_map(10.0, 0.0)
    t, _ = attention_target(m, vm, em, torch.tensor([[0.0, 0.0, math.pi / 2]]), GRID, TOKENS, STRIDE)
    want_u = ((GRID.x_max - 0.0) / GRID.cell_m - 0.5) / STRIDE
    want_w = ((GRID.y_max + 10.0) / GRID.cell_m - 0.5) / STRIDE
    rows = torch.arange(15).repeat_interleave(8).float()
    cols = torch.arange(8).repeat(15).float()
    assert math.isclose(float((t[0, 0] * rows).sum()), want_u, abs_tol=1e-4)
    assert math.isclose(float((t[0, 0] * cols).sum()), want_w, abs_tol=1e-4)


def test_point_outside_the_grid_is_not_valid() -> None:
    m, vm, em = _one_point_map(45.0, 0.0)
    t, valid = attention_target(m, vm, em, torch.zeros(1, 3), GRID, TOKENS, STRIDE)
    assert valid.sum() == 0 and t.abs().sum() == 0


def test_loss_is_lowest_when_attention_matches(edge_cfg) -> None:
    tgt = torch.zeros(1, 2, 6)
    tgt[0, :, 2] = 1.0
    valid = torch.ones(1, 2)
    good = torch.full((1, 4, 2, 6), 0.01)
    good[..., 2] = 0.95
    flat = torch.full((1, 4, 2, 6), 1 / 6)
    assert attention_loss([good], tgt, valid) < attention_loss([flat], tgt, valid)
    assert math.isclose(float(attention_loss([flat], tgt, valid)), math.log(6), rel_tol=1e-5)


def test_head_returns_cross_attention_only_with_aux(edge_cfg) -> None:
    from bevloc_model.macs import random_map
    from bevloc_model.rig import default_rig

    model = build_model(edge_cfg)
    g = torch.Generator().manual_seed(0)
    imgs = torch.randint(0, 256, (1, 6, 128, 320, 3), dtype=torch.uint8, generator=g)
    vfc = torch.from_numpy(default_rig())[None]
    m, em, vm = random_map(1, edge_cfg, g)
    out = model(imgs, vfc, m, em, vm, with_aux=True)
    assert out.cross_attn is not None and len(out.cross_attn) == edge_cfg.transformer.decoder_layers
    assert out.cross_attn[0].shape == (1, edge_cfg.transformer.heads, 32, 30 * 15)
    assert model(imgs, vfc, m, em, vm).cross_attn is None
