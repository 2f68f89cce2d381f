"""BEV-Locator: the full network, split for the runtime into a per-camera trunk and a head.

``trunk``: one camera image -> feature map (phi_I). ``head``: the six feature maps, the warp
tables (the rig as data) and the map tensor + masks -> delta = (dx m, dy m, dyaw rad), the true
pose in the initial vehicle frame. The full model is trunk x n_cams + head.

Head = View Relation Module -> View Fusion Module (warp + camera mean) -> phi_R -> flatten +
positional embedding -> cross-modal transformer (with the map queries of the semantic map
encoder) -> pose decoder.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from ..config import ModelConfig
from ..ipm import IpmSpec, fine_stage, ipm_tables_numpy
from ..warp import WarpSpec, WarpTables, warp_tables_torch
from .aux import SegHead
from .map_encoder import MapEncoder
from .matching import MatchingHead
from .pose_decoder import PoseDecoder
from .posenc import MapQueryPosition, PositionalEmbedding
from .reduction import ReductionCNN
from .transformer import CrossModalTransformer, cross_attention, keep_cross_attention
from .trunk import Trunk
from .view import ViewFusion, ViewRelation


def _halve(n: int, times: int) -> int:
    for _ in range(times):
        n = (n + 1) // 2  # conv k3 p1 s2 (and 1x1 s2): ceil(n / 2)
    return n


class HeadOutput(NamedTuple):
    delta: torch.Tensor  # [B, 3] metres, metres, radians
    raw: torch.Tensor  # [B, 3] in target-range units
    seg_logits: torch.Tensor | None  # [B, classes, rows, cols] or None
    cross_attn: list[torch.Tensor] | None = None  # per decoder layer [B, h, E, N] (with_aux)
    sigma: torch.Tensor | None = None  # [B, 3] m, m, rad (matching head only)
    logits: torch.Tensor | None = None  # [B, hypotheses] (matching head only)


class Head(nn.Module):
    """Everything after the trunk. ``forward`` returns delta only (the exported graph)."""

    def __init__(self, cfg: ModelConfig, feat_hw: tuple[int, int]) -> None:
        super().__init__()
        self.cfg = cfg
        n, ch, d = cfg.input.n_cams, bev_channels(cfg), cfg.transformer.d_model
        self.feat_hw = feat_hw
        # The IPM view has no weights: the taps (ipm.py) put the feature maps on the ground.
        self.vrm = ViewRelation(n, feat_hw, cfg.topview.rows * cfg.topview.cols) if cfg.view == "linear" else None
        self.vfm = ViewFusion(n, cfg.bev.rows, cfg.bev.cols)
        self.seg = SegHead(ch, cfg.aux.seg_classes) if cfg.aux.seg else None
        self.matching = MatchingHead(cfg, ch) if cfg.pose_head == "matching" else None
        if self.matching is not None:
            return  # the matching head replaces phi_R, the transformer and the pose decoder
        self.reduction = ReductionCNN(ch, cfg.reduction, d)
        halvings = 1 + sum(1 for s in cfg.reduction.strides if s == 2)
        self.token_stride = 2 ** halvings  # BEV cells per token (token i centred on cell stride * i)
        self.token_hw = (_halve(cfg.bev.rows, halvings), _halve(cfg.bev.cols, halvings))
        self.pos = PositionalEmbedding(cfg.transformer.pos_embedding, *self.token_hw, d)
        self.map_encoder = MapEncoder(cfg.map_attrs, cfg.map_encoder, d)
        self.query_pos = (MapQueryPosition(cfg.bev, self.token_hw, self.token_stride, d)
                          if cfg.transformer.query_pos else None)
        self.transformer = CrossModalTransformer(cfg.transformer)
        self.pose = PoseDecoder(d, cfg.pose_decoder.hidden, cfg.target_scale())

    def run(self, feats: list[torch.Tensor], index: torch.Tensor, weight: torch.Tensor, coverage: torch.Tensor,
            m: torch.Tensor, element_mask: torch.Tensor, vector_mask: torch.Tensor, with_aux: bool = False) -> HeadOutput:
        bev = self.vfm.fuse(self.stacked_topviews(feats), index, weight, coverage)
        return self.from_bev(bev, m, element_mask, vector_mask, with_aux)

    def stacked_topviews(self, feats: list[torch.Tensor]) -> torch.Tensor:
        """The view graph: per-camera feature maps -> top views stacked [B, cams*T, C]."""
        if self.vrm is None:  # IPM: the feature maps themselves, [B, C, h*w] per camera
            return self.vfm.stack([f.reshape(f.shape[0], f.shape[1], -1) for f in feats])
        return self.vfm.stack(self.vrm(feats))

    def from_bev(self, bev: torch.Tensor, m: torch.Tensor, element_mask: torch.Tensor,
                 vector_mask: torch.Tensor, with_aux: bool = False) -> HeadOutput:
        """Everything after the view fusion: BEV [B, C, rows, cols] and the map -> pose."""
        seg = self.seg(bev) if (with_aux and self.seg is not None) else None
        if self.matching is not None:
            mo = self.matching(bev, m, element_mask, vector_mask)
            scale = torch.tensor(self.cfg.target_scale(), device=bev.device).view(1, 3)
            return HeadOutput(mo.delta, mo.delta / scale, seg, None, mo.sigma, mo.logits)
        r = self.reduction(bev)
        tokens = r.reshape(-1, r.shape[1], self.token_hw[0] * self.token_hw[1]).transpose(1, 2)  # [B, N, d]
        queries = self.map_encoder(m, element_mask, vector_mask)
        qpos = None
        if self.query_pos is not None:
            # The element's position enters the query's content too, so the decoder's output
            # holds both where the element is mapped and where its evidence was read.
            qpos = self.query_pos(m, vector_mask) * element_mask.unsqueeze(-1)
            queries = queries + qpos
        keep_cross_attention(self.transformer, with_aux)
        q = self.transformer(tokens, self.pos(), queries, element_mask, qpos)
        attn = cross_attention(self.transformer) if with_aux else None
        keep_cross_attention(self.transformer, False)
        raw = self.pose(q, element_mask)
        return HeadOutput(raw * self.pose.scale, raw, seg, attn)

    def forward(self, *args: torch.Tensor) -> torch.Tensor:
        """(feat_0 .. feat_{n-1}, warp_index, warp_weight, coverage, map, element_mask,
        vector_mask) -> delta [B, 3]."""
        n = self.cfg.input.n_cams
        feats = list(args[:n])
        index, weight, coverage, m, em, vm = args[n:]
        return self.run(feats, index, weight, coverage, m, em, vm).delta


class BevLocator(nn.Module):
    """trunk (shared, per camera) + head."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.trunk = Trunk(cfg.input, cfg.trunk, fine_stage(cfg)[0] if cfg.view == "ipm" else None)
        self.feat_hw = self.trunk.feature_hw()
        self.head = Head(cfg, self.feat_hw)
        self.warp_spec = WarpSpec.from_model(cfg)

    def tables(self, vehicle_from_camera: torch.Tensor, intrinsics: torch.Tensor | None = None) -> WarpTables:
        """Warp tables for a batch of rigs [B, C, 7] (f64); the IPM view also needs the
        model-input intrinsics [B, C, 4] (fx, fy, cx, cy)."""
        if self.cfg.view == "linear":
            return warp_tables_torch(vehicle_from_camera, self.warp_spec)
        if intrinsics is None:
            raise ValueError("the IPM view's tables need the cameras' intrinsics")
        t = ipm_tables_numpy(vehicle_from_camera.cpu().double().numpy(), intrinsics.cpu().double().numpy(),
                             IpmSpec.from_model(self.cfg))
        dev = vehicle_from_camera.device
        return WarpTables(torch.from_numpy(t.index).to(dev), torch.from_numpy(t.weight).to(dev),
                          torch.from_numpy(t.coverage).to(dev))

    def features(self, images: torch.Tensor) -> list[torch.Tensor]:
        """images [B, C, H, W, 3] u8 (or [B, C, 3, H, W] f32) -> per-camera feature maps."""
        b, c = images.shape[:2]
        f = self.trunk(images.reshape(b * c, *images.shape[2:]))
        f = f.reshape(b, c, *f.shape[1:])
        return [f[:, i] for i in range(c)]

    def forward(self, images: torch.Tensor, vehicle_from_camera: torch.Tensor, m: torch.Tensor,
                element_mask: torch.Tensor, vector_mask: torch.Tensor, with_aux: bool = False,
                tables: WarpTables | None = None) -> HeadOutput:
        t = tables if tables is not None else self.tables(vehicle_from_camera)
        return self.head.run(self.features(images), t.index, t.weight, t.coverage, m, element_mask,
                             vector_mask, with_aux)


def bev_channels(cfg: ModelConfig) -> int:
    """Channels of the fused BEV grid: the trunk's output, and with the IPM view also its
    1/8 stage (network/trunk.py)."""
    if cfg.view == "ipm":
        return cfg.trunk.out_channels + cfg.trunk.channels[fine_stage(cfg)[0]]
    return cfg.trunk.out_channels


def build_model(cfg: ModelConfig) -> BevLocator:
    """The model for ``cfg`` (a pruned model is just a config with narrower widths)."""
    return BevLocator(cfg)
