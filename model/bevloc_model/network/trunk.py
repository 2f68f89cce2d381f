"""Image backbone phi_I, run once per camera (batch 1 at inference).

Why per camera: tract runs six batch-1 calls faster than one batch-6 call (it inserts a
transpose after every 1x1 conv at batch 6), and the camera count then stays out of the graph.
The edge trunk is a plain conv3x3-BN-ReLU stack: dense 3x3 convs and ReLU are tract's fast
path, depthwise convs and SiLU its weak spots. The paper's trunk is EfficientNet-B0.
"""

from __future__ import annotations

import torch
from torch import nn

from ..config import InputConfig, TrunkConfig


def conv_bn_relu(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    """Conv (no bias: BN follows), BN, ReLU; BN folds into the conv at export."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class InputNorm(nn.Module):
    """Pixels as the runtime has them -> normalised NCHW float.

    ``u8_nhwc``: uint8 [N, H, W, 3] -> cast, NHWC->NCHW, ``(x - mean) / std`` written as
    ``x * (1/std) + (-mean/std)`` (one Mul, one Add). ``f32_nchw``: the input is already
    normalised, nothing is done.
    """

    scale: torch.Tensor
    shift: torch.Tensor

    def __init__(self, cfg: InputConfig) -> None:
        super().__init__()
        self.layout = cfg.layout
        std = torch.tensor(cfg.std, dtype=torch.float32)
        mean = torch.tensor(cfg.mean, dtype=torch.float32)
        self.register_buffer("scale", (1.0 / std).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("shift", (-mean / std).view(1, 3, 1, 1), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.layout == "f32_nchw":
            return x
        x = x.to(torch.float32).permute(0, 3, 1, 2)
        return x * self.scale + self.shift


def upsample2_matrix(n_out: int, n_in: int) -> torch.Tensor:
    """[n_out, n_in]: a stride-2s map sampled at the centres of a stride-s map's cells.

    Cell ``j`` of the finer map is centred on pixel ``s j``, cell ``J`` of the coarser on
    ``2 s J`` (conv3x3, padding 1, stride 2 centres output ``J`` on input ``2 J``), so fine cell
    ``j`` reads coarse position ``j / 2``: one cell for even ``j``, the mean of two for odd ``j``
    (the last one clamped). ``F.interpolate`` would read ``j / 2 - 1/4``, a quarter cell off.
    """
    u = torch.zeros(n_out, n_in)
    for j in range(n_out):
        lo, hi = min(j // 2, n_in - 1), min((j + 1) // 2, n_in - 1)
        u[j, lo] += 0.5
        u[j, hi] += 0.5
    return u


class PlainTrunk(nn.Module):
    """conv3x3-BN-ReLU layers (``channels``/``strides``) then a 1x1 conv-BN-ReLU to
    ``out_channels``. With ``fine_tap`` (the IPM view, :mod:`bevloc_model.ipm`) the output is
    layer ``fine_tap``'s map (stride 1/8 for the edge trunk) concatenated with the 1/16 output
    brought to its cells (:func:`upsample2_matrix`): fine ground detail and the deep features."""

    up_rows: torch.Tensor
    up_cols: torch.Tensor

    def __init__(self, cfg: TrunkConfig, fine_tap: int | None = None, image_hw: tuple[int, int] = (0, 0)) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        cin = 3
        for cout, s in zip(cfg.channels, cfg.strides):
            layers.append(conv_bn_relu(cin, cout, 3, s))
            cin = cout
        self.body = nn.Sequential(*layers)
        self.out = conv_bn_relu(cin, cfg.out_channels, 1, 1)
        self.fine_tap = fine_tap
        if fine_tap is not None:
            fine = coarse = image_hw
            for i, s in enumerate(cfg.strides):
                coarse = ((coarse[0] + s - 1) // s, (coarse[1] + s - 1) // s)
                if i == fine_tap:
                    fine = coarse
            self.register_buffer("up_rows", upsample2_matrix(fine[0], coarse[0]), persistent=False)
            self.register_buffer("up_cols", upsample2_matrix(fine[1], coarse[1]).t().contiguous(), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_from(x, 0)

    def forward_from(self, x: torch.Tensor, start: int) -> torch.Tensor:
        """The trunk from layer ``start`` on (the folded export runs layer 0 itself)."""
        if self.fine_tap is None:
            return self.out(self.body[start:](x))
        fine = self.body[start : self.fine_tap + 1](x)
        deep = self.out(self.body[self.fine_tap + 1 :](fine))
        up = torch.matmul(torch.matmul(self.up_rows.to(deep.dtype), deep), self.up_cols.to(deep.dtype))
        return torch.cat([fine, up], 1)


class EfficientNetTrunk(nn.Module):
    """torchvision EfficientNet-B0 feature stages [0, ``efficientnet_stages``), random init,
    then a 1x1 conv-BN-ReLU to ``out_channels``. Stages 0..5 end at stride 16 with 112
    channels (the LSS-style /16 feature map)."""

    def __init__(self, cfg: TrunkConfig) -> None:
        super().__init__()
        from torchvision.models import efficientnet_b0  # only the paper config needs torchvision

        feats = efficientnet_b0(weights=None).features
        self.body = nn.Sequential(*list(feats.children())[: cfg.efficientnet_stages])
        with torch.no_grad():
            cin = self.body(torch.zeros(1, 3, 64, 64)).shape[1]
        self.out = conv_bn_relu(cin, cfg.out_channels, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.body(x))


class Trunk(nn.Module):
    """One camera image -> feature map [N, out_channels, h, w]."""

    def __init__(self, inp: InputConfig, cfg: TrunkConfig, fine_tap: int | None = None) -> None:
        super().__init__()
        self.norm = InputNorm(inp)
        self.backbone: nn.Module = (PlainTrunk(cfg, fine_tap, (inp.image_h, inp.image_w)) if cfg.kind == "plain"
                                    else EfficientNetTrunk(cfg))
        self.input_cfg = inp
        self.out_channels = cfg.out_channels + (cfg.channels[fine_tap] if fine_tap is not None else 0)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.backbone(self.norm(image))

    def example_input(self, batch: int = 1) -> torch.Tensor:
        """A zero image in the trunk's input layout and dtype."""
        h, w = self.input_cfg.image_h, self.input_cfg.image_w
        if self.input_cfg.layout == "u8_nhwc":
            return torch.zeros(batch, h, w, 3, dtype=torch.uint8)
        return torch.zeros(batch, 3, h, w, dtype=torch.float32)

    @torch.no_grad()
    def feature_hw(self) -> tuple[int, int]:
        """(h, w) of the feature map, by running a zero image once (in eval mode)."""
        was = self.training
        self.eval()
        out = self.forward(self.example_input())
        self.train(was)
        return int(out.shape[2]), int(out.shape[3])
