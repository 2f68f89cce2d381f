"""Choose the int8 calibration on held-out towns, not on Tokyo (model/doc/experiments.md,
"int8 calibration on held-out towns").

    python model/scripts/int8_calibration.py --export runs/ship-edge --calib data/towns-train-s101 \
        --val data/towns-val --pairs 400 --out runs/int8-study \
        --variants minmax:256 percentile:256:99.999

Each variant ``METHOD:PAIRS[:PERCENTILE]`` is a QOperator quantization of ``<export>/f32`` (the
shipped format, ``bevloc_model.quantize``) of every quantizable node (``--keep-float none``),
written to ``<out>/<variant>/``; every one is then run
through onnxruntime on the same evenly spread ``--pairs`` of ``--val`` beside f32. Printed per
variant: the MAE per axis against the truth and the mean |int8 - f32| of the pose per axis
(the quantization's own error, which 400 pairs measure far more tightly than the MAE).
``--attribute`` also runs the first variant with only one of its three graphs int8 (the
others f32), which shows which graph carries the quantization error; ``--single-nodes`` runs it
with only one quantized node int8 at a time (the others float; the calibration ranges computed
once, ``quantize --calib-cache``), which shows which layer does; ``--keep-float-sets`` runs it
with each given comma-separated set of nodes left float. The table goes to
``<out>/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from bevloc_model.config import model_config_from_dict
from bevloc_model.evaluate import onnx_predict
from bevloc_model.inference import PairView
from bevloc_model.data import BevlocDataset, all_pairs, dataset_for
from bevloc_model.metrics import pose_errors, summarize
from bevloc_model.onnx_runner import OnnxPair
from bevloc_model.view_tables import ViewSpec, view_spec

GRAPHS = ("trunk", "view", "head")


def parse_variant(text: str) -> dict[str, Any]:
    """``minmax:256``, ``percentile:256:99.99`` -> method, pairs, percentile."""
    parts = text.split(":")
    if len(parts) not in (2, 3) or not parts[1].isdigit() or (len(parts) == 3) != (parts[0] == "percentile"):
        raise argparse.ArgumentTypeError(f"variant {text!r}: expected METHOD:PAIRS, or percentile:PAIRS:PCT")
    return {"name": text.replace(":", "-"), "method": parts[0], "pairs": int(parts[1]),
            "percentile": float(parts[2]) if len(parts) == 3 else 99.999}


def mixed(f32: OnnxPair, q: OnnxPair, int8_graphs: tuple[str, ...]) -> OnnxPair:
    """f32's sessions with the graphs named in ``int8_graphs`` taken from ``q``."""
    sess = {g: getattr(q if g in int8_graphs else f32, g) for g in GRAPHS}
    return OnnxPair(sess["trunk"], sess["view"], sess["head"], f32.n_cams, f32.layout, f32.manifest)


def deltas(pair: OnnxPair, ds: BevlocDataset, pairs: list[tuple[int, int]], spec: ViewSpec) -> dict[str, np.ndarray]:
    """evaluate's onnxruntime pass over the pairs: delta and target [N, 3] among its arrays."""
    return onnx_predict(pair, PairView(ds, pairs), spec, lambda j: None)


def row(name: str, d: np.ndarray, d_f32: np.ndarray, target: np.ndarray, seconds: float) -> dict[str, Any]:
    s = summarize(pose_errors(d, target))
    dev = np.abs(d - d_f32).mean(0)
    return {"variant": name, "lon_mae": s["lon_mae"], "lat_mae": s["lat_mae"], "yaw_mae": s["yaw_mae"],
            "lon_p90": s["lon_p90"], "lat_p90": s["lat_p90"], "yaw_p90": s["yaw_p90"],
            "dev_lon": float(dev[0]), "dev_lat": float(dev[1]), "dev_yaw_deg": float(np.degrees(dev[2])),
            "seconds": round(seconds, 1)}


def main(argv: list[str] | None = None) -> int:
    from bevloc_model.quantize import always_float, quantizable_nodes
    from bevloc_model.quantize import main as quantize_main

    ap = argparse.ArgumentParser(description="int8 calibrations compared on held-out towns")
    ap.add_argument("--export", type=Path, required=True, help="folder holding f32/")
    ap.add_argument("--calib", type=Path, required=True, help="calibration (training) dataset")
    ap.add_argument("--val", type=Path, required=True, help="held-out dataset the variants are compared on")
    ap.add_argument("--pairs", type=int, default=400)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--variants", type=parse_variant, nargs="+", required=True)
    ap.add_argument("--attribute", action="store_true", help="the first variant one graph at a time")
    ap.add_argument("--single-nodes", action="store_true", help="the first variant one quantized node at a time")
    ap.add_argument("--keep-float-sets", nargs="+", default=[], metavar="NODE,NODE",
                    help="the first variant with each set of nodes left float")
    args = ap.parse_args(argv)
    f32_dir = args.export / "f32"
    f32 = OnnxPair.open(f32_dir)
    cfg = model_config_from_dict(f32.manifest["model_config"], str(f32_dir / "manifest.json"))
    spec = view_spec(cfg)
    ds = dataset_for(cfg, args.val)
    pairs = all_pairs(len(ds), ds.k, args.pairs)
    t0 = time.time()
    ref = deltas(f32, ds, pairs, spec)
    d_f32, target = ref["delta"], ref["target"]
    rows = [row("f32", d_f32, d_f32, target, time.time() - t0)]
    print(json.dumps(rows[-1]), flush=True)
    def quantized(v: dict[str, Any], name: str, keep_float: list[str]) -> tuple[OnnxPair, float]:
        vdir = args.out / name
        vdir.mkdir(parents=True, exist_ok=True)
        (vdir / "f32").unlink(missing_ok=True)
        (vdir / "f32").symlink_to(f32_dir.resolve())
        t0 = time.time()
        rc = quantize_main(["--export", str(vdir), "--data", str(args.calib), "--calib-samples", str(v["pairs"]),
                            "--calib-method", v["method"], "--calib-percentile", str(v["percentile"]),
                            "--formats", "qop", "--calib-cache", str(args.out / v["name"] / "calib-cache"),
                            "--keep-float", *(keep_float or ["none"])])
        if rc != 0:
            raise SystemExit(f"error: quantization {name} failed")
        return OnnxPair.open(vdir / "int8-qop"), time.time() - t0

    def measure(name: str, pair: OnnxPair, t_quant: float, **extra: Any) -> None:
        t0 = time.time()
        r = row(name, deltas(pair, ds, pairs, spec)["delta"], d_f32, target, time.time() - t0)
        r.update({"quantize_seconds": round(t_quant, 1), **extra})
        rows.append(r)
        print(json.dumps(rows[-1]), flush=True)

    for k, v in enumerate(args.variants):
        q, t_quant = quantized(v, v["name"], [])
        measure(v["name"], q, t_quant)
        if k != 0:
            continue
        if args.attribute:
            for g in GRAPHS:
                measure(f"{v['name']} ({g} int8 only)", mixed(f32, q, (g,)), 0.0)
        nodes = [n for g in GRAPHS for n in quantizable_nodes(f32_dir / f"{g}.onnx", always_float(f32_dir / f"{g}.onnx"))]
        if args.single_nodes:
            for j, node in enumerate(nodes):
                pq, tq = quantized(v, f"{v['name']}-only-{j}", [n for n in nodes if n != node])
                measure(f"{v['name']} (only {node} int8)", pq, tq, int8_nodes=[node])
        for j, text in enumerate(args.keep_float_sets):
            keep = [n for n in text.split(",") if n]
            pq, tq = quantized(v, f"{v['name']}-float-{j}", keep)
            measure(f"{v['name']} ({len(keep)} nodes float)", pq, tq, float_nodes=keep)
    summary = {"export": str(args.export), "calib": str(args.calib), "val": str(args.val), "pairs": len(pairs),
               "command": " ".join(["python", "model/scripts/int8_calibration.py", *(argv or sys.argv[1:])]),
               "rows": rows}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print("| variant | lat MAE | lon MAE | yaw MAE (deg) | mean abs int8-f32 lat | lon | yaw (deg) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['lat_mae']:.4f} | {r['lon_mae']:.4f} | {r['yaw_mae']:.4f} | {r['dev_lat']:.4f} | "
              f"{r['dev_lon']:.4f} | {r['dev_yaw_deg']:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
