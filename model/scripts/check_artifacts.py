"""Check the committed model artifacts with onnxruntime and onnx alone (no torch): CI runs this.

    python3 model/scripts/check_artifacts.py [model/artifacts]

For every variant folder (one holding ``manifest.json``) under the given root:
1. every file the manifest lists exists and has the recorded sha256 and size;
2. the graphs' input and output names, shapes and dtypes, as onnxruntime reads them, are the
   manifest's;
3. the golden vectors replay: the trunk on each golden camera image gives the golden features,
   the view graph on them, fused with the warp tables, the golden BEV grid, and the head on the golden BEV grid and map the golden delta, within the
   variant's tolerance (f32: 1e-4 on delta, as the export's parity gate; int8: 1e-3, since
   onnxruntime's int8 kernels may round differently on another CPU's instruction set). On an
   x86-64 CPU without VNNI the int8 replay is printed but not gated: there onnxruntime runs its
   u8s8 products with VPMADDUBSW, whose int16 sums saturate (onnxruntime's quantization docs,
   "reduce_range"), and the trunk's features move by up to 2. The runtime's own int8 golden
   parity (tract, ``cargo test -p bevloc-infer --test golden``) holds on every CPU;
4. the head cut at the manifest's ``head_split`` (map branch, BEV branch, decoder: the three
   graphs the runtime runs, the first two on two cores) gives the whole head's delta on each
   golden sample, within 1e-5;
5. every metric the manifest records names the command that measured it.
Exit status 0 when all pass, 1 with one line per failure otherwise.
"""

from __future__ import annotations

import json
import platform
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from safetensors.numpy import load_file

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # onnx_runner, digest: numpy + onnxruntime only
from bevloc_model.digest import sha256  # noqa: E402
from bevloc_model.onnx_runner import (HEAD_BEV_INPUT, HEAD_OUTPUT, TRUNK_INPUT, TRUNK_OUTPUT,  # noqa: E402
                                      OnnxPair, fuse_views, session)

DELTA_TOL = {"f32": 1e-4}
DELTA_TOL_INT8 = 1e-3
FEATURE_TOL = {"f32": 1e-4}
FEATURE_TOL_INT8 = 1e-2

_ORT_DTYPES = {"tensor(float)": "float32", "tensor(int64)": "int64", "tensor(uint8)": "uint8",
               "tensor(double)": "float64", "tensor(int32)": "int32"}


def check_files(folder: Path, man: dict[str, Any]) -> list[str]:
    errs = []
    listed = [(role, f["file"], f["sha256"], f.get("bytes")) for role, f in man["files"].items()]
    if man.get("golden"):
        listed.append(("golden", man["golden"]["file"], man["golden"]["sha256"], None))
    for role, name, digest, size in listed:
        p = folder / name
        if not p.is_file():
            errs.append(f"{p}: missing ({role} in manifest.json)")
            continue
        if size is not None and p.stat().st_size != size:
            errs.append(f"{p}: {p.stat().st_size} bytes, manifest.json says {size}")
        if sha256(p) != digest:
            errs.append(f"{p}: sha256 differs from manifest.json files.{role}.sha256")
    return errs


def check_io(folder: Path, man: dict[str, Any], pair: OnnxPair) -> list[str]:
    errs = []
    for role, sess in (("trunk", pair.trunk), ("view", pair.view), ("head", pair.head)):
        spec = man["files"][role]
        for kind, got in (("inputs", sess.get_inputs()), ("outputs", sess.get_outputs())):
            want = [(v["name"], list(v["shape"]), v["dtype"]) for v in spec[kind]]
            have = [(v.name, list(v.shape), _ORT_DTYPES.get(v.type, v.type)) for v in got]
            if want != have:
                errs.append(f"{folder / spec['file']}: {kind} {have} differ from manifest.json {want}")
    return errs


def check_golden(folder: Path, man: dict[str, Any], pair: OnnxPair) -> tuple[list[str], str]:
    variant = man["variant"]
    g = load_file(str(folder / man["golden"]["file"]))
    n = g["images"].shape[0]
    dtol = DELTA_TOL.get(variant, DELTA_TOL_INT8)
    ftol = FEATURE_TOL.get(variant, FEATURE_TOL_INT8)
    errs = []
    worst_f, worst_d = 0.0, 0.0
    for s in range(n):
        feats = []
        for c in range(pair.n_cams):
            f = pair.trunk.run([TRUNK_OUTPUT], {TRUNK_INPUT: pair.trunk_input(g["images"][s, c])})[0]
            d = float(np.abs(f[0] - g["features"][s, c]).max())
            worst_f = max(worst_f, d)
            if d > ftol:
                errs.append(f"{folder}: golden sample {s} camera {c}: features differ by {d:.3g} > {ftol}")
            feats.append(g["features"][s, c][None])  # the head is checked on the golden features
        # The view graph on the golden features, fused with the golden tables.
        tables = SimpleNamespace(index=g["warp_index"][s], weight=g["warp_weight"][s], coverage=g["coverage"][s])
        bev = fuse_views(pair.topviews(feats), tables, g["bev"][s].shape[1:])
        d = float(np.abs(bev[0] - g["bev"][s]).max())
        worst_f = max(worst_f, d)
        if d > ftol:
            errs.append(f"{folder}: golden sample {s}: the fused BEV differs by {d:.3g} > {ftol}")
        feeds = {HEAD_BEV_INPUT: g["bev"][s][None], "map": g["map"][s][None],
                 "element_mask": g["element_mask"][s][None], "vector_mask": g["vector_mask"][s][None]}
        delta = pair.head.run([HEAD_OUTPUT], feeds)[0][0]
        d = float(np.abs(delta - g["delta"][s]).max())
        worst_d = max(worst_d, d)
        if d > dtol:
            errs.append(f"{folder}: golden sample {s}: delta {delta.tolist()} differs from golden "
                        f"{g['delta'][s].tolist()} by {d:.3g} > {dtol}")
        # A matching head's sigma output (the record's covariance): golden and positive.
        if pair.has_sigma():
            sg = pair.sigma(feeds)
            if "sigma" not in g:
                errs.append(f"{folder}: the head has a sigma output but golden.safetensors has no 'sigma'")
            elif not (np.all(np.isfinite(sg)) and np.all(sg > 0)) or float(np.abs(sg - g["sigma"][s]).max()) > dtol:
                errs.append(f"{folder}: golden sample {s}: sigma {sg.tolist()} is not positive or differs from golden "
                            f"{g['sigma'][s].tolist()} by more than {dtol}")
    return errs, f"{n} golden samples, max |features diff| {worst_f:.2g}, max |delta diff| {worst_d:.2g}"


SPLIT_TOL = 1e-5


def check_split(folder: Path, man: dict[str, Any], pair: OnnxPair) -> tuple[list[str], str]:
    """The head's three parts, cut where ``head_split`` says, against the whole head."""
    import onnx
    import onnx.shape_inference
    import onnx.utils

    split = man.get("head_split")
    head_path = folder / man["files"]["head"]["file"]
    keys = ("bev_outputs", "map_outputs", "decoder_inputs")
    if not isinstance(split, dict) or not all(isinstance(split.get(k), list) and split[k] for k in keys):
        return [f"{folder}/manifest.json: head_split must list {', '.join(keys)}"], ""
    map_inputs = ["map", "element_mask", "vector_mask"]
    parts = {"map": (map_inputs, split["map_outputs"]),
             "bev": ([HEAD_BEV_INPUT], split["bev_outputs"]),
             "decoder": (split["decoder_inputs"], [HEAD_OUTPUT])}
    extractor = onnx.utils.Extractor(onnx.shape_inference.infer_shapes(onnx.load(str(head_path))))
    sessions = {}
    for name, (ins, outs) in parts.items():
        try:
            sessions[name] = session(extractor.extract_model(ins, outs).SerializeToString())
        except Exception as e:  # onnx names the missing tensor; say which manifest field led there
            return [f"{head_path}: cannot cut the {name} part at manifest.json head_split {ins} -> {outs}: {e}"], ""
    g = load_file(str(folder / man["golden"]["file"]))
    errs, worst = [], 0.0
    for s in range(g["bev"].shape[0]):
        maps = {"map": g["map"][s][None], "element_mask": g["element_mask"][s][None],
                "vector_mask": g["vector_mask"][s][None]}
        whole = pair.head.run([HEAD_OUTPUT], {HEAD_BEV_INPUT: g["bev"][s][None], **maps})[0][0]
        values = dict(zip(split["map_outputs"], sessions["map"].run(split["map_outputs"], maps)))
        values.update(zip(split["bev_outputs"],
                          sessions["bev"].run(split["bev_outputs"], {HEAD_BEV_INPUT: g["bev"][s][None]})))
        values.update(maps)
        delta = sessions["decoder"].run([HEAD_OUTPUT], {k: values[k] for k in split["decoder_inputs"]})[0][0]
        d = float(np.abs(delta - whole).max())
        worst = max(worst, d)
        if d > SPLIT_TOL:
            errs.append(f"{head_path}: golden sample {s}: the head cut at head_split gives {delta.tolist()}, "
                        f"the whole head {whole.tolist()} ({d:.3g} > {SPLIT_TOL})")
    return errs, f"head split max |delta diff| {worst:.2g}"


def check_metrics(folder: Path, man: dict[str, Any]) -> list[str]:
    errs = []
    for name, rec in (man.get("metrics") or {}).items():
        if not rec.get("command"):
            errs.append(f"{folder}/manifest.json: metrics.{name} has no command")
    return errs


def int8_replay_exact() -> tuple[bool, str]:
    """Whether onnxruntime's int8 products are exact here, and why not if they are not.

    x86-64 without a VNNI dot product (avx512_vnni, avx_vnni, amx_int8) takes onnxruntime's
    VPMADDUBSW u8s8 path, which saturates int16 partial sums; other CPUs (aarch64, VNNI) do not.
    """
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return True, ""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return True, ""
    flags = set()
    for line in text.splitlines():
        if line.startswith("flags"):
            flags.update(line.split(":", 1)[1].split())
            break
    if flags & {"avx512_vnni", "avx_vnni", "amx_int8"}:
        return True, ""
    return False, "this x86-64 CPU has no VNNI: onnxruntime's u8s8 path saturates, int8 replay not gated"


def main(argv: list[str]) -> int:
    root = Path(argv[0]) if argv else Path(__file__).resolve().parent.parent / "artifacts"
    folders = sorted(p.parent for p in root.rglob("manifest.json"))
    if not folders:
        print(f"error: no manifest.json under {root}", file=sys.stderr)
        return 1
    failures: list[str] = []
    for folder in folders:
        man = json.loads((folder / "manifest.json").read_text())
        errs = check_files(folder, man)
        if errs:
            failures += errs
            continue
        pair = OnnxPair.open(folder, threads=2)
        errs = check_io(folder, man, pair) + check_metrics(folder, man)
        summary = "no golden vectors"
        if man.get("golden"):
            gerrs, summary = check_golden(folder, man, pair)
            serrs, split_summary = check_split(folder, man, pair)
            exact, why = int8_replay_exact()
            if man.get("variant", "f32") != "f32" and not exact:
                summary += f" ({why})"
                for e in gerrs:
                    print(f"note: {e}", file=sys.stderr)
                gerrs = []
            errs += gerrs + serrs
            summary += ", " + split_summary
        failures += errs
        print(f"{'ok' if not errs else 'FAIL'}: {folder}: hashes, io, {summary}")
    for f in failures:
        print(f"error: {f}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
