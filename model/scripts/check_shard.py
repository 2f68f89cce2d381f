#!/usr/bin/env python3
"""Check a bevloc dataset folder: shapes, dtypes, values and pose consistency.

Usage: python model/scripts/check_shard.py DATASET_DIR [--max-shards N]

Reads ``index.json`` and every listed shard with ``safetensors.numpy.load_file`` and checks
each tensor against the format in ``model/README.md`` ("Shard format"). Prints a summary;
exits 1 on the first failing check (with the shard and tensor named), 2 on a usage error.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from safetensors.numpy import load_file

MAP_ELEMENTS = 32
MAP_VECTORS = 128
MAP_ATTRS = 8
# Attributes of a map vector (bevloc_map::encode): x/y of start and end normalised to [-1, 1]
# by the BEV half-size, then shape and class codes in [0, 1], then two real-end flags in {0, 1}.
COORD_CHANNELS = (0, 1, 2, 3)
CODE_CHANNELS = (4, 5)
FLAG_CHANNELS = (6, 7)
# Pose consistency: target is f32, so composing it with f64 poses is good to about 1e-6 m.
POSE_TOL_M = 1e-4
YAW_TOL_RAD = 1e-5


class CheckError(Exception):
    """A dataset check that failed; the message names the shard and tensor."""


def wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles wrapped to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def compose(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """SE(2) composition a * b of (..., 3) arrays of (x, y, yaw)."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap(a[..., 2] + b[..., 2])], axis=-1)


def expect(cond: bool, where: str, what: str) -> None:
    if not cond:
        raise CheckError(f"{where}: {what}")


def target_bounds(perturbation: dict[str, float]) -> tuple[float, float, float]:
    """Bounds of |x|, |y|, |yaw| of init_from_true = delta_init^-1 (see model/README.md)."""
    lon, lat, yaw = perturbation["longitudinal_m"], perturbation["lateral_m"], perturbation["yaw_rad"]
    s, c = math.sin(min(yaw, math.pi / 2)), math.cos(min(yaw, math.pi / 2))
    return lon * c + lat * s, lat * c + lon * s, yaw


def check_shard(path: Path, entry: dict[str, Any], index: dict[str, Any]) -> dict[str, float]:
    """Checks one shard; returns counts for the summary."""
    name = path.name
    meta = index["meta"]
    lay = meta["layout"]
    n, c, k = entry["samples"], lay["n_cams"], lay["perturbations"]
    h, w, hb, wb = lay["image_h"], lay["image_w"], lay["bev_h"], lay["bev_w"]

    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    expect(digest == entry["sha256"], name, f"sha256 {digest} differs from the index")
    t = load_file(str(path))

    spec: dict[str, tuple[Any, tuple[int, ...]]] = {
        "images": (np.uint8, (n, c, h, w, 3)),
        "map": (np.float32, (n, k, MAP_ELEMENTS, MAP_VECTORS, MAP_ATTRS)),
        "element_mask": (np.float32, (n, k, MAP_ELEMENTS)),
        "vector_mask": (np.float32, (n, k, MAP_ELEMENTS, MAP_VECTORS)),
        "target": (np.float32, (n, k, 3)),
        "init_pose": (np.float64, (n, k, 3)),
        "true_pose": (np.float64, (n, 3)),
        "has_cue": (np.uint8, (n, k)),
        "bev_truth": (np.uint8, (n, hb, wb)),
        "vehicle_from_camera": (np.float64, (n, c, 7)),
        "intrinsics": (np.float64, (n, c, 4)),
        "sample_index": (np.int64, (n,)),
        "lanelet_id": (np.int64, (n,)),
    }
    for key, (dtype, shape) in spec.items():
        expect(key in t, name, f"tensor {key} missing")
        expect(t[key].dtype == dtype, f"{name}:{key}", f"dtype {t[key].dtype}, expected {np.dtype(dtype)}")
        expect(t[key].shape == shape, f"{name}:{key}", f"shape {t[key].shape}, expected {shape}")
    extra = set(t) - set(spec)
    expect(not extra, name, f"unexpected tensors {sorted(extra)}")

    first = entry["first_sample"]
    expect(bool(np.all(t["sample_index"] == np.arange(first, first + n))), f"{name}:sample_index", "not consecutive")
    for key in ("map", "target", "init_pose", "true_pose", "vehicle_from_camera", "intrinsics"):
        expect(bool(np.all(np.isfinite(t[key]))), f"{name}:{key}", "non-finite values")

    em, vm = t["element_mask"], t["vector_mask"]
    for key, m in (("element_mask", em), ("vector_mask", vm)):
        expect(bool(np.all((m == 0) | (m == 1))), f"{name}:{key}", "values outside {0, 1}")
    expect(bool(np.all(vm <= em[..., None])), f"{name}:vector_mask", "points set in an element that is not")
    coords = t["map"][..., list(COORD_CHANNELS)]
    inside = np.abs(coords[vm == 1]) <= 1.0 + 1e-6
    expect(bool(np.all(inside)), f"{name}:map", "coordinates outside [-1, 1] where vector_mask is set")
    expect(bool(np.all(t["map"][vm == 0] == 0)), f"{name}:map", "non-zero values where vector_mask is 0")
    written = t["map"][vm == 1]
    codes = written[:, list(CODE_CHANNELS)]
    expect(bool(np.all((codes >= 0) & (codes <= 1))), f"{name}:map", "shape/class codes outside [0, 1]")
    flags = written[:, list(FLAG_CHANNELS)]
    expect(bool(np.all((flags == 0) | (flags == 1))), f"{name}:map", "real-end flags outside {0, 1}")

    bounds = np.array(target_bounds(meta["perturbation"]))
    tgt = t["target"].astype(np.float64)
    expect(bool(np.all(np.abs(tgt) <= bounds + 1e-6)), f"{name}:target", f"outside the bounds {bounds}")

    true_pose = np.broadcast_to(t["true_pose"][:, None, :], (n, k, 3))
    back = compose(t["init_pose"], tgt)
    err_xy = np.abs(back[..., :2] - true_pose[..., :2]).max(initial=0.0)
    err_yaw = np.abs(wrap(back[..., 2] - true_pose[..., 2])).max(initial=0.0)
    expect(err_xy <= POSE_TOL_M and err_yaw <= YAW_TOL_RAD, f"{name}:target",
           f"init_pose * target differs from true_pose by {err_xy:.2e} m / {err_yaw:.2e} rad")

    img = t["images"].reshape(n, c, -1)
    expect(bool(np.all(img.max(axis=2) > img.min(axis=2))), f"{name}:images", "a camera image is constant")
    hc = t["has_cue"]
    expect(bool(np.all(hc <= 1)), f"{name}:has_cue", "values outside {0, 1}")
    n_classes = len(meta["bev_truth_classes"])
    if n_classes:
        expect(int(t["bev_truth"].max(initial=0)) < n_classes, f"{name}:bev_truth", "class value out of range")
    q = t["vehicle_from_camera"][..., 3:]
    expect(bool(np.all(np.abs(np.linalg.norm(q, axis=-1) - 1) < 1e-9)), f"{name}:vehicle_from_camera",
           "quaternion not unit")
    expect(bool(np.all(t["intrinsics"][..., :2] > 0)), f"{name}:intrinsics", "focal length not positive")

    return {
        "samples": n,
        "cue_pairs": int(hc.sum()),
        "elements": float(em.sum()),
        "err_xy": float(err_xy),
        "err_yaw": float(err_yaw),
        "max_abs_target": tuple(np.abs(tgt).reshape(-1, 3).max(axis=0)),
    }


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path, help="folder with index.json and shards")
    ap.add_argument("--max-shards", type=int, default=None, help="check only the first N shards")
    args = ap.parse_args(argv)
    index_path = args.dataset / "index.json"
    try:
        index = json.loads(index_path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        print(f"error: {index_path}: {e}", file=sys.stderr)
        return 2
    try:
        expect(index.get("format") == "bevloc-dataset", str(index_path), "not a bevloc dataset index")
        expect(index.get("format_version") == 1 and index.get("shard_format_version") == 1, str(index_path),
               "unsupported format version")
        shards = index["shards"]
        expect(sum(s["samples"] for s in shards) == index["count"], str(index_path), "shard counts do not add up")
        k = index["meta"]["layout"]["perturbations"]
        expect(index["pairs"] == index["count"] * k, str(index_path), "pairs != count * K")
        todo = shards if args.max_shards is None else shards[: args.max_shards]
        total: dict[str, Any] = {"samples": 0, "cue_pairs": 0, "elements": 0.0, "err_xy": 0.0, "err_yaw": 0.0}
        max_t = np.zeros(3)
        for entry in todo:
            r = check_shard(args.dataset / entry["file"], entry, index)
            for key in ("samples", "cue_pairs", "elements"):
                total[key] += r[key]
            total["err_xy"] = max(total["err_xy"], r["err_xy"])
            total["err_yaw"] = max(total["err_yaw"], r["err_yaw"])
            max_t = np.maximum(max_t, r["max_abs_target"])
        pairs = total["samples"] * k
        fraction = total["cue_pairs"] / pairs if pairs else 0.0
        if len(todo) == len(shards):
            expect(total["cue_pairs"] == index["cue_pairs"], str(index_path),
                   f"has_cue sums to {total['cue_pairs']}, index says {index['cue_pairs']}")
            expect(abs(fraction - index["cue_fraction"]) < 1e-9, str(index_path), "cue_fraction mismatch")
    except CheckError as e:
        print(f"FAIL {e}", file=sys.stderr)
        return 1
    except (KeyError, TypeError, ValueError, OSError) as e:
        print(f"FAIL {args.dataset}: malformed dataset ({type(e).__name__}: {e})", file=sys.stderr)
        return 1
    meta = index["meta"]
    print(f"ok {args.dataset}: {len(todo)}/{len(shards)} shards, {total['samples']} samples x K={k}, "
          f"map {meta['map']['name']}, rig {meta['rig']['name']}, split {meta['split']}, seed {meta['seed']}")
    print(f"   longitudinal cue in range: {fraction:.3f} of pairs (index: {index['cue_fraction']:.3f}); "
          f"mean elements per pair {total['elements'] / max(pairs, 1):.1f}")
    print(f"   max |target| x {max_t[0]:.3f} m, y {max_t[1]:.3f} m, yaw {math.degrees(max_t[2]):.3f} deg; "
          f"pose composition error {total['err_xy']:.1e} m, {total['err_yaw']:.1e} rad")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
