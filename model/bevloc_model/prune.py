"""Structured (whole-channel) L1-norm pruning of the edge trunk and of phi_R's inner widths.

    python -m bevloc_model.prune --checkpoint runs/edge/best.pt --ratio 0.3 --out runs/edge-pruned

tract has no sparse kernels, so only removing whole channels makes the graph cheaper. A
channel's importance is the L1 norm of its conv filter times its BatchNorm scale
``|gamma| / sqrt(var + eps)`` (the filter as the folded, exported conv sees it; Li et al.'s
L1 criterion). In each prunable layer the ``ratio`` least important output channels are
removed (rounded so the kept count is a multiple of ``--multiple``), together with the matching
input channels of the layer that consumes them.

Prunable: every conv of the plain trunk except its 1x1 output conv (whose channels are the
BEV channels), and the inner conv of every phi_R basic block (its outputs are tied to the
residual). A pruned model is just a model config with narrower ``trunk.channels`` and
``reduction.mids``: the output folder holds ``model.toml`` and ``pruned.pt`` (a model
checkpoint). Fine-tune it with ``train --init-from`` (see model/README.md), then export.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import typing
from pathlib import Path

import tomli_w
import torch
from torch import nn

from .checkpoint import CheckpointError, load_model, model_payload, save_atomic
from .config import ModelConfig, to_dict
from .macs import count
from .network import BevLocator, build_model
from .network.reduction import BasicBlock
from .network.trunk import PlainTrunk


def importance(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> torch.Tensor:
    """Per output channel: L1 of the filter x |gamma| / sqrt(var + eps)."""
    assert bn.running_var is not None and bn.running_mean is not None
    w = conv.weight.detach().abs().flatten(1).sum(1)
    s = bn.weight.detach().abs() / torch.sqrt(bn.running_var + bn.eps)
    return w * s


def keep_count(c: int, ratio: float, multiple: int) -> int:
    k = max(multiple, int(math.ceil(c * (1.0 - ratio) / multiple)) * multiple)
    return min(c, k)


def _slice_out(conv: nn.Conv2d, bn: nn.BatchNorm2d, keep: torch.Tensor) -> None:
    conv.weight = nn.Parameter(conv.weight.detach()[keep].clone())
    conv.out_channels = len(keep)
    bn.weight = nn.Parameter(bn.weight.detach()[keep].clone())
    bn.bias = nn.Parameter(bn.bias.detach()[keep].clone())
    assert bn.running_var is not None and bn.running_mean is not None
    bn.running_mean = bn.running_mean[keep].clone()
    bn.running_var = bn.running_var[keep].clone()
    bn.num_features = len(keep)


def _slice_in(conv: nn.Conv2d, keep: torch.Tensor) -> None:
    conv.weight = nn.Parameter(conv.weight.detach()[:, keep].clone())
    conv.in_channels = len(keep)


def prune(model: BevLocator, ratio: float, multiple: int) -> ModelConfig:
    """Prunes ``model`` in place and returns the config that describes its new widths."""
    cfg = model.cfg
    trunk_channels = list(cfg.trunk.channels)
    if cfg.trunk.kind == "plain":
        backbone = model.trunk.backbone
        assert isinstance(backbone, PlainTrunk)
        body = [typing.cast(nn.Sequential, seq) for seq in backbone.body]
        layers = [(typing.cast(nn.Conv2d, seq[0]), typing.cast(nn.BatchNorm2d, seq[1])) for seq in body]
        consumers = [typing.cast(nn.Conv2d, seq[0]) for seq in body[1:]] + [typing.cast(nn.Conv2d, typing.cast(nn.Sequential, backbone.out)[0])]
        for i, ((conv, bn), nxt) in enumerate(zip(layers, consumers)):
            k = keep_count(conv.out_channels, ratio, multiple)
            keep = torch.sort(torch.argsort(importance(conv, bn), descending=True)[:k]).values
            _slice_out(conv, bn, keep)
            _slice_in(nxt, keep)
            trunk_channels[i] = k
    mids = []
    for blk in model.head.reduction.blocks:
        assert isinstance(blk, BasicBlock)
        k = keep_count(blk.conv1.out_channels, ratio, multiple)
        keep = torch.sort(torch.argsort(importance(blk.conv1, blk.bn1), descending=True)[:k]).values
        _slice_out(blk.conv1, blk.bn1, keep)
        _slice_in(blk.conv2, keep)
        mids.append(k)
    return dataclasses.replace(
        cfg, name=f"{cfg.name}-pruned",
        trunk=dataclasses.replace(cfg.trunk, channels=tuple(trunk_channels)),
        reduction=dataclasses.replace(cfg.reduction, mids=tuple(mids)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Structured L1-norm channel pruning of a checkpoint")
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--ratio", type=float, default=0.3, help="share of channels to remove per prunable layer")
    ap.add_argument("--multiple", type=int, default=4, help="kept channel counts are multiples of this")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    if not 0.0 <= args.ratio < 1.0:
        print("error: --ratio must be in [0, 1)", file=sys.stderr)
        return 2
    try:
        model, ck = load_model(args.checkpoint)
    except CheckpointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    before = count(model.cfg)
    new_cfg = prune(model, args.ratio, args.multiple)
    fresh = build_model(new_cfg)
    fresh.load_state_dict(model.state_dict())  # shapes now agree exactly
    after = count(new_cfg)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "model.toml").write_text(
        f"# Pruned from {args.checkpoint} with ratio {args.ratio} (bevloc_model.prune)\n" + tomli_w.dumps(to_dict(new_cfg)))
    save_atomic({**model_payload(fresh), "kind": "model", "pruned_from": str(args.checkpoint), "ratio": args.ratio,
                 "train_config": ck.get("train_config"), "step": ck.get("step"), "samples_seen": ck.get("samples_seen")},
                args.out / "pruned.pt")
    mb, ma = before["macs"]["frame_total"], after["macs"]["frame_total"]
    pb, pa = before["params"]["exported_total"], after["params"]["exported_total"]
    print(f"ok: {args.out}/pruned.pt + model.toml: {mb / 1e9:.3f} -> {ma / 1e9:.3f} GMAC per frame, "
          f"{pb / 1e6:.2f} -> {pa / 1e6:.2f} M params; trunk {list(model.cfg.trunk.channels)} -> "
          f"{list(new_cfg.trunk.channels)}, phi_R mids {list(new_cfg.reduction.mids)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
