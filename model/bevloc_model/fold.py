"""Input normalisation folded into the trunk's first convolution, for export.

The trained trunk computes ``conv(pad0((x - mean) / std))`` on u8 pixels ``x``. In tract, the
per-channel Mul and Add of that normalisation cost as much as the trunk's eight convolutions
together (``bevloc profile``: 2.05 of 4.19 ms per camera), because they run on the full
input image with a broadcast. The affine map folds into the conv's weights and bias:
``W' = W / std`` (per input channel) and ``b' = b + sum(W * (-mean / std))``.

This is exact in the interior but not on the border: the conv pads its *normalised* input
with zeros, i.e. with pixel value ``mean``, while the folded conv pads raw pixels with 0. The
difference is independent of the image (each padded tap contributes a constant), so a
constant map ``C = conv(pad0(norm(0))) - folded(0)`` added after the folded conv restores the
original output exactly (up to float rounding, ~1e-6). ``C`` is zero away from the border.
"""

from __future__ import annotations

import torch
from torch import nn

from .network.trunk import Trunk


class AddConstant(nn.Module):
    """``x + c`` with a constant (exported as one Add with an initializer)."""

    c: torch.Tensor

    def __init__(self, c: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("c", c)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.c


class FoldedTrunk(nn.Module):
    """The trunk for u8 NHWC input with its normalisation inside the first conv."""

    def __init__(self, first: nn.Conv2d, correction: torch.Tensor, act: nn.Module, rest: nn.Module) -> None:
        super().__init__()
        self.first = first  # the folded conv, u8 pixels (as float) in
        self.correction = AddConstant(correction)  # the border terms, [1, C, h, w]
        self.act = act  # the first block's activation
        self.rest = rest  # every later layer of the trunk

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = image.to(torch.float32).permute(0, 3, 1, 2)
        return self.rest(self.act(self.correction(self.first(x))))


def _conv_with_bn(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    """``bn(conv(x))`` as one conv with bias (eval-mode BN statistics)."""
    folded = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding,
                       conv.dilation, conv.groups, bias=True)
    gain = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
    folded.weight.data = conv.weight * gain.view(-1, 1, 1, 1)
    folded.bias.data = (bias - bn.running_mean) * gain + bn.bias
    return folded


@torch.no_grad()
def fold_input_norm(trunk: Trunk) -> FoldedTrunk:
    """The trunk with its u8 normalisation folded into the first conv-BN-act block.

    Needs a ``u8_nhwc`` trunk whose backbone's ``body[0]`` is (Conv2d, BatchNorm2d, activation),
    the plain and the EfficientNet trunks both; anything else is refused.
    """
    if trunk.input_cfg.layout != "u8_nhwc":
        raise ValueError(f"only u8_nhwc trunks have a normalisation to fold, not {trunk.input_cfg.layout}")
    body = getattr(trunk.backbone, "body", None)
    block = body[0] if isinstance(body, nn.Sequential) and len(body) > 0 else None
    if not (isinstance(block, nn.Sequential) and len(block) == 3 and isinstance(block[0], nn.Conv2d)
            and isinstance(block[1], nn.BatchNorm2d) and block[0].groups == 1):
        raise ValueError("the trunk's first block is not (Conv2d, BatchNorm2d, activation)")
    trunk = trunk.eval()
    conv = _conv_with_bn(block[0], block[1]).eval()
    scale = trunk.norm.scale.view(1, -1, 1, 1)  # 1/std, [1, 3, 1, 1]
    shift = trunk.norm.shift.view(1, -1, 1, 1)  # -mean/std
    folded = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding,
                       bias=True)
    folded.weight.data = conv.weight * scale
    folded.bias.data = conv.bias + (conv.weight * shift).sum(dim=(1, 2, 3))
    h, w = trunk.input_cfg.image_h, trunk.input_cfg.image_w
    zero = torch.zeros(1, 3, h, w)
    correction = conv(zero * scale + shift) - folded(zero)
    if getattr(trunk.backbone, "fine_tap", None) is not None:  # the IPM's two-stage output
        return FoldedTrunk(folded, correction, block[2], _FromLayer(trunk.backbone, 1)).eval()
    rest = nn.Sequential(*list(body.children())[1:])
    tail = trunk.backbone.out
    return FoldedTrunk(folded, correction, block[2], nn.Sequential(rest, tail)).eval()


class _FromLayer(nn.Module):
    """A plain trunk from layer ``start`` on (``PlainTrunk.forward_from``)."""

    def __init__(self, backbone: nn.Module, start: int) -> None:
        super().__init__()
        self.backbone, self.start = backbone, start

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.backbone.forward_from(x, self.start)  # type: ignore[operator]
