"""A torch Dataset over a bevloc-host dataset folder (``index.json`` + safetensors shards).

All reading, decoding, deviation drawing and mirroring is numpy-level, in
:mod:`bevloc_model.shard_reader` (torch-free, tested in CI); this module turns its items into
torch tensors and samples (sample, deviation key) pairs reproducibly.

Deviations (see :mod:`bevloc_model.shard_reader` for the details):

- ``deviations="fresh"`` (the default for a dataset without stored perturbations, K = 0): item
  ``(i, key)`` draws ``delta_init`` uniform in the index's bounds (times ``scale``) from a
  generator seeded by (seed, key, i), and the map is re-cropped and encoded in that initial
  frame by :func:`bevloc_model.map_encode.reframe_and_encode`. :class:`PairSampler` with
  ``k = 0`` passes the epoch as the key: a fresh deviation every time a sample is used, and a
  resumed run draws exactly the same ones.
- ``deviations="fixed"``: ``fixed_count`` deviations per sample from a constant seed, for
  validation and test on datasets without stored perturbations.
- ``deviations="stored"`` (the default when K >= 1): the K deviations and map tensors stored
  in the shard by the Rust encoder.

``mirror=True`` (fresh only, where the rig allows it) mirrors half the items left-right.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterator, Literal

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from .shard_reader import (
    DEFAULT_FIXED_SEED,
    MAP_ATTRS,
    MAP_ELEMENTS,
    MAP_VECTORS,
    DatasetError,
    DatasetReader,
    Encoder,
    Layout,
    ShardEntry,
    expected_tensors,
    read_index,
)

__all__ = ["BevlocDataset", "DatasetError", "Layout", "PairSampler", "ShardEntry", "all_pairs", "collate",
           "expected_tensors", "read_index", "MAP_ELEMENTS", "MAP_VECTORS", "MAP_ATTRS"]


class BevlocDataset(Dataset[dict[str, torch.Tensor]]):
    """One item = one (sample, deviation) pair as torch tensors:

    ``images`` u8 [C, H, W, 3]; ``map`` f32 [32, 128, 8]; ``element_mask`` f32 [32];
    ``vector_mask`` f32 [32, 128]; ``target`` f32 [3] (x m, y m, yaw rad: ``init_from_true``);
    ``has_cue`` u8 []; ``bev_truth`` u8 [Hb, Wb]; ``vehicle_from_camera`` f64 [C, 7];
    ``intrinsics`` f64 [C, 4]; ``sample_index`` i64 []; ``perturbation`` i64 [] (the key);
    ``mirrored`` u8 [].

    ``ds[(i, key)]`` is that pair; ``ds[i]`` draws the key at random (fresh on every access).
    """

    def __init__(self, root: str | Path, seed: int = 0, expect_cams: int | None = None,
                 expect_image_hw: tuple[int, int] | None = None,
                 deviations: Literal["auto", "fresh", "fixed", "stored"] = "auto", scale: float = 1.0,
                 mirror: bool = False, fixed_count: int = 1, fixed_seed: int = DEFAULT_FIXED_SEED,
                 encoder: Encoder | None = None) -> None:
        self.reader = DatasetReader(root, mode=deviations, seed=seed, scale=scale, mirror=mirror,
                                    fixed_count=fixed_count, fixed_seed=fixed_seed, encoder=encoder,
                                    expect_cams=expect_cams, expect_image_hw=expect_image_hw)
        self.root = self.reader.root
        self.index, self.layout, self.shards = self.reader.index, self.reader.layout, self.reader.shards
        self.count = self.reader.count
        self.seed = seed
        self._rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.count

    @property
    def k(self) -> int:
        """Deviation keys per sample (K stored, ``fixed_count``), 0 for fresh (any key)."""
        return self.reader.k

    @property
    def pairs(self) -> int:
        """Distinct (sample, key) pairs of one pass: ``count * max(k, 1)``."""
        return self.count * max(self.k, 1)

    def set_scale(self, scale: float) -> None:
        """Curriculum: scales the fresh deviations' half-widths (in [0, 1])."""
        if not 0.0 <= scale <= 1.0:
            raise DatasetError(f"deviation scale {scale} outside [0, 1]")
        self.reader.scale = scale

    def locate(self, i: int) -> tuple[int, int]:
        return self.reader.locate(i)

    def read(self, i: int, names: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Raw numpy rows of sample ``i``: ``images`` decoded [C, H, W, 3], stored tensors with
        all K perturbations, and the per-sample tensors."""
        out = {}
        rest = tuple(n for n in names if n != "images")
        if "images" in names:
            out["images"] = self.reader.images(i)
        out.update(self.reader.rows(i, rest))
        return out

    def __getitem__(self, item: int | tuple[int, int]) -> dict[str, torch.Tensor]:
        if isinstance(item, tuple):
            i, key = int(item[0]), int(item[1])
        else:
            i = int(item)
            key = int(self._rng.integers(self.k)) if self.k > 0 else int(self._rng.integers(2**31))
        it = self.reader.item(i, key)
        # np.asarray(order="C"), not np.ascontiguousarray: the latter makes a 0-d array (has_cue)
        # 1-d, against the documented shapes.
        return {name: torch.from_numpy(np.asarray(a, order="C")) for name, a in it.items()}



def dataset_for(cfg: Any, root: str | Path, **kw: Any) -> BevlocDataset:
    """A dataset folder opened for a model (a ``ModelConfig``): refused unless its samples hold
    the model's camera count and image size. ``kw``: the other BevlocDataset arguments."""
    return BevlocDataset(root, expect_cams=cfg.input.n_cams,
                         expect_image_hw=(cfg.input.image_h, cfg.input.image_w), **kw)


class PairSampler(Sampler[tuple[int, int]]):
    """Yields (sample, key) pairs: each epoch a permutation of the samples, from a generator
    seeded by (seed, epoch). With ``k >= 1`` (fixed or stored deviations) each sample gets a
    key drawn uniformly in ``range(k)`` from that generator; with ``k = 0`` (fresh deviations)
    the key is the epoch, so the dataset draws a new deviation per sample per epoch from
    (seed, epoch, index).

    ``rank``/``world_size`` shard the epoch the way ``DistributedSampler`` does (the
    permutation is padded to a multiple of the world size, rank r takes every world_size-th
    pair starting at r). ``start`` skips the first pairs of this rank's share of the epoch, for
    an exact resume.
    """

    def __init__(self, count: int, k: int, seed: int, rank: int = 0, world_size: int = 1) -> None:
        self.count, self.k, self.seed = count, k, seed
        self.rank, self.world_size = rank, world_size
        self.epoch = 0
        self.start = 0

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        self.epoch, self.start = epoch, start

    def per_rank(self) -> int:
        return math.ceil(self.count / self.world_size)

    def pairs(self, epoch: int) -> np.ndarray:
        g = np.random.default_rng([self.seed, epoch, 0xBE71])
        perm = g.permutation(self.count)
        ks = g.integers(self.k, size=self.count) if self.k > 0 else np.full(self.count, epoch, np.int64)
        total = self.per_rank() * self.world_size
        if total > self.count:
            extra = np.arange(total - self.count) % self.count
            perm = np.concatenate([perm, perm[extra]])
            ks = np.concatenate([ks, ks[extra]])
        both = np.stack([perm, ks], axis=1)
        return both[self.rank :: self.world_size]

    def __iter__(self) -> Iterator[tuple[int, int]]:
        for i, k in self.pairs(self.epoch)[self.start :]:
            yield int(i), int(k)

    def __len__(self) -> int:
        return self.per_rank() - self.start


def all_pairs(count: int, k: int, limit: int | None = None) -> list[tuple[int, int]]:
    """Every (sample, key) pair in order (key 0 only when k = 0), or an evenly spread subset
    of ``limit``."""
    pairs = [(i, j) for i in range(count) for j in range(max(k, 1))]
    if limit is not None and 0 < limit < len(pairs):
        pick = np.linspace(0, len(pairs) - 1, limit).round().astype(np.int64)
        pairs = [pairs[p] for p in pick]
    return pairs


def collate(items: list[dict[str, Any]]) -> dict[str, torch.Tensor]:
    """Stacks items into a batch (every field has a fixed shape)."""
    return {key: torch.stack([it[key] for it in items]) for key in items[0]}
