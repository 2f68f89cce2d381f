"""Pose loss: known values, the alpha weighting, zero at the target."""

import math

import pytest
import torch

from bevloc_model.config import LossConfig
from bevloc_model.loss import pose_loss, total_loss

SCALE = torch.tensor([2.0, 1.0, math.radians(2.0)])


def s1(e: float, beta: float) -> float:
    e = abs(e)
    return 0.5 * e * e / beta if e < beta else e - 0.5 * beta


def test_zero_at_target() -> None:
    t = torch.tensor([[1.0, -0.5, 0.01], [-2.0, 1.0, -0.03]])
    for kind in ("normalized", "paper"):
        total, x, y, yaw = pose_loss(t.clone(), t, SCALE, LossConfig(kind=kind))
        assert float(total) == 0.0 and float(x) == float(y) == float(yaw) == 0.0


def test_normalized_known_values() -> None:
    cfg = LossConfig()  # beta 0.1, ranges 2 m, 1 m, 2 deg
    pred = torch.tensor([[1.0, 0.02, math.radians(1.0)]])
    tgt = torch.zeros(1, 3)
    total, x, y, yaw = pose_loss(pred, tgt, SCALE, cfg)
    assert float(x) == pytest.approx(s1(0.5, 0.1))  # 1 m / 2 m = 0.5: linear regime
    assert float(y) == pytest.approx(s1(0.02, 0.1))  # 0.02: quadratic regime
    assert float(yaw) == pytest.approx(s1(0.5, 0.1), rel=1e-5)
    assert float(total) == pytest.approx(float(x + y + yaw))


def test_paper_alpha_weighting() -> None:
    cfg = LossConfig(kind="paper", alpha=0.04, paper_beta=1.0)
    tgt = torch.zeros(1, 3)
    _, x, y, yaw = pose_loss(torch.tensor([[3.0, 0.0, 0.0]]), tgt, SCALE, cfg)
    assert float(x) == pytest.approx(0.04 * (3.0 - 0.5)) and float(y) == 0 and float(yaw) == 0
    _, x, _, yaw = pose_loss(torch.tensor([[0.0, 0.0, 3.0]]), tgt, SCALE, cfg)
    assert float(yaw) == pytest.approx(3.0 - 0.5) and float(x) == 0
    # the same error costs alpha times as much in translation as in rotation
    _, x, _, _ = pose_loss(torch.tensor([[0.5, 0.0, 0.0]]), tgt, SCALE, cfg)
    _, _, _, yaw = pose_loss(torch.tensor([[0.0, 0.0, 0.5]]), tgt, SCALE, cfg)
    assert float(x) == pytest.approx(0.04 * float(yaw))


def test_translation_weight() -> None:
    tgt = torch.zeros(1, 3)
    pred = torch.tensor([[1.0, 1.0, 0.0]])
    a = pose_loss(pred, tgt, SCALE, LossConfig(translation_weight=1.0))[0]
    b = pose_loss(pred, tgt, SCALE, LossConfig(translation_weight=0.5))[0]
    assert float(b) == pytest.approx(0.5 * float(a))


def test_aux_seg_term() -> None:
    logits = torch.zeros(2, 7, 4, 3)
    truth = torch.zeros(2, 4, 3, dtype=torch.long)
    t = torch.zeros(2, 3)
    parts = total_loss(t, t, SCALE, LossConfig(aux_seg_weight=0.5), logits, truth)
    assert float(parts.seg) == pytest.approx(math.log(7))
    assert float(parts.total) == pytest.approx(0.5 * math.log(7))
