"""Synthetic dataset folders in the shard format (``docs/formats/shard.md``,
index format 3, shard format 2), numpy + safetensors + Pillow only, for the tests (torch-free).

Images are random, the margin map holds a few random polylines and a pole inside the margin
box, stored perturbations (K >= 1) hold random map tensors with masks, targets within the
perturbation bounds, and the default rig with a small per-sample jitter.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np
from PIL import Image
from safetensors.numpy import save_file

from bevloc_model.rig import default_rig

CAMERAS = ["CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"]
PERTURBATION = {"longitudinal_m": 2.0, "lateral_m": 1.0, "yaw_rad": 2.0 * math.pi / 180.0}


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def yaw_quat(angle: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


def encode_image(rgb: np.ndarray, codec: str) -> bytes:
    buf = io.BytesIO()
    if codec == "jpeg":
        Image.fromarray(rgb).save(buf, format="JPEG", quality=95)
    else:
        Image.fromarray(rgb).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def margin_map(g: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A few polylines of 1..3 runs and one pole, true frame, inside x +-33 m, y +-18 m."""
    elements: list[list[int]] = []
    runs: list[list[int]] = []
    points: list[np.ndarray] = []
    for e in range(int(g.integers(2, 6))):
        first_run = len(runs)
        for _ in range(int(g.integers(1, 4))):
            n = int(g.integers(2, 6))
            runs.append([len(points), n, int(g.integers(0, 2)), int(g.integers(0, 2))])
            start = g.uniform([-30, -15], [30, 15])
            points.extend(start + np.cumsum(g.uniform(-1, 1, (n, 2)), axis=0))
        elements.append([100 + e, int(g.integers(0, 2)), 1, int(g.integers(0, 3)), first_run, len(runs) - first_run])
    runs.append([len(points), 1, 1, 1])
    points.append(g.uniform([-20, -10], [20, 10]))
    elements.append([999, 4, 0, 0, len(runs) - 1, 1])
    return (np.array(elements, np.int64), np.array(runs, np.int64), np.array(points, np.float32))


RAGGED = ("lm_elements", "lm_runs", "lm_points")
STORED = ("map", "element_mask", "vector_mask", "target", "init_pose", "has_cue")
DTYPE_NAMES = {np.dtype(np.uint8): "U8", np.dtype(np.int64): "I64", np.dtype(np.float32): "F32",
               np.dtype(np.float64): "F64"}


def tensor_table(t: dict[str, np.ndarray], codec: str) -> list[dict[str, Any]]:
    """``index.json`` ``tensors`` for the tensors of a first (unbroken) shard, as the Rust
    writer lists them: a ragged first axis for the image blob and ``lm_*`` rows, else the
    samples."""
    rows = []
    for name, a in t.items():
        first = "ragged" if name in RAGGED or name == f"images_{codec}" else "samples"
        rows.append({"name": name, "dtype": DTYPE_NAMES[a.dtype], "shape": [first, *a.shape[1:]],
                     "stored": name in STORED})
    return rows


def make_dataset(root: Path, n: int = 8, k: int = 2, shard_size: int = 4, seed: int = 0,
                 h: int = 128, w: int = 320, codec: str = "png", mirror_allowed: bool = False,
                 mutate: Callable[[int, dict[str, np.ndarray]], None] | None = None) -> Path:
    """Writes a synthetic dataset folder; ``mutate(shard, tensors)`` may break a shard."""
    g = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    c = len(CAMERAS)
    shards = []
    for s, first in enumerate(range(0, n, shard_size)):
        m = min(shard_size, n - first)
        rig = default_rig()
        vfc = np.repeat(rig[None], m, axis=0).copy()
        for i in range(m):
            for cam in range(c):
                vfc[i, cam, :3] += g.normal(0, 0.01, 3)
                vfc[i, cam, 3:] = quat_mul(yaw_quat(g.normal(0, 0.005)), vfc[i, cam, 3:])
        blobs, offsets = [], np.zeros((m, c, 2), np.int64)
        pos = 0
        for i in range(m):
            for cam in range(c):
                b = encode_image(g.integers(0, 256, (h, w, 3), dtype=np.uint8), codec)
                offsets[i, cam] = (pos, len(b))
                pos += len(b)
                blobs.append(b)
        maps = [margin_map(g) for _ in range(m)]
        lm_offsets = np.zeros((m, 3), np.int64)
        for i in range(1, m):
            lm_offsets[i] = lm_offsets[i - 1] + [len(a) for a in maps[i - 1]]
        t: dict[str, np.ndarray] = {
            f"images_{codec}": np.frombuffer(b"".join(blobs), np.uint8).copy(),
            "image_offsets": offsets,
            "lm_elements": np.concatenate([mm[0] for mm in maps]),
            "lm_runs": np.concatenate([mm[1] for mm in maps]),
            "lm_points": np.concatenate([mm[2] for mm in maps]),
            "lm_offsets": lm_offsets,
            "true_pose": g.normal(0, 100, (m, 3)),
            "has_cue_true": g.integers(0, 2, m, dtype=np.uint8),
            "bev_truth": g.integers(0, 7, (m, 120, 60), dtype=np.uint8),
            "vehicle_from_camera": vfc,
            "intrinsics": np.tile(np.array([253.2, 253.2, 159.5, 45.8]), (m, c, 1)),
            "sample_index": np.arange(first, first + m, dtype=np.int64),
            "lanelet_id": np.zeros(m, np.int64),
        }
        if k > 0:
            em = np.zeros((m, k, 32), np.float32)
            vm = np.zeros((m, k, 32, 128), np.float32)
            mp = np.zeros((m, k, 32, 128, 8), np.float32)
            for i in range(m):
                for j in range(k):
                    ne = int(g.integers(3, 20))
                    em[i, j, :ne] = 1
                    for e in range(ne):
                        nv = int(g.integers(1, 60))
                        vm[i, j, e, :nv] = 1
                        mp[i, j, e, :nv, :4] = g.uniform(-1, 1, (nv, 4))
                        mp[i, j, e, :nv, 4] = g.choice([0.0, 0.5, 1.0])
                        mp[i, j, e, :nv, 5] = g.choice([0.0, 0.25, 0.5, 0.75, 1.0])
                        mp[i, j, e, :nv, 6:] = g.integers(0, 2, (nv, 2))
            target = np.stack([g.uniform(-2, 2, (m, k)), g.uniform(-1, 1, (m, k)),
                               g.uniform(-0.0349, 0.0349, (m, k))], axis=-1).astype(np.float32)
            t.update({"map": mp, "element_mask": em, "vector_mask": vm, "target": target,
                      "init_pose": g.normal(0, 100, (m, k, 3)),
                      "has_cue": g.integers(0, 2, (m, k), dtype=np.uint8)})
        if s == 0:
            table = tensor_table(t, codec)
        if mutate is not None:
            mutate(s, t)
        name = f"shard-{s:05d}.safetensors"
        save_file(t, str(root / name), metadata={"bevloc": json.dumps({"shard": s})})
        data = (root / name).read_bytes()
        shards.append({"file": name, "first_sample": first, "samples": m, "bytes": len(data),
                       "sha256": hashlib.sha256(data).hexdigest()})
    pairs = [["CAM_FRONT_LEFT", "CAM_FRONT_RIGHT"], ["CAM_FRONT", "CAM_FRONT"],
             ["CAM_BACK_LEFT", "CAM_BACK_RIGHT"], ["CAM_BACK", "CAM_BACK"]]
    index: dict[str, Any] = {
        "format": "bevloc-dataset", "format_version": 3, "shard_format_version": 2,
        "meta": {"seed": seed, "split": "all", "rig": {"name": "nuscenes_like", "sha256": "0" * 64},
                 "map": {"name": "synthetic"}, "cameras": [{"name": name} for name in CAMERAS],
                 "bev_truth_classes": ["offroad"] * 7, "perturbation": PERTURBATION,
                 "margin_range": {"x_min_m": -33.0, "x_max_m": 33.0, "y_min_m": -18.0, "y_max_m": 18.0},
                 "bev_range": {"x_min_m": -30.0, "x_max_m": 30.0, "y_min_m": -15.0, "y_max_m": 15.0},
                 "images": {"codec": codec} | ({"quality": 95} if codec == "jpeg" else {}),
                 "mirror": {"allowed": mirror_allowed, "pairs": pairs,
                            "reason": "" if mirror_allowed else "synthetic: not allowed"},
                 "layout": {"n_cams": c, "image_h": h, "image_w": w, "perturbations": k, "bev_h": 120, "bev_w": 60}},
        "count": n, "shard_size": shard_size, "shards": shards, "tensors": table, "pairs": n * k, "cue_pairs": 0, "cue_fraction": 0.0,
    }
    (root / "index.json").write_text(json.dumps(index))
    return root
