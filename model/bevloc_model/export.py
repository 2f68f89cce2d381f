"""ONNX export (opset 17, static shapes) of the trunk, the view and the head, with a parity gate.

    python -m bevloc_model.export --checkpoint runs/edge/best.pt --data data/karlsruhe-val \
        --out runs/edge/export

writes ``<out>/f32/{trunk.onnx, view.onnx, head.onnx, manifest.json, golden.safetensors}``. The graphs are
first written to temporary names; both are checked against PyTorch on real (or, without
``--data``, random) inputs, and only if every delta matches within ``--tol`` (1e-4) are they
moved into place. Otherwise nothing is written and the exit status is 1.

The trunk is one camera at batch 1 (``image`` -> ``features``); the view graph takes ``feat_0``
.. ``feat_5`` and returns the six View Relation top views stacked, ``topviews`` [1, cams*T, C];
the view fusion (bilinear taps, camera mean) is not a graph but the runtime's own loop
(``onnx_runner.fuse_views`` here); the head takes ``bev`` [1, C, rows, cols], ``map``,
``element_mask``, ``vector_mask`` and returns ``delta``. The auxiliary segmentation head is
not exported.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from .checkpoint import CheckpointError, load_model
from .config import ConfigError, load_model_config, parse_overrides
from .data import DatasetError, all_pairs, dataset_for, read_index
from .fold import fold_input_norm
from .manifest import build_manifest, publish, write_golden, write_json
from .network import BevLocator, build_model
from .onnx_runner import (HEAD_BEV_INPUT, HEAD_MAP_INPUTS, HEAD_OUTPUT, HEAD_SIGMA_OUTPUT, TRUNK_INPUT, TRUNK_OUTPUT, VIEW_OUTPUT,
                          OnnxPair, feature_name, session)
from .rig import default_intrinsics, default_rig
from .view_tables import view_spec, view_tables

OPSET = 17
FORBIDDEN_OPS = ("GridSample",)


class ExportError(RuntimeError):
    pass


class _ViewGraph(nn.Module):
    """The View Relation maps of all cameras: feature maps -> stacked top views."""

    def __init__(self, model: BevLocator) -> None:
        super().__init__()
        self.head = model.head

    def forward(self, *feats: torch.Tensor) -> torch.Tensor:
        return self.head.stacked_topviews(list(feats))


class _HeadGraph(nn.Module):
    """The head from the fused BEV grid, returning delta only."""

    def __init__(self, model: BevLocator) -> None:
        super().__init__()
        self.head = model.head

    def forward(self, bev: torch.Tensor, m: torch.Tensor, em: torch.Tensor,
                vm: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        out = self.head.from_bev(bev, m, em, vm)
        # The matching head also returns its per-axis sigma (the runtime's covariance).
        return out.delta if out.sigma is None else (out.delta, out.sigma)


def head_output_names(model: BevLocator) -> list[str]:
    return [HEAD_OUTPUT] if model.head.matching is None else [HEAD_OUTPUT, HEAD_SIGMA_OUTPUT]


class export_forms:
    """Context: the matching head in its static-shape (exported) forms."""

    def __init__(self, model: BevLocator) -> None:
        self.m = model.head.matching

    def __enter__(self) -> None:
        if self.m is not None:
            self.m.export_form = True

    def __exit__(self, *exc: object) -> None:
        if self.m is not None:
            self.m.export_form = False


GRAPHS = ("trunk.onnx", "view.onnx", "head.onnx")


def view_input_names(n_cams: int) -> list[str]:
    return [feature_name(c) for c in range(n_cams)]


def head_input_names() -> list[str]:
    return [HEAD_BEV_INPUT, *HEAD_MAP_INPUTS]


def export_graphs(model: BevLocator, folder: Path) -> None:
    """Writes the three graphs (eval mode, float32, opset 17, static shapes)."""
    model = model.eval().float()
    folder.mkdir(parents=True, exist_ok=True)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # The normalisation folded into the first conv (bevloc_model.fold): the same features
        # within ~1e-6, half the trunk's time in tract.
        trunk = fold_input_norm(model.trunk) if model.cfg.input.layout == "u8_nhwc" else model.trunk
        torch.onnx.export(trunk, (model.trunk.example_input(1),), str(folder / "trunk.onnx"),
                          input_names=[TRUNK_INPUT], output_names=[TRUNK_OUTPUT], opset_version=OPSET,
                          do_constant_folding=True, dynamo=False)
        from .macs import example_head_inputs

        ex = example_head_inputs(model)
        n = model.cfg.input.n_cams
        feats, (index, weight, coverage, m, em, vm) = ex[:n], ex[n:]
        torch.onnx.export(_ViewGraph(model), feats, str(folder / "view.onnx"),
                          input_names=view_input_names(n), output_names=[VIEW_OUTPUT],
                          opset_version=OPSET, do_constant_folding=True, dynamo=False)
        bev = model.head.vfm.fuse(model.head.stacked_topviews(list(feats)), index, weight, coverage)
        with export_forms(model):
            torch.onnx.export(_HeadGraph(model), (bev, m, em, vm), str(folder / "head.onnx"),
                              input_names=head_input_names(), output_names=head_output_names(model),
                              opset_version=OPSET, do_constant_folding=True, dynamo=False)
    import onnx

    for name in GRAPHS:
        g = onnx.load(str(folder / name))
        onnx.checker.check_model(g)
        bad = sorted({n.op_type for n in g.graph.node if n.op_type in FORBIDDEN_OPS})
        if bad:
            raise ExportError(f"{name}: contains forbidden ops {bad}")


def sample_inputs(model: BevLocator, data: Path | None, count: int, seed: int) -> list[dict[str, np.ndarray]]:
    """``count`` inputs: real pairs from ``data`` or random images and maps on the default rig."""
    cfg = model.cfg
    out = []
    if data is not None:
        ds = dataset_for(cfg, data)
        for i, k in all_pairs(len(ds), ds.k, count)[:count]:
            it = ds[(i, k)]
            out.append({key: v.numpy() for key, v in it.items()})
        return out
    g = np.random.default_rng(seed)
    from .macs import random_map

    tg = torch.Generator().manual_seed(seed)
    for _ in range(count):
        m, em, vm = random_map(1, cfg, tg)
        out.append({"images": g.integers(0, 256, (cfg.input.n_cams, cfg.input.image_h, cfg.input.image_w, 3),
                                         dtype=np.uint8),
                    "vehicle_from_camera": default_rig(), "intrinsics": default_intrinsics(), "map": m[0].numpy(), "element_mask": em[0].numpy(),
                    "vector_mask": vm[0].numpy(), "target": np.zeros(3, np.float32)})
    return out


@torch.no_grad()
def torch_reference(model: BevLocator, s: dict[str, np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    """Feature maps and delta of one input, in f32 eval mode, the way the graphs compute them."""
    model.eval()
    feats = [model.trunk(torch.from_numpy(_trunk_in(model, s["images"][c]))) for c in range(model.cfg.input.n_cams)]
    t = view_tables(view_spec(model.cfg), s["vehicle_from_camera"], s.get("intrinsics"))
    args = [*feats, torch.from_numpy(t.index[None]), torch.from_numpy(t.weight[None]),
            torch.from_numpy(t.coverage[None]), torch.from_numpy(s["map"][None]),
            torch.from_numpy(s["element_mask"][None]), torch.from_numpy(s["vector_mask"][None])]
    delta = model.head(*args)
    return [f.numpy() for f in feats], delta[0].numpy()


def _trunk_in(model: BevLocator, img: np.ndarray) -> np.ndarray:
    if model.cfg.input.layout == "u8_nhwc":
        return img[None]
    inp = model.cfg.input
    x = img.astype(np.float32).transpose(2, 0, 1)[None]
    return ((x - np.array(inp.mean, np.float32).reshape(1, 3, 1, 1)) /
            np.array(inp.std, np.float32).reshape(1, 3, 1, 1)).astype(np.float32)


def parity(model: BevLocator, pair: OnnxPair, samples: list[dict[str, np.ndarray]]) -> dict[str, Any]:
    """Max |torch - onnx| over the samples, for the feature maps and delta."""
    feat_err, delta_err = 0.0, 0.0
    deltas_t, deltas_o = [], []
    for s in samples:
        f_t, d_t = torch_reference(model, s)
        f_o = pair.features(s["images"])
        feat_err = max(feat_err, max(float(np.abs(a - b).max()) for a, b in zip(f_t, f_o)))
        t = view_tables(view_spec(model.cfg), s["vehicle_from_camera"], s.get("intrinsics"))
        # The head's parity is judged on the same (torch) features, so trunk and head errors
        # do not mix; the end-to-end ONNX delta is reported as well.
        d_o = pair.delta(pair.head_feeds(f_t, t, s["map"], s["element_mask"], s["vector_mask"]))
        d_e2e = pair.delta(pair.head_feeds(f_o, t, s["map"], s["element_mask"], s["vector_mask"]))
        delta_err = max(delta_err, float(np.abs(d_t - d_o).max()), float(np.abs(d_t - d_e2e).max()))
        deltas_t.append(d_t)
        deltas_o.append(d_e2e)
    return {"samples": len(samples), "max_abs_feature_diff": feat_err, "max_abs_delta_diff": delta_err,
            "deltas_torch": np.stack(deltas_t), "deltas_onnx": np.stack(deltas_o)}


def golden_arrays(model_or_none: BevLocator | None, pair: OnnxPair, samples: list[dict[str, np.ndarray]],
                  spec: Any) -> dict[str, np.ndarray]:
    """Inputs, intermediate tensors and outputs of a few samples, for the runtime's parity tests."""
    rows: dict[str, list[np.ndarray]] = {k: [] for k in (
        "images", "vehicle_from_camera", "warp_index", "warp_weight", "coverage", "features", "map",
        "element_mask", "vector_mask", "bev", "delta", "target")}
    torch_deltas = []
    for s in samples:
        t = view_tables(spec, s["vehicle_from_camera"], s.get("intrinsics"))
        f = pair.features(s["images"])
        feeds = pair.head_feeds(f, t, s["map"], s["element_mask"], s["vector_mask"])
        d = pair.delta(feeds)
        if pair.has_sigma():
            rows.setdefault("sigma", []).append(pair.sigma(feeds))
        if "intrinsics" in s:  # the IPM's tables depend on them
            rows.setdefault("intrinsics", []).append(np.asarray(s["intrinsics"], np.float64))
        for key, v in (("images", s["images"]), ("vehicle_from_camera", s["vehicle_from_camera"]),
                       ("warp_index", t.index), ("warp_weight", t.weight), ("coverage", t.coverage),
                       ("features", np.concatenate(f, axis=0)), ("map", s["map"]),
                       ("element_mask", s["element_mask"]), ("vector_mask", s["vector_mask"]),
                       ("bev", feeds[HEAD_BEV_INPUT][0]), ("delta", d), ("target", s["target"])):
            rows[key].append(np.asarray(v))
        if model_or_none is not None:
            torch_deltas.append(torch_reference(model_or_none, s)[1])
    out = {k: np.stack(v) for k, v in rows.items()}
    if torch_deltas:
        out["delta_torch"] = np.stack(torch_deltas)
    return out


def rig_index(ck: dict[str, Any] | None, data: Path | None) -> dict[str, Any] | None:
    """The ``index.json`` whose rig the manifest records: the training data's (the rig the
    model was trained for) when it is still on disk, else the ``--data`` folder's."""
    train_dir = ((ck or {}).get("train_config") or {}).get("data", {}).get("train_dir")
    for folder in ([Path(train_dir)] if train_dir else []) + ([data] if data is not None else []):
        try:
            return read_index(folder)[0]
        except DatasetError:
            continue
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Export trunk and head to ONNX (opset 17) with a parity gate")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="a checkpoint (train, best or pruned)")
    src.add_argument("--config", help="a model config: export an untrained model (shape checks)")
    ap.add_argument("--set", action="append", default=[], help="model config override (with --config)")
    ap.add_argument("--data", type=Path, default=None, help="dataset folder for parity inputs and golden vectors")
    ap.add_argument("--out", type=Path, required=True, help="output folder; writes <out>/f32/")
    ap.add_argument("--parity-samples", type=int, default=8)
    ap.add_argument("--golden-samples", type=int, default=2)
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    try:
        ck: dict[str, Any] | None = None
        if args.checkpoint:
            model, ck = load_model(args.checkpoint)
        else:
            torch.manual_seed(args.seed)
            model = build_model(load_model_config(args.config, parse_overrides(args.set))).eval()
        index = rig_index(ck, args.data)
        final = args.out / "f32"
        with tempfile.TemporaryDirectory(dir=args.out.parent if args.out.parent.exists() else None) as tmpd:
            tmp = Path(tmpd)
            export_graphs(model, tmp)
            samples = sample_inputs(model, args.data, max(args.parity_samples, args.golden_samples), args.seed)
            g = model.cfg.bev
            pair = OnnxPair(session(tmp / "trunk.onnx"), session(tmp / "view.onnx"), session(tmp / "head.onnx"),
                            model.cfg.input.n_cams, model.cfg.input.layout,
                            {"normalization": {"mean": model.cfg.input.mean, "std": model.cfg.input.std},
                             "bev_grid": {"rows": g.rows, "cols": g.cols}})
            par = parity(model, pair, samples[: args.parity_samples])
            err = par["max_abs_delta_diff"]
            summary = {k: v for k, v in par.items() if not k.startswith("deltas")}
            summary.update({"tolerance": args.tol, "inputs": str(args.data) if args.data else "random",
                            "passed": bool(err <= args.tol)})
            if not err <= args.tol:
                raise ExportError(f"parity failed: max |delta_torch - delta_onnx| = {err:.3e} > {args.tol:g} "
                                  f"over {par['samples']} samples; nothing written")
            golden = golden_arrays(model, pair, samples[: args.golden_samples], view_spec(model.cfg))
            write_golden(tmp / "golden.safetensors", golden, {"bevloc": json.dumps(
                {"format": "bevloc-golden", "variant": "f32", "samples": args.golden_samples,
                 "data": str(args.data) if args.data else "random"})})
            feat_shape = tuple(pair.features(samples[0]["images"])[0].shape)
            from .macs import count

            man = build_manifest("f32", tmp, model.cfg, feat_shape, ck, args.checkpoint, index, summary,
                                 {"macs": count(model.cfg)["macs"], "golden_samples": args.golden_samples})
            write_json(man, tmp / "manifest.json")
            publish(tmp, final)
        print(f"ok: {final} (parity max |d delta| {err:.2e} <= {args.tol:g} over {par['samples']} samples; "
              f"features {par['max_abs_feature_diff']:.2e})")
        return 0
    except (ExportError, CheckpointError, ConfigError, DatasetError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
