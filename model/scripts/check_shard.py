#!/usr/bin/env python3
"""Check a bevloc-host dataset folder (format 2): shapes, dtypes, offsets, images, margin maps,
pose consistency and, where K >= 1 reference perturbations are stored, the end-to-end golden:
the Python re-frame + encoder (``bevloc_model.map_encode.reframe_and_encode``) on the stored
margin map must give the map tensors the Rust encoder stored.

Usage: python model/scripts/check_shard.py DATASET_DIR [--max-shards N] [--no-golden]

Reads ``index.json`` and every listed shard with ``safetensors.numpy.load_file`` and checks
each tensor against the format in ``docs/formats/shard.md``. Prints a summary;
exits 1 on the first failing check (with the shard and tensor named), 2 on a usage error.
Needs numpy, safetensors and Pillow (``model/requirements-ci.txt``), not torch.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from safetensors.numpy import load_file

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bevloc_model.shard_reader import (  # noqa: E402
    INDEX_FORMAT_VERSION,
    SHARD_FORMAT_VERSION,
    DatasetError,
    Layout,
    TensorRow,
    check_offsets,
    decode_image,
    expected_tensors,
    image_tensor_name,
    parse_tensor_table,
)

# Attributes of a map vector (bevloc_map::encode): x/y of start and end normalised to [-1, 1]
# by the BEV half-size, then shape and class codes in [0, 1], then two real-end flags in {0, 1}.
COORD_CHANNELS = (0, 1, 2, 3)
CODE_CHANNELS = (4, 5)
FLAG_CHANNELS = (6, 7)
# Pose consistency: target is f32, so composing it with f64 poses is good to about 1e-6 m.
POSE_TOL_M = 1e-4
YAW_TOL_RAD = 1e-5
# The golden: normalised coordinates of the Python encoder against the Rust one.
GOLDEN_COORD_TOL = 1e-5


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


def inverse(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """SE(2) inverse of (..., 3) arrays of (x, y, yaw)."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([-(c * a[..., 0] + s * a[..., 1]), s * a[..., 0] - c * a[..., 1], -a[..., 2]], axis=-1)


def expect(cond: bool, where: str, what: str) -> None:
    if not cond:
        raise CheckError(f"{where}: {what}")


def target_bounds(perturbation: dict[str, float]) -> tuple[float, float, float]:
    """Bounds of |x|, |y|, |yaw| of init_from_true = delta_init^-1 (see model/README.md)."""
    lon, lat, yaw = perturbation["longitudinal_m"], perturbation["lateral_m"], perturbation["yaw_rad"]
    s, c = math.sin(min(yaw, math.pi / 2)), math.cos(min(yaw, math.pi / 2))
    return lon * c + lat * s, lat * c + lon * s, yaw


def check_margin_map(name: str, i: int, el: NDArray[np.int64], runs: NDArray[np.int64], pts: NDArray[np.float32],
                     margin: dict[str, float]) -> None:
    """One sample's ragged margin map: codes, index ranges, points in the margin box."""
    where = f"{name}: sample row {i}"
    if len(el):
        expect(bool(np.all((el[:, 1] >= 0) & (el[:, 1] <= 4))), f"{where} lm_elements", "class code outside 0..4")
        expect(bool(np.all((el[:, 2] >= 0) & (el[:, 2] <= 2))), f"{where} lm_elements", "shape code outside 0..2")
        expect(bool(np.all((el[:, 3] >= 0) & (el[:, 3] <= 2))), f"{where} lm_elements", "dash code outside 0..2")
        expect(bool(np.all((el[:, 4] >= 0) & (el[:, 5] >= 1) & (el[:, 4] + el[:, 5] <= len(runs)))),
               f"{where} lm_elements", f"first_run/run_count outside the sample's {len(runs)} runs")
    if len(runs):
        expect(bool(np.all((runs[:, 0] >= 0) & (runs[:, 1] >= 1) & (runs[:, 0] + runs[:, 1] <= len(pts)))),
               f"{where} lm_runs", f"first_point/point_count outside the sample's {len(pts)} points")
        expect(bool(np.all(np.isin(runs[:, 2:], (0, 1)))), f"{where} lm_runs", "real-end flags outside {0, 1}")
    expect(bool(np.all(np.isfinite(pts))), f"{where} lm_points", "non-finite points")
    # Points and lines are clipped to the margin box (up to the cast to f32); polygons whole.
    tol = 1e-3
    for e in el[el[:, 2] != 2] if len(el) else el:
        for r in runs[e[4] : e[4] + e[5]]:
            p = pts[r[0] : r[0] + r[1]].astype(np.float64)
            inside = ((p[:, 0] >= margin["x_min_m"] - tol) & (p[:, 0] <= margin["x_max_m"] + tol)
                      & (p[:, 1] >= margin["y_min_m"] - tol) & (p[:, 1] <= margin["y_max_m"] + tol))
            expect(bool(np.all(inside)), f"{where} lm_points", f"element {e[0]}: points outside the margin box")


def golden(name: str, t: dict[str, NDArray[Any]], i: int, k: int, margin_map: tuple[Any, Any, Any],
           encoder: Any) -> float:
    """Re-encodes stored perturbation (i, k) from the margin map in Python; returns the max
    coordinate difference, raises on any other difference."""
    init_from_true = compose(inverse(t["init_pose"][i, k]), t["true_pose"][i])
    enc = encoder(*margin_map, tuple(float(v) for v in init_from_true))
    where = f"{name}: sample row {i}, perturbation {k}"
    em, vm, mp = t["element_mask"][i, k], t["vector_mask"][i, k], t["map"][i, k]
    expect(bool(np.array_equal(np.asarray(enc.element_mask, np.float32), em)), f"{where} element_mask",
           f"Python {int(np.sum(enc.element_mask))} elements, Rust {int(em.sum())}")
    expect(bool(np.array_equal(np.asarray(enc.vector_mask, np.float32), vm)), f"{where} vector_mask",
           f"Python {int(np.sum(enc.vector_mask))} vectors, Rust {int(vm.sum())}")
    py = np.asarray(enc.data, np.float32)
    other = [c for c in range(py.shape[-1]) if c not in COORD_CHANNELS]
    expect(bool(np.array_equal(py[..., other], mp[..., other])), f"{where} map", "shape/class codes or flags differ")
    diff = float(np.abs(py[..., list(COORD_CHANNELS)] - mp[..., list(COORD_CHANNELS)]).max(initial=0.0))
    expect(diff <= GOLDEN_COORD_TOL, f"{where} map", f"coordinates differ by {diff:.2e} > {GOLDEN_COORD_TOL}")
    expect(int(bool(enc.has_cue)) == int(t["has_cue"][i, k]), f"{where} has_cue",
           f"Python {bool(enc.has_cue)}, Rust {bool(t['has_cue'][i, k])}")
    return diff


def check_shard(path: Path, entry: dict[str, Any], index: dict[str, Any], tensor_table: dict[str, TensorRow],
                encoder: Any) -> dict[str, Any]:
    """Checks one shard; returns counts for the summary."""
    name = path.name
    meta = index["meta"]
    lay = meta["layout"]
    n, c, k = entry["samples"], lay["n_cams"], lay["perturbations"]
    h, w = lay["image_h"], lay["image_w"]

    data = path.read_bytes()
    expect(len(data) == entry["bytes"], name, f"{len(data)} bytes, the index says {entry['bytes']} (truncated?)")
    digest = hashlib.sha256(data).hexdigest()
    expect(digest == entry["sha256"], name, f"sha256 {digest} differs from the index")
    t = load_file(str(path))

    image_tensor = image_tensor_name(meta)
    spec = expected_tensors(n, tensor_table)
    for key, (dtype, shape) in spec.items():
        expect(key in t, name, f"tensor {key} missing")
        expect(t[key].dtype == dtype, f"{name}:{key}", f"dtype {t[key].dtype}, expected {np.dtype(dtype)}")
        ok = len(t[key].shape) == len(shape) and all(s is None or g == s for g, s in zip(t[key].shape, shape))
        expect(ok, f"{name}:{key}", f"shape {t[key].shape}, expected {tuple('*' if s is None else s for s in shape)}")
    extra = set(t) - set(spec)
    expect(not extra, name, f"unexpected tensors {sorted(extra)}")

    first = entry["first_sample"]
    expect(bool(np.all(t["sample_index"] == np.arange(first, first + n))), f"{name}:sample_index", "not consecutive")
    for key in ("true_pose", "vehicle_from_camera", "intrinsics", "lm_points") + (("map", "target", "init_pose") if k else ()):
        expect(bool(np.all(np.isfinite(t[key]))), f"{name}:{key}", "non-finite values")

    totals = (len(t["lm_elements"]), len(t["lm_runs"]), len(t["lm_points"]))
    try:
        check_offsets(name, t["image_offsets"], t["lm_offsets"], len(t[image_tensor]), totals)
    except DatasetError as e:
        raise CheckError(str(e)) from None

    # Images: each decodes to the layout's size.
    clock = time.perf_counter()
    blob = t[image_tensor]
    for i in range(n):
        for cam in range(c):
            o, ln = (int(v) for v in t["image_offsets"][i, cam])
            try:
                img = decode_image(blob[o : o + ln])
            except Exception as e:  # Pillow raises its own types for a bad stream
                raise CheckError(f"{name}:{image_tensor}: sample row {i} camera {cam} does not decode ({e})") from None
            expect(img.shape == (h, w, 3), f"{name}:{image_tensor}",
                   f"sample row {i} camera {cam} decodes to {img.shape}, expected {(h, w, 3)}")
            expect(int(img.max()) > int(img.min()), f"{name}:{image_tensor}", f"sample row {i} camera {cam} is constant")
    decode_s = time.perf_counter() - clock

    # Margin maps, sample by sample.
    lm = np.vstack([t["lm_offsets"], np.array(totals, np.int64)[None]])
    margins = []
    for i in range(n):
        (e0, r0, p0), (e1, r1, p1) = lm[i], lm[i + 1]
        mm = (t["lm_elements"][e0:e1], t["lm_runs"][r0:r1], t["lm_points"][p0:p1])
        check_margin_map(name, i, *mm, meta["margin_range"])
        margins.append(mm)

    expect(bool(np.all(t["has_cue_true"] <= 1)), f"{name}:has_cue_true", "values outside {0, 1}")
    n_classes = len(meta["bev_truth_classes"])
    if n_classes:
        expect(int(t["bev_truth"].max(initial=0)) < n_classes, f"{name}:bev_truth", "class value out of range")
    q = t["vehicle_from_camera"][..., 3:]
    expect(bool(np.all(np.abs(np.linalg.norm(q, axis=-1) - 1) < 1e-9)), f"{name}:vehicle_from_camera",
           "quaternion not unit")
    expect(bool(np.all(t["intrinsics"][..., :2] > 0)), f"{name}:intrinsics", "focal length not positive")

    out: dict[str, Any] = {"samples": n, "cue_pairs": 0, "cue_samples": int(t["has_cue_true"].sum()),
                           "elements": 0.0, "err_xy": 0.0, "err_yaw": 0.0, "max_abs_target": (0.0, 0.0, 0.0),
                           "golden_pairs": 0, "golden_diff": 0.0, "decode_s": decode_s,
                           "margin_elements": int(totals[0])}
    if k == 0:
        return out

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
    hc = t["has_cue"]
    expect(bool(np.all(hc <= 1)), f"{name}:has_cue", "values outside {0, 1}")

    gold = 0.0
    if encoder is not None:
        for i in range(n):
            for j in range(k):
                gold = max(gold, golden(name, t, i, j, margins[i], encoder))
    out.update({"cue_pairs": int(hc.sum()), "elements": float(em.sum()), "err_xy": float(err_xy),
                "err_yaw": float(err_yaw), "max_abs_target": tuple(np.abs(tgt).reshape(-1, 3).max(axis=0)),
                "golden_pairs": n * k if encoder is not None else 0, "golden_diff": gold})
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path, help="folder with index.json and shards")
    ap.add_argument("--max-shards", type=int, default=None, help="check only the first N shards")
    ap.add_argument("--no-golden", action="store_true", help="skip the Python re-encoding of stored perturbations")
    args = ap.parse_args(argv)
    index_path = args.dataset / "index.json"
    try:
        index = json.loads(index_path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        print(f"error: {index_path}: {e}", file=sys.stderr)
        return 2
    encoder = None
    if not args.no_golden:
        from bevloc_model.map_encode import reframe_and_encode

        encoder = reframe_and_encode
    try:
        expect(index.get("format") == "bevloc-dataset", str(index_path), "not a bevloc-host dataset index")
        expect(index.get("format_version") == INDEX_FORMAT_VERSION
               and index.get("shard_format_version") == SHARD_FORMAT_VERSION, str(index_path),
               f"unsupported format version {index.get('format_version')}/{index.get('shard_format_version')}, "
               f"expected {INDEX_FORMAT_VERSION}/{SHARD_FORMAT_VERSION}")
        try:
            tensor_table = parse_tensor_table(index_path, index.get("tensors"), Layout(**index["meta"]["layout"]))
        except DatasetError as e:
            raise CheckError(str(e)) from None
        shards = index["shards"]
        expect(sum(s["samples"] for s in shards) == index["count"], str(index_path), "shard counts do not add up")
        k = index["meta"]["layout"]["perturbations"]
        expect(index["pairs"] == index["count"] * k, str(index_path), "pairs != count * K")
        todo = shards if args.max_shards is None else shards[: args.max_shards]
        total: dict[str, Any] = {key: 0 for key in ("samples", "cue_pairs", "cue_samples", "golden_pairs",
                                                     "margin_elements")}
        total.update({"elements": 0.0, "err_xy": 0.0, "err_yaw": 0.0, "golden_diff": 0.0, "decode_s": 0.0})
        max_t = np.zeros(3)
        for entry in todo:
            path = args.dataset / entry["file"]
            expect(path.is_file(), str(path), "shard file missing (index.json lists it)")
            r = check_shard(path, entry, index, tensor_table, encoder)
            for key in ("samples", "cue_pairs", "cue_samples", "elements", "golden_pairs", "decode_s",
                        "margin_elements"):
                total[key] += r[key]
            for key in ("err_xy", "err_yaw", "golden_diff"):
                total[key] = max(total[key], r[key])
            max_t = np.maximum(max_t, r["max_abs_target"])
        pairs = total["samples"] * k
        fraction = total["cue_pairs"] / pairs if pairs else 0.0
        if len(todo) == len(shards):
            expect(total["cue_pairs"] == index["cue_pairs"], str(index_path),
                   f"has_cue sums to {total['cue_pairs']}, index says {index['cue_pairs']}")
            expect(abs(fraction - index["cue_fraction"]) < 1e-9, str(index_path), "cue_fraction mismatch")
            expect(total["cue_samples"] == index["cue_samples"], str(index_path),
                   f"has_cue_true sums to {total['cue_samples']}, index says {index['cue_samples']}")
    except CheckError as e:
        print(f"FAIL {e}", file=sys.stderr)
        return 1
    except (KeyError, TypeError, ValueError, OSError) as e:
        print(f"FAIL {args.dataset}: malformed dataset ({type(e).__name__}: {e})", file=sys.stderr)
        return 1
    meta = index["meta"]
    ns = max(total["samples"], 1)
    print(f"ok {args.dataset}: {len(todo)}/{len(shards)} shards, {total['samples']} samples, K={k} stored, "
          f"map {meta['map']['name']}, rig {meta['rig']['name']}, split {meta['split']}, seed {meta['seed']}")
    print(f"   images {meta['images']}: decode {1e3 * total['decode_s'] / ns:.2f} ms per sample (Pillow, "
          f"{meta['layout']['n_cams']} cameras); margin map {total['margin_elements'] / ns:.1f} elements per sample; "
          f"longitudinal cue at the true pose: {total['cue_samples'] / ns:.3f} of samples")
    if k:
        print(f"   stored pairs: longitudinal cue {fraction:.3f} (index: {index['cue_fraction']:.3f}); "
              f"mean elements per pair {total['elements'] / max(pairs, 1):.1f}; max |target| x {max_t[0]:.3f} m, "
              f"y {max_t[1]:.3f} m, yaw {math.degrees(max_t[2]):.3f} deg; pose composition error "
              f"{total['err_xy']:.1e} m, {total['err_yaw']:.1e} rad")
        if total["golden_pairs"]:
            print(f"   golden: Python reframe_and_encode matches the Rust tensors on {total['golden_pairs']} pairs "
                  f"(masks, codes, flags, has_cue exact; max coordinate difference {total['golden_diff']:.1e})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
