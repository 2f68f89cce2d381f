"""Latency of an exported pair through onnxruntime: six trunk calls + one head call per frame.

    python -m bevloc_model.bench_onnx --onnx runs/edge/export/f32 --data data/tokyo-test --threads 1

Prints the median over ``--frames`` frames (after 3 warm-up frames) of the trunk calls, the
head call and their sum, and the time of the numpy warp tables (once per rig in the runtime).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .config import model_config_from_dict
from .data import BevlocDataset
from .onnx_runner import OnnxPair
from .view_tables import view_spec, view_tables


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--onnx", type=Path, nargs="+", required=True, help="variant folder(s)")
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--threads", type=int, nargs="+", default=[1])
    ap.add_argument("--frames", type=int, default=15)
    args = ap.parse_args(argv)
    ds = BevlocDataset(args.data)
    it = {k: v.numpy() for k, v in ds[(0, 0)].items()}
    for folder in args.onnx:
        for th in args.threads:
            p = OnnxPair.open(folder, threads=th)
            spec = view_spec(model_config_from_dict(p.manifest["model_config"]))
            t0 = time.perf_counter()
            t = view_tables(spec, it["vehicle_from_camera"], it["intrinsics"])
            tables_ms = (time.perf_counter() - t0) * 1e3
            trunk, head = [], []
            for i in range(3 + args.frames):
                a = time.perf_counter()
                f = p.features(it["images"])
                b = time.perf_counter()
                p.delta(p.head_feeds(f, t, it["map"], it["element_mask"], it["vector_mask"]))
                c = time.perf_counter()
                if i >= 3:
                    trunk.append(b - a)
                    head.append(c - b)
            tr, hd = np.array(trunk) * 1e3, np.array(head) * 1e3
            print(f"{folder}: threads={th} trunk x{p.n_cams} {np.median(tr):.1f} ms, head {np.median(hd):.1f} ms, "
                  f"frame {np.median(tr + hd):.1f} ms (warp tables {tables_ms:.1f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
