#!/usr/bin/env python3
"""tract (bevloc's step) against onnxruntime on the same model, in the same run.

    taskset -c 0,1 python3 benches/ort_ratio.py [--variant f32|int8-qop] [--runs 50] [--no-cargo]

1. Runs the criterion bench of the whole step (``cargo bench -p bevloc-benches --bench step
   -- step/``) unless --no-cargo, and reads its medians from target/criterion.
2. Times onnxruntime (PyPI, CPU provider, 2 intra-op threads) on the same bundle: six trunk
   calls and one head call on the bundle's golden inputs, median over --runs.
3. Prints both and the ratio onnxruntime / bevloc (above 1: bevloc is faster).

The comparison is conservative for bevloc: its step also decodes, crops and resizes six
1600x900 frames and queries and encodes the map; onnxruntime gets the 320x128 inputs ready.
Needs numpy, safetensors and onnxruntime (model/requirements-ci.txt).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
from safetensors.numpy import load_file

ROOT = Path(__file__).resolve().parent.parent


def ort_median_ms(bundle: Path, runs: int, threads: int) -> float:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    trunk = ort.InferenceSession(str(bundle / "trunk.onnx"), opts, providers=["CPUExecutionProvider"])
    head = ort.InferenceSession(str(bundle / "head.onnx"), opts, providers=["CPUExecutionProvider"])
    g = load_file(str(bundle / "golden.safetensors"))
    images = g["images"][0]
    feeds = {k: g[k] for k in ("warp_index", "warp_weight", "coverage", "map", "element_mask", "vector_mask")}

    def once() -> None:
        for c in range(images.shape[0]):
            feeds[f"feat_{c}"] = trunk.run(["features"], {"image": images[c][None]})[0]
        head.run(["delta"], feeds)

    for _ in range(5):
        once()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        once()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def criterion_median_ms(variant: str, threads: int) -> float | None:
    d = ROOT / "target" / "criterion" / "step" / f"{variant}_{threads}t" / "new" / "estimates.json"
    if not d.is_file():
        return None
    return json.loads(d.read_text())["median"]["point_estimate"] / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="f32", choices=["f32", "int8-qop"])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--no-cargo", action="store_true", help="reuse the last criterion results")
    args = ap.parse_args()
    if not args.no_cargo:
        subprocess.run(["cargo", "bench", "-p", "bevloc-benches", "--bench", "step", "--", "step/"],
                       cwd=ROOT, check=True)
    bundle = ROOT / "model" / "artifacts" / "edge" / args.variant
    print(f"| {args.variant} | median (ms) |\n|---|---|")
    ort_ms = ort_median_ms(bundle, args.runs, 2)
    print(f"| onnxruntime {ort.__version__}, 2 threads, model only | {ort_ms:.1f} |")
    for t in (1, 2):
        ms = criterion_median_ms(args.variant, t)
        if ms is None:
            print(f"no criterion result for step/{args.variant}/{t}t: run without --no-cargo", file=sys.stderr)
            return 1
        print(f"| bevloc step, {t} thread(s), frames to pose | {ms:.1f} |")
    ms2 = criterion_median_ms(args.variant, 2)
    assert ms2 is not None
    print(f"\nratio onnxruntime / bevloc (2 threads): {ort_ms / ms2:.2f}x (above 1: bevloc is faster)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
