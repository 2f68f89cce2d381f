"""BEV reduction CNN phi_R: ResNet-style basic blocks that shrink the dense BEV raster to a
short token sequence for the transformer (the paper: ResNet18, 4 blocks, to /32)."""

from __future__ import annotations

import torch
from torch import nn

from ..config import ReductionConfig
from .trunk import conv_bn_relu


class BasicBlock(nn.Module):
    """ResNet basic block: conv3x3-BN-ReLU-conv3x3-BN + shortcut, ReLU."""

    def __init__(self, cin: int, cout: int, stride: int, mid: int | None = None) -> None:
        super().__init__()
        mid = mid or cout
        self.conv1 = nn.Conv2d(cin, mid, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(mid)
        self.conv2 = nn.Conv2d(mid, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.short: nn.Module = nn.Identity()
        if stride != 1 or cin != cout:
            self.short = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + self.short(x))


class ReductionCNN(nn.Module):
    """stem (conv3x3 stride 2) -> stages of basic blocks -> 1x1 conv to ``d_model``.

    ``cfg.mids`` optionally sets each block's inner width (written by structured pruning: a
    block's inner channels are free, its outputs are tied to the residual)."""

    def __init__(self, cin: int, cfg: ReductionConfig, d_model: int) -> None:
        super().__init__()
        self.stem = conv_bn_relu(cin, cfg.stem_channels, 3, 2)
        blocks: list[nn.Module] = []
        c = cfg.stem_channels
        j = 0
        for ch, s, nb in zip(cfg.channels, cfg.strides, cfg.blocks):
            for b in range(nb):
                blocks.append(BasicBlock(c, ch, s if b == 0 else 1, cfg.mids[j] if cfg.mids else None))
                c = ch
                j += 1
        self.blocks = nn.Sequential(*blocks)
        self.proj = nn.Conv2d(c, d_model, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(self.blocks(self.stem(x)))
