"""Pose loss (Smooth-L1 on dx, dy, dyaw) and the optional auxiliary losses (training only):
BEV segmentation (``aux_seg_weight``) and cross-attention supervision (``aux_attn_weight``,
:mod:`bevloc_model.network.attn_target`).

Units. The target is ``init_from_true`` = (dx m, dy m, dyaw rad): the true pose in the initial
vehicle frame (x forward = longitudinal, y left = lateral).

``kind = "paper"``: the paper's

    L = alpha * (S1(dx_hat, dx) + S1(dy_hat, dy)) + S1(dyaw_hat, dyaw),   alpha = 0.04,

with dx, dy in metres and dyaw in radians, and S1 the Smooth-L1 of PyTorch (``beta`` = 1 by
default, ``loss.paper_beta``).

``kind = "normalized"`` (default; the prototype's): every component is divided by its
perturbation range (``target_range`` = 2 m, 1 m, 2 deg), so each lies in [-1, 1], and

    L = w_t * (S1(ex / 2 m) + S1(ey / 1 m)) + S1(eyaw / 2 deg),   beta = 0.1, w_t = 1.

Why it is an equivalent balance: in the linear regime of S1 (errors above beta), a loss
``a * |ex| + |eyaw|`` trades 1 m of translation for ``a`` units of yaw. The paper's alpha =
0.04 in (m, rad) values 1 m like 0.04 rad = 2.3 deg of yaw. The normalized loss values 1 m of
longitudinal error like 1 deg and 1 m of lateral error like 2 deg, the same order, and it puts
all three in one range so that one small beta (0.1 = 0.2 m, 0.1 m, 0.2 deg) keeps the
gradient from vanishing near the optimum in every component. The two differ by a constant
factor per component, which a tuned learning rate absorbs.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from .config import LossConfig


class LossParts(NamedTuple):
    total: torch.Tensor
    pose: torch.Tensor
    x: torch.Tensor
    y: torch.Tensor
    yaw: torch.Tensor
    seg: torch.Tensor
    attn: torch.Tensor


def pose_loss(delta: torch.Tensor, target: torch.Tensor, scale: torch.Tensor, cfg: LossConfig
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(total, x term, y term, yaw term), batch means. ``delta``, ``target`` [B, 3] in (m, m,
    rad); ``scale`` [3] or [1, 3] = the target ranges in (m, m, rad)."""
    delta = delta.float()
    target = target.float()
    if cfg.kind == "paper":
        s1 = F.smooth_l1_loss(delta, target, reduction="none", beta=cfg.paper_beta).mean(0)
        x, y, yaw = cfg.alpha * s1[0], cfg.alpha * s1[1], s1[2]
    else:
        sc = scale.reshape(1, 3).to(delta)
        s1 = F.smooth_l1_loss(delta / sc, target / sc, reduction="none", beta=cfg.beta).mean(0)
        x, y, yaw = cfg.translation_weight * s1[0], cfg.translation_weight * s1[1], s1[2]
    return x + y + yaw, x, y, yaw


def seg_loss(logits: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the BEV segmentation logits [B, K, R, C] against truth i64 [B, R, C]."""
    return F.cross_entropy(logits.float(), truth)


def total_loss(delta: torch.Tensor, target: torch.Tensor, scale: torch.Tensor, cfg: LossConfig,
               seg_logits: torch.Tensor | None = None, seg_truth: torch.Tensor | None = None,
               attn: torch.Tensor | None = None) -> LossParts:
    """Pose loss plus ``aux_seg_weight`` times the segmentation loss (when logits are given)
    plus ``aux_attn_weight`` times ``attn``, the attention loss already computed
    (:func:`bevloc_model.network.attn_target.attention_loss`)."""
    pose, x, y, yaw = pose_loss(delta, target, scale, cfg)
    zero = torch.zeros((), device=pose.device)
    seg, attn_term, total = zero, zero, pose
    if seg_logits is not None and seg_truth is not None and cfg.aux_seg_weight > 0:
        seg = seg_loss(seg_logits, seg_truth)
        total = total + cfg.aux_seg_weight * seg
    if attn is not None and cfg.aux_attn_weight > 0:
        attn_term = attn.float()
        total = total + cfg.aux_attn_weight * attn_term
    return LossParts(total, pose, x, y, yaw, seg, attn_term)
