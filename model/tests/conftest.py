"""Shared fixtures: the configs, and small synthetic datasets in the shard format.

The tests never need a generated dataset (data/): a dataset folder is synthesised (``synth_shards.py``) with
random images, random margin maps, random stored map tensors (with masks), targets within the
perturbation bounds and the default rig with a small per-sample jitter, exactly in the layout
of docs/formats/shard.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bevloc_model.config import ModelConfig, load_model_config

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


# The synthetic shard writer lives in synth_shards.py (torch-free, shared with
# test_shard_reader.py); it writes shard format 2 with K stored perturbations.
from synth_shards import make_dataset  # noqa: E402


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
