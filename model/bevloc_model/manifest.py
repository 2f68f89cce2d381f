"""Artifact manifests and golden vectors.

Every exported variant folder (``f32``, ``int8-qdq``, ``int8-qop``) holds ``trunk.onnx``, ``view.onnx``,
``head.onnx``, ``manifest.json`` and ``golden.safetensors``. The manifest says everything the
runtime needs to feed the graphs and to trust them: sha256 of each file, input and output
names, shapes and dtypes, the image normalisation, the BEV grid, the warp grid spec, the rig
the model was trained for, the training config, and measured metrics each with the command
that measured them (``evaluate --update-manifest`` adds those).
"""

from __future__ import annotations

import collections
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from safetensors.numpy import save_file

from .config import MAP_CUT, ModelConfig, to_dict
from .digest import sha256
from .ipm import MIN_DEPTH_M, IpmSpec
from .map_encode import ATTRIBUTES, ATTRS, MAX_ELEMENTS, MAX_VECTORS

MANIFEST_FORMAT = "bevloc-model-manifest"
MANIFEST_VERSION = 2  # 2: view.onnx; the head starts at the fused BEV grid

_ONNX_DTYPES = {1: "float32", 2: "uint8", 3: "int8", 6: "int32", 7: "int64", 10: "float16", 11: "float64", 16: "bfloat16"}


def graph_io(path: Path) -> dict[str, Any]:
    """Names, shapes and dtypes of a graph's inputs and outputs, and its op histogram."""
    m = onnx.load(str(path), load_external_data=False)

    def vi(v: Any) -> dict[str, Any]:
        t = v.type.tensor_type
        return {"name": v.name, "dtype": _ONNX_DTYPES.get(t.elem_type, str(t.elem_type)),
                "shape": [d.dim_value if d.HasField("dim_value") else d.dim_param for d in t.shape.dim]}

    inits = {i.name for i in m.graph.initializer}
    ops = collections.Counter(n.op_type for n in m.graph.node)
    return {"inputs": [vi(v) for v in m.graph.input if v.name not in inits],
            "outputs": [vi(v) for v in m.graph.output],
            "opset": max((o.version for o in m.opset_import if o.domain in ("", "ai.onnx")), default=0),
            "ops": dict(sorted(ops.items()))}


HEAD_BEV_SIDE = frozenset({"bev"})
HEAD_MAP_SIDE = frozenset({"map", "vector_mask"})


def head_split(path: Path) -> dict[str, list[str]]:
    """Where the head graph divides (the manifest's ``head_split``), found from its data flow.

    Every tensor is labelled by the graph inputs it depends on. The BEV branch is what depends
    on ``bev`` alone (the reduction CNN, the encoder, the decoder's key and value projections
    of the memory); the map branch is what depends on ``map`` or ``vector_mask`` and not on
    ``bev`` (the map encoder, the queries' positional code, the first decoder layer's
    self-attention); the decoder is what depends on both, and, in a matching head, its map
    cut (``config.MAP_CUT``) and all after it, so that its map branch ends at the map features.
    The cut tensors are the branches' outputs that decoder nodes read, plus the graph inputs
    they read directly (``element_mask``). The runtime runs the two branches on two cores,
    then the decoder."""
    g = onnx.load(str(path), load_external_data=False).graph
    init = {i.name for i in g.initializer}
    deps: dict[str, frozenset[str]] = {i.name: frozenset({i.name}) for i in g.input if i.name not in init}
    graph_inputs = set(deps)
    for n in g.node:  # ONNX nodes are stored in topological order
        d = frozenset().union(*(deps.get(i, frozenset()) for i in n.input))
        if f"/{MAP_CUT}/" in n.name and d:  # not its shape constants
            # The matching head's map cut (and so all after it) is the decoder's: the map
            # branch ends at the map features, and the large unfold of the correlation runs in
            # the decoder chunk by chunk instead of being held whole as the branch's output.
            d = d | HEAD_BEV_SIDE
        for o in n.output:
            deps[o] = d
    if not HEAD_BEV_SIDE <= graph_inputs or not HEAD_MAP_SIDE <= graph_inputs:
        raise ValueError(f"{path}: the head's inputs {sorted(graph_inputs)} lack bev, map or vector_mask")

    def side(t: str) -> str:
        d = deps.get(t, frozenset())
        bev, mp = bool(d & HEAD_BEV_SIDE), bool(d & HEAD_MAP_SIDE)
        return "decoder" if bev and mp else "bev" if bev else "map" if mp else "other"

    bev_out: list[str] = []
    map_out: list[str] = []
    direct: list[str] = []
    for n in g.node:
        if not n.output or side(n.output[0]) != "decoder":
            continue
        for t in n.input:
            s = side(t)
            if s == "bev" and t not in bev_out:
                bev_out.append(t)
            elif s == "map" and t not in map_out:
                map_out.append(t)
            elif s == "other":
                direct += [i for i in sorted(deps.get(t, frozenset())) if i not in direct]
    if not bev_out or not map_out:
        raise ValueError(f"{path}: the head has no decoder joining its BEV and map branches")
    return {"bev_outputs": bev_out, "map_outputs": map_out, "decoder_inputs": [*bev_out, *map_out, *direct]}


def command_line() -> str:
    return " ".join(shlex.quote(a) for a in [Path(sys.executable).name, "-m", *_module_argv()])


def _module_argv() -> list[str]:
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    name = spec.name if spec is not None else sys.argv[0]
    return [name, *sys.argv[1:]]


def map_tensor_layout(cfg: ModelConfig) -> dict[str, Any]:
    """The head's map input as the runtime's encoder must write it: the shape per frame, the
    attribute order and the mask inputs (checked by the runtime against bevloc-core at load);
    for a matching head that splats a fixed number of vectors, that number (a frame whose map
    writes more is reported degraded by the runtime)."""
    out: dict[str, Any] = {"input": "map", "shape": [MAX_ELEMENTS, MAX_VECTORS, ATTRS], "attributes": list(ATTRIBUTES),
                           "element_mask": "element_mask", "vector_mask": "vector_mask",
                           "spec": "docs/formats/map-tensor.md"}
    cap = cfg.matching.splat_vectors
    if cfg.pose_head == "matching" and 0 < cap < MAX_ELEMENTS * MAX_VECTORS:
        out["splat_vectors"] = cap
    return out


def build_manifest(variant: str, folder: Path, cfg: ModelConfig, feat_shape: tuple[int, ...],
                   checkpoint: dict[str, Any] | None, checkpoint_path: str | None,
                   data_index: dict[str, Any] | None, parity: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """The manifest dict of a variant folder (files must already be in place)."""
    files = {}
    for role in ("trunk", "view", "head"):
        p = folder / f"{role}.onnx"
        files[role] = {"file": p.name, "sha256": sha256(p), "bytes": p.stat().st_size, **graph_io(p)}
    inp = cfg.input
    meta = (data_index or {}).get("meta", {})
    b, t = cfg.bev, cfg.topview
    ipm = IpmSpec.from_model(cfg) if cfg.view == "ipm" else None
    return {
        "format": MANIFEST_FORMAT,
        "version": MANIFEST_VERSION,
        "variant": variant,
        "model": cfg.name,
        "created_unix": int(time.time()),
        "n_cams": inp.n_cams,
        "files": files,
        "golden": {"file": "golden.safetensors", "sha256": sha256(folder / "golden.safetensors")}
        if (folder / "golden.safetensors").exists() else None,
        "normalization": {
            "layout": inp.layout, "mean": list(inp.mean), "std": list(inp.std),
            "meaning": ("trunk input is the u8 RGB image [1, H, W, 3] as in the dataset; the graph computes "
                        "(x - mean) / std, folded into its first convolution (model/bevloc_model/fold.py)" if inp.layout == "u8_nhwc" else
                        "trunk input is float32 [1, 3, H, W] = (pixel - mean) / std, pixel in [0, 255]"),
            "image_hw": [inp.image_h, inp.image_w],
            "preprocess": meta.get("preprocess"),
        },
        "feature_map": {"shape": list(feat_shape), "dtype": "float32",
                        "meaning": "trunk output = head input feat_k for camera k (rig order)"},
        "bev_grid": {"x_min": b.x_min, "x_max": b.x_max, "y_min": b.y_min, "y_max": b.y_max, "cell_m": b.cell_m,
                     "rows": b.rows, "cols": b.cols,
                     "layout": "row r: x = x_max - (r + 0.5) cell (row 0 ahead); col c: y = y_max - (c + 0.5) cell"},
        "warp": {"spec": "docs/formats/warp-tables.md", "topview": to_dict(t),
                 # With the IPM view the "top views" are the feature maps themselves (T = h * w).
                 "topview_rows": ipm.feat_rows if ipm else t.rows, "topview_cols": ipm.feat_cols if ipm else t.cols,
                 "view": cfg.view,
                 **({"ipm": {"feat_rows": ipm.feat_rows, "feat_cols": ipm.feat_cols, "stride": ipm.stride,
                             "min_depth_m": MIN_DEPTH_M}} if ipm else {}),
                 "warp_index": {"dtype": "int64", "shape": [1, inp.n_cams, 4, b.rows * b.cols]},
                 "warp_weight": {"dtype": "float32", "shape": [1, inp.n_cams, 4, b.rows * b.cols]},
                 "coverage": {"dtype": "float32", "shape": [1, b.rows * b.cols]}},
        "map_tensor": map_tensor_layout(cfg),
        "output": {"name": "delta", "shape": [1, 3], "dtype": "float32",
                   "meaning": "init_from_true estimate (dx m, dy m, dyaw rad) in the initial vehicle frame; "
                              "refined world_from_vehicle = world_from_init * delta"},
        **({"sigma_output": {"name": "sigma", "shape": [1, 3], "dtype": "float32",
                             "meaning": "per-axis one-sigma of delta (m, m, rad), from the matching posterior, "
                                        "calibrated on held-out towns separately for maps with and without a "
                                        "longitudinal cue in range (read by the head from its map input); the "
                                        "runtime publishes it as the covariance"}}
           if cfg.pose_head == "matching" else {}),
        "head_split": head_split(folder / "head.onnx"),
        "rig": {"name": meta.get("rig", {}).get("name"), "sha256": meta.get("rig", {}).get("sha256"),
                "cameras": [{"name": c.get("name"), "vehicle_from_camera": c.get("vehicle_from_camera"),
                             "intrinsics": c.get("intrinsics")} for c in meta.get("cameras", [])]},
        "model_config": to_dict(cfg),
        "training": {"checkpoint": checkpoint_path,
                     "step": (checkpoint or {}).get("step"),
                     "samples_seen": (checkpoint or {}).get("samples_seen"),
                     "train_config": (checkpoint or {}).get("train_config"),
                     # The runs the weights came through before this one (oldest first), so the
                     # manifest names every dataset the shipped weights were trained on.
                     "earlier_runs": (checkpoint or {}).get("earlier_runs", [])},
        "parity": parity,
        "metrics": {},
        "made_by": command_line(),
        **extra,
    }


def publish(tmp: Path, final: Path) -> None:
    """Replaces ``final`` with a copy of the finished folder ``tmp`` (world-readable)."""
    import os
    import shutil

    if final.exists():
        shutil.rmtree(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(tmp, final)
    os.chmod(final, 0o755)
    for p in final.iterdir():
        os.chmod(p, 0o644)


def write_json(obj: Any, path: Path) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    tmp.replace(path)


def write_golden(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, str]) -> None:
    """Golden vectors as safetensors (the format the Rust side already reads)."""
    save_file({k: np.ascontiguousarray(v) for k, v in arrays.items()}, str(path), metadata=meta)
