#!/usr/bin/env python3
"""tract (bevloc's step) against onnxruntime on the same model, in the same run.

    taskset -c 0,1 python3 benches/ort_ratio.py [--variant f32|int8-qop] [--runs 50] [--no-cargo]
        [--json FILE]

1. Runs the criterion bench of the whole step (``cargo bench -p bevloc-benches --bench step
   -- step/``) unless --no-cargo, and reads its medians from target/criterion.
2. Times onnxruntime (PyPI, CPU provider, 2 intra-op threads) on the same bundle: six trunk
   calls, the view graph, the view fusion and the head graph on the bundle's golden inputs,
   median over --runs. bevloc fuses the views in Rust; for onnxruntime the fusion is built
   here as the ONNX graph the model's exported form used to be (a Gather, Mul and Add per
   camera and tap, one Div), so that onnxruntime runs all of the network in its own kernels.
3. Prints both and the ratio onnxruntime / bevloc (above 1: bevloc is faster), and with
   --json writes them with the command and the CPU they were taken on (docs/figures.md reads
   that file: python3 docs/make_figures.py).

The comparison is conservative for bevloc: its step also decodes, crops and resizes six
1600x900 frames and queries and encodes the map; onnxruntime gets the 320x128 inputs ready.
Needs numpy, safetensors, onnx and onnxruntime.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
from safetensors.numpy import load_file

ROOT = Path(__file__).resolve().parent.parent


def fusion_graph(g: dict[str, np.ndarray], rows_in: int, ch: int) -> bytes:
    """The view fusion as ONNX, with the golden sample's tables as initializers:
    topviews [1, R, C] -> bev [1, C, rows, cols]."""
    from onnx import TensorProto, helper, numpy_helper

    index, weight, coverage = g["warp_index"][0], g["warp_weight"][0], g["coverage"][0]
    bev_shape = list(g["bev"].shape)
    n = coverage.shape[0]
    inits = [numpy_helper.from_array(np.array([rows_in, ch], np.int64), "src_shape"),
             numpy_helper.from_array(np.array(bev_shape, np.int64), "bev_shape"),
             numpy_helper.from_array(coverage.reshape(n, 1).astype(np.float32), "coverage")]
    nodes = [helper.make_node("Reshape", ["topviews", "src_shape"], ["src"])]
    acc = None
    for cam in range(index.shape[0]):
        for k in range(index.shape[1]):
            tag = f"{cam}_{k}"
            inits.append(numpy_helper.from_array(index[cam, k].astype(np.int64), f"i{tag}"))
            inits.append(numpy_helper.from_array(weight[cam, k].reshape(n, 1).astype(np.float32), f"w{tag}"))
            nodes.append(helper.make_node("Gather", ["src", f"i{tag}"], [f"g{tag}"], axis=0))
            nodes.append(helper.make_node("Mul", [f"g{tag}", f"w{tag}"], [f"m{tag}"]))
            if acc is None:
                acc = f"m{tag}"
            else:
                nodes.append(helper.make_node("Add", [acc, f"m{tag}"], [f"a{tag}"]))
                acc = f"a{tag}"
    nodes.append(helper.make_node("Div", [acc, "coverage"], ["mean"]))
    nodes.append(helper.make_node("Transpose", ["mean"], ["mean_t"], perm=[1, 0]))
    nodes.append(helper.make_node("Reshape", ["mean_t", "bev_shape"], ["bev"]))
    graph = helper.make_graph(nodes, "view_fusion",
                              [helper.make_tensor_value_info("topviews", TensorProto.FLOAT, [1, rows_in, ch])],
                              [helper.make_tensor_value_info("bev", TensorProto.FLOAT, bev_shape)], inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]).SerializeToString()


def check_bundle(bundle: Path) -> None:
    """Every file the manifest lists (the graphs and the golden sample) has its recorded
    sha256, as the runtime checks before it loads a bundle: a timing on a damaged or swapped
    file is refused, naming it."""
    man = json.loads((bundle / "manifest.json").read_text())
    listed = [(f"files.{role}", f["file"], f["sha256"]) for role, f in man["files"].items()]
    if man.get("golden"):
        listed.append(("golden", man["golden"]["file"], man["golden"]["sha256"]))
    for field, name, digest in listed:
        path = bundle / name
        if hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            raise SystemExit(f"{path}: sha256 differs from manifest.json {field}.sha256")


def ort_median_ms(bundle: Path, runs: int, threads: int) -> float:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    # No spin-waiting: with four sessions in turn, each pool's threads spin after their run and
    # steal the two cores from the next session (measured: 94.4 ms per frame spinning, 33.0 ms
    # not). This is onnxruntime's faster setting here, so the ratio is not flattered.
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")

    def sess(model: str | bytes) -> ort.InferenceSession:
        return ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])

    check_bundle(bundle)
    trunk, view, head = (sess(str(bundle / f"{n}.onnx")) for n in ("trunk", "view", "head"))
    g = load_file(str(bundle / "golden.safetensors"))
    feats = {f"feat_{c}": g["features"][0, c][None] for c in range(g["features"].shape[1])}
    topviews = view.run(["topviews"], feats)[0]
    fusion = sess(fusion_graph(g, topviews.shape[1], topviews.shape[2]))
    got = fusion.run(["bev"], {"topviews": topviews})[0]
    if not np.allclose(got, g["bev"], atol=1e-5):
        raise SystemExit(f"the ONNX view fusion differs from the golden BEV by {np.abs(got - g['bev']).max():.3g}")
    images = g["images"][0]
    feeds = {k: g[k] for k in ("map", "element_mask", "vector_mask")}

    def once() -> None:
        feats = {f"feat_{c}": trunk.run(["features"], {"image": images[c][None]})[0] for c in range(images.shape[0])}
        topviews = view.run(["topviews"], feats)[0]
        feeds["bev"] = fusion.run(["bev"], {"topviews": topviews})[0]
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


def cpu_summary() -> str:
    """The CPU model, core count and SIMD flags, as board/src/machine.rs prints them."""
    named = ["avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "asimd", "asimddp", "sve", "sve2"]
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "unknown CPU (no /proc/cpuinfo)"
    fields: dict[str, str] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    model = fields.get("model name") or fields.get("Model name") or fields.get("CPU part") or "unknown CPU"
    flags = (fields.get("flags") or fields.get("Features") or "").split()
    present = [f for f in named if f in flags] or ["none named"]
    cores = len(os.sched_getaffinity(0))
    return f"{model}, {cores} cores, flags {' '.join(present)}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="f32", choices=["f32", "int8-qop"])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--no-cargo", action="store_true", help="reuse the last criterion results")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures, command and CPU here")
    args = ap.parse_args()
    if not args.no_cargo:
        subprocess.run(["cargo", "bench", "-p", "bevloc-benches", "--bench", "step", "--", "step/"],
                       cwd=ROOT, check=True)
    bundle = ROOT / "model" / "artifacts" / "edge" / args.variant
    print(f"| {args.variant} | median (ms) |\n|---|---|")
    ort_ms = ort_median_ms(bundle, args.runs, 2)
    print(f"| onnxruntime {ort.__version__}, 2 threads, model only | {ort_ms:.1f} |")
    step_ms: dict[int, float] = {}
    for t in (1, 2):
        ms = criterion_median_ms(args.variant, t)
        if ms is None:
            print(f"no criterion result for step/{args.variant}/{t}t: run without --no-cargo", file=sys.stderr)
            return 1
        print(f"| bevloc step, {t} thread(s), frames to pose | {ms:.1f} |")
        step_ms[t] = ms
    ms1, ms2 = step_ms[1], step_ms[2]
    print(f"\nratio onnxruntime / bevloc (2 threads): {ort_ms / ms2:.2f}x (above 1: bevloc is faster)")
    if args.json is not None:
        record = {"command": "python3 benches/ort_ratio.py " + " ".join(sys.argv[1:]), "cpu": cpu_summary(),
                  "date": time.strftime("%Y-%m-%d"), "variant": args.variant,
                  "onnxruntime": ort.__version__, "onnxruntime_2t_ms": ort_ms,
                  "bevloc_step_ms": {"1": ms1, "2": ms2}, "ratio_2t": ort_ms / ms2}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(record, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
