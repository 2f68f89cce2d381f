"""int8 post-training static quantization of an exported pair, in QDQ and QOperator formats.

    python -m bevloc_model.quantize --export runs/edge/export --data data/karlsruhe-train \
        --calib-samples 256

reads ``<export>/f32/`` and writes ``<export>/int8-qdq/`` and ``<export>/int8-qop/`` (same
files as f32: trunk.onnx, view.onnx, head.onnx, manifest.json, golden.safetensors).

Calibration: MinMax over ``--calib-samples`` real (sample, perturbation) pairs spread over the
dataset: each camera image for the trunk, the f32 trunk's features for the view graph, and the
head's real inputs (those features' top views fused with the sample's warp tables, and its map)
for the head. Weights are int8 per channel, activations
uint8 per tensor.

Only Conv and weight MatMuls are quantized (see ``activation_matmuls`` and ``QUANT_OPS`` for
why not the attention MatMuls and Gemm). Everything else (the Gather warp, LayerNorm,
Softmax, the masks, the additive key-padding bias) stays float, so no -1e4 mask value ever
reaches a quantized tensor (a -1e9 mask in a quantized op wrecked calibration in the
prototype). Note from the facts: tract runs QDQ graphs in f32 (with extra passes) while
QOperator reaches int8 kernels; measure both in the runtime.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                      quantize_static)
from onnxruntime.quantization.shape_inference import quant_pre_process

from .config import model_config_from_dict
from .data import BevlocDataset, DatasetError, all_pairs
from .manifest import build_manifest, publish, write_golden, write_json
from .onnx_runner import OnnxPair, session
from .view_tables import ViewSpec, view_spec, view_tables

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


class _Reader(CalibrationDataReader):
    def __init__(self, feeds: Iterator[dict[str, np.ndarray]]) -> None:
        self._it = feeds

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._it, None)


def _samples(ds: BevlocDataset, n: int) -> list[tuple[int, int]]:
    return all_pairs(len(ds), ds.k, n)[:n]


def trunk_feeds(pair: OnnxPair, ds: BevlocDataset, pairs: list[tuple[int, int]]) -> Iterator[dict[str, np.ndarray]]:
    for i, _ in pairs:
        imgs = ds.read(i, ("images",))["images"]
        for c in range(pair.n_cams):
            yield {"image": pair.trunk_input(imgs[c])}


def view_feeds(pair: OnnxPair, ds: BevlocDataset, pairs: list[tuple[int, int]]) -> Iterator[dict[str, np.ndarray]]:
    for i, _ in pairs:
        yield pair.view_feeds(pair.features(ds.read(i, ("images",))["images"]))


def head_feeds(pair: OnnxPair, ds: BevlocDataset, pairs: list[tuple[int, int]], spec: ViewSpec
               ) -> Iterator[dict[str, np.ndarray]]:
    for p in pairs:
        it = {k: v.numpy() for k, v in ds[p].items()}
        t = view_tables(spec, it["vehicle_from_camera"], it["intrinsics"])
        yield pair.head_feeds(pair.features(it["images"]), t, it["map"], it["element_mask"], it["vector_mask"])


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


def quantize_one(src: Path, dst: Path, reader: CalibrationDataReader, fmt: QuantFormat) -> None:
    exclude = activation_matmuls(src) + posterior_matmuls(src) + trunk_matmuls(src)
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
                        calibrate_method=CalibrationMethod.MinMax,
                        extra_options={"ActivationSymmetric": False})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="int8 static quantization (QDQ and QOperator) of an export")
    ap.add_argument("--export", type=Path, required=True, help="folder holding f32/ (from bevloc_model.export)")
    ap.add_argument("--data", type=Path, required=True, help="calibration dataset folder (training data)")
    ap.add_argument("--calib-samples", type=int, default=256)
    ap.add_argument("--formats", nargs="+", choices=sorted(FORMATS), default=["qdq", "qop"])
    ap.add_argument("--check-samples", type=int, default=8, help="pairs for the int8-vs-f32 deviation check")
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
        ds = BevlocDataset(args.data, expect_cams=cfg.input.n_cams, expect_image_hw=(cfg.input.image_h, cfg.input.image_w))
    except DatasetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    ref = OnnxPair.open(f32)
    calib = _samples(ds, args.calib_samples)
    check = [(i, k) for i, k in _samples(ds, args.check_samples)]
    for name in args.formats:
        variant = f"int8-{name}"
        out = args.export / variant
        with tempfile.TemporaryDirectory(dir=args.export) as tmpd:
            tmp = Path(tmpd)
            quantize_one(f32 / "trunk.onnx", tmp / "trunk.onnx", _Reader(trunk_feeds(ref, ds, calib)), FORMATS[name])
            quantize_one(f32 / "view.onnx", tmp / "view.onnx", _Reader(view_feeds(ref, ds, calib)), FORMATS[name])
            quantize_one(f32 / "head.onnx", tmp / "head.onnx", _Reader(head_feeds(ref, ds, calib, spec)), FORMATS[name])
            q = OnnxPair(session(tmp / "trunk.onnx"), session(tmp / "view.onnx"), session(tmp / "head.onnx"),
                         ref.n_cams, ref.layout, man)
            diffs, golden_rows = [], []
            for p in check:
                it = {k: v.numpy() for k, v in ds[p].items()}
                t = view_tables(spec, it["vehicle_from_camera"], it["intrinsics"])
                d_ref = ref.delta(ref.head_feeds(ref.features(it["images"]), t, it["map"], it["element_mask"],
                                                 it["vector_mask"]))
                d_q = q.delta(q.head_feeds(q.features(it["images"]), t, it["map"], it["element_mask"], it["vector_mask"]))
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
                                                          "activations": "uint8 per tensor (MinMax)",
                                                          "calibration": {"data": str(args.data),
                                                                          "pairs": len(calib)}},
                                         "macs": man.get("macs")})
            write_json(m2, tmp / "manifest.json")
            publish(tmp, out)
        print(f"ok: {out} (max |delta int8 - f32| {dd.max():.2e} over {len(check)} pairs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
