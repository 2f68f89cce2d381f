"""The normalisation folded into the first conv gives the trunk's features, border included."""

import pytest
import torch

from bevloc_model.fold import fold_input_norm
from bevloc_model.network import build_model


def _randomize_bn(model: torch.nn.Module) -> None:
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)


def test_folded_trunk_matches_on_random_and_extreme_images(tiny_cfg) -> None:
    torch.manual_seed(0)
    model = build_model(tiny_cfg).eval()
    _randomize_bn(model)
    folded = fold_input_norm(model.trunk)
    h, w = tiny_cfg.input.image_h, tiny_cfg.input.image_w
    images = torch.cat([
        torch.randint(0, 256, (2, h, w, 3), dtype=torch.uint8),
        torch.zeros(1, h, w, 3, dtype=torch.uint8),
        torch.full((1, h, w, 3), 255, dtype=torch.uint8),
    ])
    with torch.no_grad():
        ref, got = model.trunk(images), folded(images)
    assert ref.shape == got.shape
    assert (ref - got).abs().max().item() <= 1e-4 * max(1.0, ref.abs().max().item())
    # The border correction is needed: without it the first row and column differ.
    with torch.no_grad():
        folded.correction.c.zero_()
        bare = folded(images)
    assert (ref - bare).abs().max().item() > 1e-3


def test_a_float_input_trunk_is_refused(tiny_cfg) -> None:
    from dataclasses import replace

    cfg = replace(tiny_cfg, input=replace(tiny_cfg.input, layout="f32_nchw"))
    model = build_model(cfg)
    with pytest.raises(ValueError, match="u8_nhwc"):
        fold_input_norm(model.trunk)
