"""Shared fixtures: the configs, and small synthetic datasets in the shard format.

The tests never need /work/data: a dataset folder is synthesised here with random images,
random maps (with masks), targets within the perturbation bounds and the default rig with a
small per-sample jitter, exactly in the layout of model/README.md ("Shard format").
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
import torch
from safetensors.numpy import save_file

from bevloc_model.config import ModelConfig, load_model_config
from bevloc_model.rig import default_rig

CONFIGS = Path(__file__).resolve().parent.parent / "configs"

torch.set_num_threads(2)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def yaw_quat(angle: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


def make_dataset(root: Path, n: int = 8, k: int = 2, shard_size: int = 4, seed: int = 0,
                 h: int = 128, w: int = 320, mutate: Callable[[int, dict[str, np.ndarray]], None] | None = None) -> Path:
    """Writes a synthetic dataset folder; ``mutate(shard, tensors)`` may break a shard."""
    g = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    c = 6
    shards = []
    for s, first in enumerate(range(0, n, shard_size)):
        m = min(shard_size, n - first)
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
        rig = default_rig()
        vfc = np.repeat(rig[None], m, axis=0).copy()
        for i in range(m):
            for cam in range(c):
                vfc[i, cam, :3] += g.normal(0, 0.01, 3)
                vfc[i, cam, 3:] = quat_mul(yaw_quat(g.normal(0, 0.005)), vfc[i, cam, 3:])
        target = np.stack([g.uniform(-2, 2, (m, k)), g.uniform(-1, 1, (m, k)),
                           g.uniform(-0.0349, 0.0349, (m, k))], axis=-1).astype(np.float32)
        t = {
            "images": g.integers(0, 256, (m, c, h, w, 3), dtype=np.uint8),
            "map": mp, "element_mask": em, "vector_mask": vm, "target": target,
            "init_pose": g.normal(0, 100, (m, k, 3)), "true_pose": g.normal(0, 100, (m, 3)),
            "has_cue": g.integers(0, 2, (m, k), dtype=np.uint8),
            "bev_truth": g.integers(0, 7, (m, 120, 60), dtype=np.uint8),
            "vehicle_from_camera": vfc,
            "intrinsics": np.tile(np.array([253.2, 253.2, 162.8, 45.8]), (m, c, 1)),
            "sample_index": np.arange(first, first + m, dtype=np.int64),
            "lanelet_id": np.zeros(m, np.int64),
        }
        if mutate is not None:
            mutate(s, t)
        name = f"shard-{s:05d}.safetensors"
        save_file(t, str(root / name), metadata={"bevloc": json.dumps({"shard": s})})
        shards.append({"file": name, "first_sample": first, "samples": m,
                       "sha256": hashlib.sha256((root / name).read_bytes()).hexdigest()})
    index: dict[str, Any] = {
        "format": "bevloc-dataset", "format_version": 1, "shard_format_version": 1,
        "meta": {"seed": seed, "split": "all", "rig": {"name": "nuscenes_like", "sha256": "0" * 64},
                 "map": {"name": "synthetic"}, "cameras": [], "bev_truth_classes": ["offroad"] * 7,
                 "layout": {"n_cams": c, "image_h": h, "image_w": w, "perturbations": k, "bev_h": 120, "bev_w": 60}},
        "count": n, "shard_size": shard_size, "shards": shards, "pairs": n * k, "cue_pairs": 0, "cue_fraction": 0.0,
    }
    (root / "index.json").write_text(json.dumps(index))
    return root


@pytest.fixture(scope="session")
def tiny_cfg() -> ModelConfig:
    return load_model_config(CONFIGS / "tiny.toml")


@pytest.fixture(scope="session")
def edge_cfg() -> ModelConfig:
    return load_model_config(CONFIGS / "edge.toml")


@pytest.fixture(scope="session")
def paper_cfg() -> ModelConfig:
    return load_model_config(CONFIGS / "paper.toml")


@pytest.fixture(scope="session")
def synth_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("synth"), n=8, k=2, shard_size=4)


@pytest.fixture(scope="session")
def synth_data16(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("synth16"), n=16, k=1, shard_size=16, seed=3)
