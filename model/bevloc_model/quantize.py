"""int8 post-training static quantization of an exported pair, in QDQ and QOperator formats.

    python -m bevloc_model.quantize --export runs/edge/export --data data/karlsruhe-train \
        --calib-samples 256

reads ``<export>/f32/`` and writes ``<export>/int8-qdq/`` and ``<export>/int8-qop/`` (same
files as f32: trunk.onnx, view.onnx, head.onnx, manifest.json, golden.safetensors).

Calibration: the activation ranges over ``--calib-samples`` real (sample, perturbation) pairs
spread over the dataset: each camera image for the trunk, the f32 trunk's features for the view
graph, and the head's real inputs (those features' top views fused with the sample's warp
tables, and its map) for the head. ``--calib-method`` picks how a range is read from them:
``percentile`` (the default: the central ``--calib-percentile`` % of the values, 99.999, both
tails cut equally, from a 2,048-bin histogram) or ``minmax`` (the extremes seen; the bundles
up to G). Chosen on held-out towns, not on Tokyo (``model/scripts/int8_calibration.py``,
model/doc/experiments.md "int8 calibration on held-out towns"): over 600 towns-val pairs the
percentile graphs' pose lies closer to f32's on every axis (mean |int8 - f32| lateral 8.1 mm
against MinMax's 10.1, longitudinal 32 against 39 mm, yaw 0.027 against 0.031 deg). The
ranges are collected in chunks of at most ``CHUNK`` inputs, so the histogram holds one
chunk's intermediate tensors at a time, not the whole set's. Weights are int8 per channel,
activations uint8 per tensor.

Only Conv and weight MatMuls are quantized (see ``activation_matmuls`` and ``QUANT_OPS`` for
why not the attention MatMuls and Gemm). Everything else (the Gather warp, LayerNorm,
Softmax, the masks, the additive key-padding bias) stays float, so no -1e4 mask value ever
reaches a quantized tensor (a -1e9 mask in a quantized op wrecked calibration in the
prototype). Note from the facts: tract runs QDQ graphs in f32 (with extra passes) while
QOperator reaches int8 kernels; measure both in the runtime. By default three of the Convs
stay float too (``sensitive_nodes``: the image's first Conv and the map branch's two;
``--keep-float`` names others, ``--keep-float none`` quantizes every one).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np
from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                      quantize_static)
from onnxruntime.quantization.shape_inference import quant_pre_process

from .config import model_config_from_dict
from .data import BevlocDataset, DatasetError, all_pairs, dataset_for
from .manifest import build_manifest, publish, write_golden, write_json
from .onnx_runner import OnnxPair, session
from .view_tables import ViewSpec, view_spec

# No Gemm: QOperator writes a quantized Gemm as QGemm (com.microsoft), which tract cannot
# read; the only Gemms left unfused are the pose head's two small Linears (about 33k MACs).
QUANT_OPS = ["Conv", "MatMul"]


def activation_matmuls(path: Path) -> list[str]:
    """MatMul nodes whose two inputs are both activations (attention scores and attention times
    values). They stay float: quantizing them puts a QuantizeLinear on the softmax output, which
    tract 0.23.10 fuses into its quantized softmax and then computes wrongly for uint8 (every
    probability saturated to 255 on the golden sample, delta off by 0.38 m, while onnxruntime
    and a lone QLinearMatMul agree bit for bit). They hold no weights, so nothing is lost in size.
    """
    import onnx

    g = onnx.load(str(path), load_external_data=False).graph
    consts = {i.name for i in g.initializer} | {o for n in g.node if n.op_type == "Constant" for o in n.output}
    return [n.name for n in g.node if n.op_type == "MatMul" and not any(i in consts for i in n.input)]


def posterior_matmuls(path: Path) -> list[str]:
    """MatMul nodes that read a Softmax output, directly or through other ops: the matching
    head's posterior means and variances (probabilities times the hypotheses' coordinates).
    They stay float: a uint8 probability has 1/255 resolution, coarser than the sub-cell
    interpolation the pose is read with."""
    import onnx

    g = onnx.load(str(path), load_external_data=False).graph
    tainted: set[str] = set()
    out = []
    for n in g.node:  # topological order
        hit = n.op_type == "Softmax" or any(i in tainted for i in n.input)
        if hit:
            tainted.update(n.output)
            if n.op_type == "MatMul":
                out.append(n.name)
    return out
FORMATS = {"qdq": QuantFormat.QDQ, "qop": QuantFormat.QOperator}


# No entropy: quantize_static passes no bin count to onnxruntime's entropy calibrator, whose
# default (128 bins for 128 quantized bins) leaves it a single candidate, the full range, so it
# wrote the MinMax graphs byte for byte.
CALIB_METHODS = {"minmax": CalibrationMethod.MinMax, "percentile": CalibrationMethod.Percentile}
# Calibration inputs per collection chunk: the histogram calibrators keep every intermediate
# tensor of a chunk in memory (the trunk's 21 calibrated tensors hold 3.0 MB per camera image,
# by onnx shape inference on the edge export).
CHUNK = 64


class _Reader(CalibrationDataReader):
    """The calibration inputs as a list of items and the function that makes an item's feeds,
    so that onnxruntime can collect them chunk by chunk (``set_range``, CalibStridedMinMax)."""

    def __init__(self, items: list[Any], feeds: Callable[[Any], dict[str, np.ndarray]]) -> None:
        self._items, self._feeds = items, feeds
        self._it: Iterator[Any] = iter(items)

    def __len__(self) -> int:
        return len(self._items)

    def set_range(self, start_index: int, end_index: int) -> None:
        self._it = iter(self._items[start_index:end_index])

    def get_next(self) -> dict[str, np.ndarray] | None:
        item = next(self._it, None)
        return None if item is None else self._feeds(item)


def chunk_size(n: int, most: int = CHUNK) -> int:
    """The largest chunk of at most ``most`` inputs that divides ``n`` (onnxruntime's strided
    collection refuses a remainder)."""
    return max(d for d in range(1, min(n, most) + 1) if n % d == 0)


def _samples(ds: BevlocDataset, n: int) -> list[tuple[int, int]]:
    return all_pairs(len(ds), ds.k, n)[:n]


def trunk_reader(pair: OnnxPair, ds: BevlocDataset, pairs: list[tuple[int, int]]) -> _Reader:
    """One input per camera image of each pair."""
    return _Reader([(i, c) for i, _ in pairs for c in range(pair.n_cams)],
                   lambda ic: {"image": pair.trunk_input(ds.read(ic[0], ("images",))["images"][ic[1]])})


def view_reader(pair: OnnxPair, ds: BevlocDataset, pairs: list[tuple[int, int]]) -> _Reader:
    return _Reader(list(pairs), lambda p: pair.view_feeds(pair.features(ds.read(p[0], ("images",))["images"])))


def head_reader(pair: OnnxPair, ds: BevlocDataset, pairs: list[tuple[int, int]], spec: ViewSpec) -> _Reader:
    def feeds(p: tuple[int, int]) -> dict[str, np.ndarray]:
        return pair.item_feeds({k: v.numpy() for k, v in ds[p].items()}, spec)[0]
    return _Reader(list(pairs), feeds)


def trunk_matmuls(path: Path) -> list[str]:
    """The trunk's MatMul nodes: with the IPM view these are its exact 2x upsampling of the
    1/16 output (constant 0 / 0.5 / 1 matrices, ``network/trunk.py``), which must read the
    coarse map at the fine cells' centres. They stay float: they hold no learned weight,
    cost 0.49 M multiply-adds per camera (16 x 8 x 20 x 32 + 32 x 16 x 20 x 40, against the
    trunk's 40.7 M), and quantized they would requantize the deep features once more on their
    way to the BEV."""
    import onnx

    g = onnx.load(str(path), load_external_data=False).graph
    return [n.name for n in g.node if n.op_type == "MatMul"] if path.name == "trunk.onnx" else []


def quantizable_nodes(path: Path, exclude: list[str]) -> list[str]:
    """The nodes of ``QUANT_OPS`` that are not excluded."""
    import onnx

    g = onnx.load(str(path), load_external_data=False).graph
    return [n.name for n in g.node if n.op_type in QUANT_OPS and n.name not in exclude]


def always_float(path: Path) -> list[str]:
    """The Conv and MatMul nodes of a graph that are never quantized (the three kinds above)."""
    return activation_matmuls(path) + posterior_matmuls(path) + trunk_matmuls(path)


def sensitive_nodes(folder: Path) -> list[str]:
    """The nodes left float by default, chosen on towns-val by quantizing one node at a time
    (model/doc/experiments.md, "int8 calibration on held-out towns"): the trunk's first Conv,
    which reads the image (alone int8 it moved the pose 3.9 mm laterally on average), and the
    map branch's Convs (5.7 and 3.4 mm; every other node 0.5 to 1.4 mm). Left float, they take
    the mean |int8 - f32| from 8.1 to 3.1 mm laterally; they are 47.7 M of the edge frame's
    777.8 M MACs (the first Conv 3.3 M per camera, the map branch 27.8 M; onnx shape inference)."""
    trunk = quantizable_nodes(folder / "trunk.onnx", always_float(folder / "trunk.onnx"))
    head = quantizable_nodes(folder / "head.onnx", always_float(folder / "head.onnx"))
    return trunk[:1] + [n for n in head if "/map_net/" in n]


def quantize_one(src: Path, dst: Path, reader: _Reader, fmt: QuantFormat, method: str = "minmax",
                 percentile: float = 99.999, keep_float: Sequence[str] = (), cache: Path | None = None) -> None:
    """``keep_float``: more node names to leave float (``--keep-float``); ``cache``: a file of
    this graph's calibration ranges, written on the first call and read on the next ones (the
    ranges do not depend on which nodes are then quantized)."""
    exclude = always_float(src) + list(keep_float)
    if not quantizable_nodes(src, exclude):
        # Nothing to quantize (the IPM view graph is reshapes and a transpose): the graph ships
        # as it is (onnxruntime's histogram calibrators refuse a graph with nothing to calibrate).
        shutil.copyfile(src, dst)
        return
    with tempfile.TemporaryDirectory() as tmpd:
        pre = Path(tmpd) / "pre.onnx"
        # skip_optimization: onnxruntime's optimizer would fuse MatMul + Add into Gemm, which
        # QOperator then writes as QGemm, a com.microsoft op that tract cannot read
        # ("Unimplemented(QGemm)"); unfused, they become QLinearMatMul + a float Add.
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=True, skip_optimization=True)
        # reduce_range: 7-bit weights, so that a u8 x s8 pair sum fits int16 and onnxruntime's
        # AVX2 kernels (vpmaddubsw, on CPUs without VNNI) do not saturate: its int8 results,
        # and so the golden vectors the runtime is checked against, are then exact integer
        # arithmetic on every x86-64 CPU, as tract's are (unreduced, the trunk's features of
        # the two differed by 0.89 on the golden sample exported on an AVX2-only machine).
        quantize_static(str(pre), str(dst), reader, quant_format=fmt, per_channel=True, reduce_range=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        op_types_to_quantize=QUANT_OPS, nodes_to_exclude=exclude,
                        calibrate_method=CALIB_METHODS[method],
                        extra_options={"ActivationSymmetric": False, "CalibPercentile": percentile,
                                       "CalibStridedMinMax": chunk_size(len(reader))},
                        calibration_cache_path=cache)


def calib_record(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {"name": args.calib_method}
    if args.calib_method == "percentile":
        out["percentile"] = args.calib_percentile
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="int8 static quantization (QDQ and QOperator) of an export")
    ap.add_argument("--export", type=Path, required=True, help="folder holding f32/ (from bevloc_model.export)")
    ap.add_argument("--data", type=Path, required=True, help="calibration dataset folder (training data)")
    ap.add_argument("--calib-samples", type=int, default=256)
    ap.add_argument("--calib-method", choices=sorted(CALIB_METHODS), default="percentile",
                    help="how an activation's range is read from the calibration values")
    ap.add_argument("--calib-percentile", type=float, default=99.999,
                    help="percentile: the central share (%%) of the values the range keeps")
    ap.add_argument("--formats", nargs="+", choices=sorted(FORMATS), default=["qdq", "qop"])
    ap.add_argument("--check-samples", type=int, default=8, help="pairs for the int8-vs-f32 deviation check")
    ap.add_argument("--keep-float", nargs="+", default=None, metavar="NODE",
                    help="Conv or MatMul node names (of any graph) to leave float; 'none' quantizes every one "
                         "(default: the trunk's first Conv and the map branch's Convs, sensitive_nodes)")
    ap.add_argument("--calib-cache", type=Path, default=None,
                    help="folder of calibration ranges kept between runs on the same export, data, method and "
                         "pairs (a study's: int8_calibration.py); nothing is checked but the method")
    args = ap.parse_args(argv)
    f32 = args.export / "f32"
    try:
        man = json.loads((f32 / "manifest.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        print(f"error: {f32}/manifest.json: {e} (run bevloc_model.export first)", file=sys.stderr)
        return 1
    cfg = model_config_from_dict(man["model_config"], str(f32 / "manifest.json"))
    spec = view_spec(cfg)
    try:
        ds = dataset_for(cfg, args.data)
    except DatasetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if args.keep_float is None:
        args.keep_float = sensitive_nodes(f32)
    elif args.keep_float == ["none"]:
        args.keep_float = []
    known = {n for g in ("trunk", "view", "head") for n in quantizable_nodes(f32 / f"{g}.onnx", [])}
    unknown = [n for n in args.keep_float if n not in known]
    if unknown:
        print(f"error: --keep-float {unknown}: no Conv or MatMul of that name in {f32}", file=sys.stderr)
        return 2
    if args.calib_cache is not None:
        args.calib_cache.mkdir(parents=True, exist_ok=True)
    ref = OnnxPair.open(f32)
    calib = _samples(ds, args.calib_samples)
    check = [(i, k) for i, k in _samples(ds, args.check_samples)]
    for name in args.formats:
        variant = f"int8-{name}"
        out = args.export / variant
        with tempfile.TemporaryDirectory(dir=args.export) as tmpd:
            tmp = Path(tmpd)
            how: dict[str, Any] = {"method": args.calib_method, "percentile": args.calib_percentile,
                                   "keep_float": args.keep_float}
            readers = {"trunk": trunk_reader(ref, ds, calib), "view": view_reader(ref, ds, calib),
                       "head": head_reader(ref, ds, calib, spec)}
            for graph, reader in readers.items():
                cache = None if args.calib_cache is None else args.calib_cache / f"{graph}.json"
                quantize_one(f32 / f"{graph}.onnx", tmp / f"{graph}.onnx", reader, FORMATS[name], cache=cache, **how)
            q = OnnxPair(session(tmp / "trunk.onnx"), session(tmp / "view.onnx"), session(tmp / "head.onnx"),
                         ref.n_cams, ref.layout, man)
            diffs, golden_rows = [], []
            for p in check:
                it = {k: v.numpy() for k, v in ds[p].items()}
                feeds_ref, t = ref.item_feeds(it, spec)
                d_ref = ref.delta(feeds_ref)
                d_q = q.delta(q.item_feeds(it, spec)[0])
                diffs.append(np.abs(d_ref - d_q))
                golden_rows.append((it, t, d_q))
            dd = np.stack(diffs)
            from .export import golden_arrays

            samples = [it for it, _, _ in golden_rows[: man.get("golden_samples", 2)]]
            write_golden(tmp / "golden.safetensors", golden_arrays(None, q, samples, spec),
                         {"bevloc": json.dumps({"format": "bevloc-golden", "variant": variant, "samples": len(samples),
                                                "data": str(args.data)})})
            parity = {"reference": "f32 onnx", "samples": len(check), "inputs": str(args.data),
                      "max_abs_delta_diff": float(dd.max()), "mean_abs_delta_diff": [float(v) for v in dd.mean(0)],
                      "note": "int8 is not gated on parity; its accuracy is measured by evaluate"}
            ck_info = man.get("training", {})
            m2 = build_manifest(variant, tmp, cfg, tuple(man["feature_map"]["shape"]),
                                {"step": ck_info.get("step"), "samples_seen": ck_info.get("samples_seen"),
                                 "train_config": ck_info.get("train_config")}, ck_info.get("checkpoint"),
                                {"meta": {"rig": {"name": man["rig"]["name"], "sha256": man["rig"]["sha256"]},
                                          "cameras": man["rig"]["cameras"],
                                          "preprocess": man["normalization"].get("preprocess")}},
                                parity, {"quantization": {"format": name, "ops": QUANT_OPS, "weights": "int8 per channel",
                                                          "activations": f"uint8 per tensor ({args.calib_method})",
                                                          "float_nodes": args.keep_float,
                                                          "calibration": {"data": str(args.data),
                                                                          "pairs": len(calib),
                                                                          "method": calib_record(args)}},
                                         "macs": man.get("macs")})
            write_json(m2, tmp / "manifest.json")
            publish(tmp, out)
        print(f"ok: {out} (max |delta int8 - f32| {dd.max():.2e} over {len(check)} pairs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
