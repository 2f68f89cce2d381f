"""A torch Dataset over a bevloc dataset folder (``index.json`` + safetensors shards).

Why lazy: a shard of 256 samples is ~270 MB, a training set tens of GB. Shards are opened
with ``safetensors.safe_open`` (memory-mapped) the first time a worker touches them, and only
the rows of one sample are read per access, so DataLoader workers share the page cache and
start instantly. Every tensor's dtype and shape is checked against the format
(``model/README.md``, "Shard format") when its shard is opened, and a mismatch names the shard,
the tensor, the expected and the actual value.

Perturbations: each sample holds K perturbed initial poses. An item can be asked for as
``ds[i]`` (a perturbation drawn at random, fresh on every access) or as ``ds[(i, k)]`` (that
perturbation). Training uses :class:`PairSampler`, which draws ``k`` itself from a generator
seeded by (seed, epoch), so that the sequence of (sample, perturbation) pairs, and hence a
resumed run, is exactly reproducible whatever the number of workers.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch
from safetensors import safe_open
from torch.utils.data import Dataset, Sampler

MAP_ELEMENTS = 32
MAP_VECTORS = 128
MAP_ATTRS = 8

_DTYPES = {
    "U8": np.uint8,
    "F32": np.float32,
    "F64": np.float64,
    "I64": np.int64,
}


class DatasetError(ValueError):
    """A dataset folder or shard that does not match the format; names shard and tensor."""


@dataclass(frozen=True)
class Layout:
    """Sizes from ``index.json`` ``meta.layout``."""

    n_cams: int
    image_h: int
    image_w: int
    perturbations: int
    bev_h: int
    bev_w: int


@dataclass(frozen=True)
class ShardEntry:
    file: str
    first_sample: int
    samples: int


def expected_tensors(n: int, lay: Layout) -> dict[str, tuple[Any, tuple[int, ...]]]:
    """The tensors of a shard of ``n`` samples: name -> (numpy dtype, shape)."""
    c, k = lay.n_cams, lay.perturbations
    return {
        "images": (np.uint8, (n, c, lay.image_h, lay.image_w, 3)),
        "map": (np.float32, (n, k, MAP_ELEMENTS, MAP_VECTORS, MAP_ATTRS)),
        "element_mask": (np.float32, (n, k, MAP_ELEMENTS)),
        "vector_mask": (np.float32, (n, k, MAP_ELEMENTS, MAP_VECTORS)),
        "target": (np.float32, (n, k, 3)),
        "init_pose": (np.float64, (n, k, 3)),
        "true_pose": (np.float64, (n, 3)),
        "has_cue": (np.uint8, (n, k)),
        "bev_truth": (np.uint8, (n, lay.bev_h, lay.bev_w)),
        "vehicle_from_camera": (np.float64, (n, c, 7)),
        "intrinsics": (np.float64, (n, c, 4)),
        "sample_index": (np.int64, (n,)),
        "lanelet_id": (np.int64, (n,)),
    }


def read_index(root: Path) -> tuple[dict[str, Any], Layout, list[ShardEntry]]:
    """Reads and checks ``index.json``."""
    path = root / "index.json"
    try:
        index = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: not found (is {root} a bevloc dataset folder?)") from None
    except (OSError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: unreadable ({e})") from None
    if index.get("format") != "bevloc-dataset":
        raise DatasetError(f"{path}: format is {index.get('format')!r}, expected 'bevloc-dataset'")
    if index.get("format_version") != 1 or index.get("shard_format_version") != 1:
        raise DatasetError(f"{path}: unsupported format version {index.get('format_version')}/"
                           f"{index.get('shard_format_version')}, expected 1/1")
    try:
        lay = Layout(**{k: int(v) for k, v in index["meta"]["layout"].items()})
        shards = [ShardEntry(s["file"], int(s["first_sample"]), int(s["samples"])) for s in index["shards"]]
    except (KeyError, TypeError) as e:
        raise DatasetError(f"{path}: malformed index ({type(e).__name__}: {e})") from None
    if sum(s.samples for s in shards) != index.get("count"):
        raise DatasetError(f"{path}: shard sample counts do not add up to count {index.get('count')}")
    return index, lay, shards


class BevlocDataset(Dataset[dict[str, torch.Tensor]]):
    """One item = one (sample, perturbation) pair as torch tensors:

    ``images`` u8 [C, H, W, 3]; ``map`` f32 [32, 128, 8]; ``element_mask`` f32 [32];
    ``vector_mask`` f32 [32, 128]; ``target`` f32 [3] (x m, y m, yaw rad: ``init_from_true``);
    ``has_cue`` u8 []; ``bev_truth`` u8 [Hb, Wb]; ``vehicle_from_camera`` f64 [C, 7];
    ``intrinsics`` f64 [C, 4]; ``sample_index`` i64 []; ``perturbation`` i64 [].
    """

    def __init__(self, root: str | Path, seed: int = 0, expect_cams: int | None = None,
                 expect_image_hw: tuple[int, int] | None = None) -> None:
        self.root = Path(root)
        self.index, self.layout, self.shards = read_index(self.root)
        if expect_cams is not None and self.layout.n_cams != expect_cams:
            raise DatasetError(f"{self.root}: {self.layout.n_cams} cameras, the model expects {expect_cams}")
        if expect_image_hw is not None and (self.layout.image_h, self.layout.image_w) != expect_image_hw:
            raise DatasetError(f"{self.root}: images {self.layout.image_h}x{self.layout.image_w}, "
                               f"the model expects {expect_image_hw[0]}x{expect_image_hw[1]}")
        self.count = int(self.index["count"])
        self.k = self.layout.perturbations
        starts = [s.first_sample for s in self.shards]
        if starts != sorted(starts):
            raise DatasetError(f"{self.root}/index.json: shards not in sample order")
        self._starts = np.array(starts, dtype=np.int64)
        self._handles: dict[int, Any] = {}
        self._rng = np.random.default_rng(seed)
        self.seed = seed

    def __len__(self) -> int:
        return self.count

    @property
    def pairs(self) -> int:
        return self.count * self.k

    def __getstate__(self) -> dict[str, Any]:
        # Open file handles do not pickle; each worker reopens lazily.
        state = self.__dict__.copy()
        state["_handles"] = {}
        return state

    def _open(self, s: int) -> Any:
        h = self._handles.get(s)
        if h is not None:
            return h
        entry = self.shards[s]
        path = self.root / entry.file
        try:
            h = safe_open(str(path), framework="numpy")
        except FileNotFoundError:
            raise DatasetError(f"{path}: shard file missing") from None
        except Exception as e:  # safetensors raises its own error types for bad headers
            raise DatasetError(f"{path}: unreadable shard ({type(e).__name__}: {e})") from None
        keys = set(h.keys())
        for name, (dtype, shape) in expected_tensors(entry.samples, self.layout).items():
            if name not in keys:
                raise DatasetError(f"{entry.file}: tensor '{name}' missing")
            sl = h.get_slice(name)
            got_dtype = _DTYPES.get(sl.get_dtype())
            if got_dtype is not dtype:
                raise DatasetError(f"{entry.file}:{name}: dtype {sl.get_dtype()}, expected {np.dtype(dtype)}")
            got_shape = tuple(sl.get_shape())
            if got_shape != shape:
                raise DatasetError(f"{entry.file}:{name}: shape {got_shape}, expected {shape}")
        self._handles[s] = h
        return h

    def locate(self, i: int) -> tuple[int, int]:
        """Global sample index -> (shard number, row in shard)."""
        if not 0 <= i < self.count:
            raise IndexError(f"sample {i} out of range [0, {self.count})")
        s = int(np.searchsorted(self._starts, i, side="right") - 1)
        return s, i - self.shards[s].first_sample

    def read(self, i: int, names: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Raw numpy rows of sample ``i`` for the given tensor names (all K perturbations)."""
        s, row = self.locate(i)
        h = self._open(s)
        return {n: np.array(h.get_slice(n)[row : row + 1][0]) for n in names}

    def __getitem__(self, item: int | tuple[int, int]) -> dict[str, torch.Tensor]:
        if isinstance(item, tuple):
            i, k = int(item[0]), int(item[1])
            if not 0 <= k < self.k:
                raise IndexError(f"perturbation {k} out of range [0, {self.k})")
        else:
            i = int(item)
            k = int(self._rng.integers(self.k))
        s, row = self.locate(i)
        h = self._open(s)

        def one(name: str, pk: bool) -> np.ndarray:
            sl = h.get_slice(name)
            a = sl[row : row + 1, k : k + 1] if pk else sl[row : row + 1]
            # np.array (not ascontiguousarray, which makes 0-d arrays 1-d) copies off the mmap.
            return np.array(a.reshape(a.shape[2:] if pk else a.shape[1:]))

        out = {
            "images": torch.from_numpy(one("images", False)),
            "map": torch.from_numpy(one("map", True)),
            "element_mask": torch.from_numpy(one("element_mask", True)),
            "vector_mask": torch.from_numpy(one("vector_mask", True)),
            "target": torch.from_numpy(one("target", True)),
            "has_cue": torch.from_numpy(one("has_cue", True)),
            "bev_truth": torch.from_numpy(one("bev_truth", False)),
            "vehicle_from_camera": torch.from_numpy(one("vehicle_from_camera", False)),
            "intrinsics": torch.from_numpy(one("intrinsics", False)),
            "sample_index": torch.tensor(i, dtype=torch.int64),
            "perturbation": torch.tensor(k, dtype=torch.int64),
        }
        return out


class PairSampler(Sampler[tuple[int, int]]):
    """Yields (sample, perturbation) pairs: each epoch a permutation of the samples, each with
    a perturbation drawn uniformly, both from a generator seeded by (seed, epoch).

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
        ks = g.integers(self.k, size=self.count)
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
    """Every (sample, perturbation) pair in order, or an evenly spread subset of ``limit``."""
    pairs = [(i, j) for i in range(count) for j in range(k)]
    if limit is not None and 0 < limit < len(pairs):
        pick = np.linspace(0, len(pairs) - 1, limit).round().astype(np.int64)
        pairs = [pairs[p] for p in pick]
    return pairs


def collate(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stacks items into a batch (every field has a fixed shape)."""
    return {key: torch.stack([it[key] for it in items]) for key in items[0]}
