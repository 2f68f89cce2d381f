"""Weights back from a shipped bundle: ``trunk.onnx`` and ``view.onnx`` -> a torch state dict.

The shipped edge model's training checkpoint was lost with the machine that held it; its
weights survive only in ``model/artifacts/edge/f32``. Export folded batch norm into each conv
and the u8 input normalisation into the first conv (:mod:`bevloc_model.fold`); both are
invertible, so the imported trunk computes the shipped one:

- every conv gets the exported (folded) weight and bias, and its batch norm becomes the
  identity (running mean 0, running var 1, weight sqrt(1 + eps), bias = the folded bias);
- the first conv is unfolded: ``W = W' * std`` per input channel and ``b = b' + sum(W' * mean)``,
  so that the model's own normalisation (and its zero padding in normalised space, which the
  export's border correction stood in for) gives the exported output again;
- the view's six MatMul weights are the View Relation Linears' transposed weights.

The head of a regression bundle is not imported: the matching head replaces it.

    python -m bevloc_model.import_onnx --bundle model/artifacts/edge/f32 --out runs/imported.pt

writes a checkpoint ``{"model_config", "model", "imported_from"}`` that ``--init`` of the
trainers reads; the parity against onnxruntime is checked before anything is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch
from onnx import numpy_helper
from torch import nn

from .config import ModelConfig, model_config_from_dict
from .network import build_model
from .onnx_runner import TRUNK_INPUT, TRUNK_OUTPUT, VIEW_OUTPUT, feature_name, session


class ImportError_(RuntimeError):
    """A bundle whose graphs do not have the structure this importer inverts."""


def _initializers(g: onnx.GraphProto) -> dict[str, np.ndarray]:
    return {i.name: numpy_helper.to_array(i) for i in g.initializer}


def _trunk_convs(model: nn.Module) -> list[tuple[str, nn.Conv2d, nn.BatchNorm2d]]:
    """(prefix, conv, bn) of every conv-BN-ReLU block of the plain trunk, in graph order."""
    out = []
    backbone = model.trunk.backbone  # type: ignore[union-attr]
    blocks = [(f"trunk.backbone.body.{i}", b) for i, b in enumerate(backbone.body)] + [("trunk.backbone.out", backbone.out)]
    for prefix, b in blocks:
        if not (isinstance(b, nn.Sequential) and isinstance(b[0], nn.Conv2d) and isinstance(b[1], nn.BatchNorm2d)):
            raise ImportError_(f"{prefix}: not a conv-BN-ReLU block (only the plain trunk is importable)")
        out.append((prefix, b[0], b[1]))
    return out


def import_trunk(path: Path, cfg: ModelConfig, model: nn.Module) -> dict[str, torch.Tensor]:
    g = onnx.load(str(path)).graph
    inits = _initializers(g)
    convs = [n for n in g.node if n.op_type == "Conv"]
    blocks = _trunk_convs(model)
    if len(convs) != len(blocks):
        raise ImportError_(f"{path}: {len(convs)} Conv nodes, the config's trunk has {len(blocks)}")
    mean = np.asarray(cfg.input.mean, np.float64).reshape(1, 3, 1, 1)
    std = np.asarray(cfg.input.std, np.float64).reshape(1, 3, 1, 1)
    sd: dict[str, torch.Tensor] = {}
    for i, (node, (prefix, conv, bn)) in enumerate(zip(convs, blocks)):
        w = inits[node.input[1]].astype(np.float64)
        b = inits[node.input[2]].astype(np.float64)
        if tuple(w.shape) != tuple(conv.weight.shape):
            raise ImportError_(f"{path}: Conv {node.name} weight {w.shape}, {prefix} expects {tuple(conv.weight.shape)}")
        if i == 0:
            b = b + (w * mean).sum(axis=(1, 2, 3))
            w = w * std
        sd[f"{prefix}.0.weight"] = torch.tensor(w, dtype=torch.float32)
        sd[f"{prefix}.1.weight"] = torch.full((w.shape[0],), float(np.sqrt(1.0 + bn.eps)))
        sd[f"{prefix}.1.bias"] = torch.tensor(b, dtype=torch.float32)
        sd[f"{prefix}.1.running_mean"] = torch.zeros(w.shape[0])
        sd[f"{prefix}.1.running_var"] = torch.ones(w.shape[0])
        sd[f"{prefix}.1.num_batches_tracked"] = torch.tensor(0)
    return sd


def import_view(path: Path, cfg: ModelConfig) -> dict[str, torch.Tensor]:
    g = onnx.load(str(path)).graph
    inits = _initializers(g)
    mats = [n for n in g.node if n.op_type == "MatMul"]
    adds = [n for n in g.node if n.op_type == "Add"]
    if len(mats) != cfg.input.n_cams or len(adds) != cfg.input.n_cams:
        raise ImportError_(f"{path}: {len(mats)} MatMul and {len(adds)} Add nodes, expected {cfg.input.n_cams} each")
    sd: dict[str, torch.Tensor] = {}
    for k, (mm, add) in enumerate(zip(mats, adds)):
        w = inits.get(mm.input[1])
        bias = next((inits[x] for x in add.input if x in inits), None)
        if w is None or bias is None:
            raise ImportError_(f"{path}: camera {k}'s View Relation weight or bias is not an initializer")
        sd[f"head.vrm.maps.{k}.weight"] = torch.tensor(w.T.copy())
        sd[f"head.vrm.maps.{k}.bias"] = torch.tensor(bias.copy())
    return sd


def import_bundle(folder: str | Path, pose_head: str | None = None) -> tuple[ModelConfig, dict[str, torch.Tensor]]:
    """The bundle's model config (with ``pose_head`` replaced if given) and the imported
    trunk and View Relation weights."""
    folder = Path(folder)
    manifest: dict[str, Any] = json.loads((folder / "manifest.json").read_text())
    cfg = model_config_from_dict(manifest["model_config"], f"{folder}/manifest.json model_config")
    if pose_head is not None:
        cfg = dataclasses.replace(cfg, pose_head=pose_head)
    model = build_model(cfg)
    files = manifest["files"]
    sd = import_trunk(folder / files["trunk"]["file"], cfg, model)
    if cfg.view == "linear":  # an IPM bundle's view graph holds no weights (it stacks the feature maps)
        sd.update(import_view(folder / files["view"]["file"], cfg))
    return cfg, sd


@torch.no_grad()
def parity(folder: str | Path, cfg: ModelConfig, sd: dict[str, torch.Tensor], seed: int = 0) -> tuple[float, float]:
    """Max |torch - onnxruntime| of the trunk features and the stacked top views on a random
    image set (relative to the output's max magnitude)."""
    folder = Path(folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    model = build_model(cfg).eval()
    model.load_state_dict(sd, strict=False)
    g = torch.Generator().manual_seed(seed)
    imgs = torch.randint(0, 256, (1, cfg.input.n_cams, cfg.input.image_h, cfg.input.image_w, 3), generator=g,
                         dtype=torch.uint8)
    feats = model.features(imgs)
    trunk = session(folder / manifest["files"]["trunk"]["file"])
    ref = [trunk.run([TRUNK_OUTPUT], {TRUNK_INPUT: imgs[0, c : c + 1].numpy()})[0] for c in range(cfg.input.n_cams)]
    t_err = max(float(np.abs(f.numpy() - r).max()) for f, r in zip(feats, ref)) / max(float(np.abs(ref[0]).max()), 1e-6)
    view = session(folder / manifest["files"]["view"]["file"])
    ref_v = view.run([VIEW_OUTPUT], {feature_name(c): r for c, r in enumerate(ref)})[0]
    got_v = model.head.stacked_topviews([torch.from_numpy(r) for r in ref]).numpy()
    v_err = float(np.abs(got_v - ref_v).max()) / max(float(np.abs(ref_v).max()), 1e-6)
    return t_err, v_err


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bundle", default="model/artifacts/edge/f32")
    ap.add_argument("--pose-head", default="matching", choices=("matching", "regression"))
    ap.add_argument("--out", required=True)
    ap.add_argument("--tol", type=float, default=1e-4, help="relative parity tolerance")
    a = ap.parse_args(argv)
    cfg, sd = import_bundle(a.bundle, a.pose_head)
    t_err, v_err = parity(a.bundle, cfg, sd)
    print(f"parity vs onnxruntime (relative max): trunk {t_err:.2e}, view {v_err:.2e}")
    if max(t_err, v_err) > a.tol:
        print(f"error: parity above {a.tol}; nothing written", file=sys.stderr)
        return 1
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model_config": dataclasses.asdict(cfg), "model": sd, "imported_from": str(a.bundle)}, a.out)
    print(f"wrote {a.out} ({len(sd)} tensors)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
