"""Multiply-accumulates and parameters per frame (six trunk calls + one head call).

MACs are counted with ``torch.utils.flop_counter.FlopCounterMode`` (every conv, linear and
matmul, including the attention matmuls that module hooks would miss), halved to MACs. The
View Fusion gather-multiply-adds are not matmuls and are added analytically (n_cams x 4 taps
x BEV cells x channels). Element-wise ops, norms and softmax are not counted.

    python -m bevloc_model.macs --config model/configs/edge.toml
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode

from .config import ModelConfig, load_model_config, parse_overrides
from .network import BevLocator, build_model


def example_head_inputs(model: BevLocator, batch: int = 1, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """Random but well-formed head inputs (feature maps, the default rig's tables, a map)."""
    from .rig import default_intrinsics, default_rig

    cfg = model.cfg
    g = torch.Generator().manual_seed(seed)
    h, w = model.feat_hw
    feats = tuple(torch.rand(batch, model.trunk.out_channels, h, w, generator=g) for _ in range(cfg.input.n_cams))
    vfc = torch.from_numpy(default_rig()).expand(batch, -1, -1).contiguous()
    intr = torch.from_numpy(default_intrinsics()).expand(batch, -1, -1).contiguous()
    t = model.tables(vfc, intr)
    m, em, vm = random_map(batch, cfg, g)
    return (*feats, t.index, t.weight, t.coverage, m, em, vm)


def random_map(batch: int, cfg: ModelConfig, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A random map tensor with 20 of the elements and 40 of the vectors written."""
    e, v, a = cfg.map_elements, cfg.map_vectors, cfg.map_attrs
    em = torch.zeros(batch, e)
    em[:, :20] = 1
    vm = torch.zeros(batch, e, v)
    vm[:, :20, :40] = 1
    m = (torch.rand(batch, e, v, a, generator=g) * 2 - 1) * vm[..., None]
    return m, em, vm


def count(cfg: ModelConfig) -> dict[str, Any]:
    """MACs per frame split into trunk / view / reduction / map / transformer / pose, and params."""
    model = build_model(cfg).eval()
    out: dict[str, Any] = {"config": cfg.name}
    with torch.no_grad():
        fc = FlopCounterMode(display=False)
        with fc:
            model.trunk(model.trunk.example_input(1))
        trunk_macs = fc.get_total_flops() // 2
        inputs = example_head_inputs(model)
        fc = FlopCounterMode(display=False)
        if model.head.matching is not None:
            model.head.matching.export_form = True  # count the graph the runtime runs
        with fc:
            model.head(*inputs)
        per_module = fc.get_flop_counts()
    head_total = sum(per_module.get("Global", {}).values()) // 2

    def mod(name: str) -> int:
        return int(sum(per_module.get(name, {}).values()) // 2)

    n = cfg.input.n_cams
    warp_macs = n * 4 * cfg.bev.rows * cfg.bev.cols * cfg.trunk.out_channels
    parts = {
        "trunk_per_camera": int(trunk_macs),
        "trunk_all_cameras": int(trunk_macs * n),
        "view_relation": mod("Head.vrm"),
        "view_fusion_gather": int(warp_macs),
        "reduction": mod("Head.reduction"),
        "map_encoder": mod("Head.map_encoder"),
        "transformer": mod("Head.transformer"),
        "pose_decoder": mod("Head.pose"),
    }
    if model.head.matching is not None:
        parts = {k: v for k, v in parts.items() if k not in ("reduction", "map_encoder", "transformer", "pose_decoder")}
        parts["matching"] = mod("Head.matching")
    parts["head"] = int(head_total + warp_macs)
    parts["frame_total"] = parts["trunk_all_cameras"] + parts["head"]
    out["macs"] = parts
    params = {name: sum(p.numel() for p in m.parameters()) for name, m in model.head.named_children()}
    params["trunk"] = sum(p.numel() for p in model.trunk.parameters())
    params["exported_total"] = sum(p.numel() for p in model.parameters()) - params.get("seg", 0)
    out["params"] = params
    out["feature_hw"] = list(model.feat_hw)
    if model.head.matching is None:
        out["token_hw"] = list(model.head.token_hw)
    out["bev_grid"] = [cfg.bev.rows, cfg.bev.cols]
    out["topview_grid"] = [cfg.topview.rows, cfg.topview.cols]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="MACs and parameters of a model config")
    ap.add_argument("--config", required=True)
    ap.add_argument("--set", action="append", default=[], help="override, e.g. bev.cell_m=0.25")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    cfg = load_model_config(args.config, parse_overrides(args.set))
    r = count(cfg)
    print(json.dumps(r, indent=2))
    m = r["macs"]
    print(f"{cfg.name}: {m['frame_total'] / 1e9:.3f} GMAC per frame "
          f"(trunk {m['trunk_per_camera'] / 1e6:.1f} M x {cfg.input.n_cams}, head {m['head'] / 1e6:.1f} M), "
          f"{r['params']['exported_total'] / 1e6:.2f} M params", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
