"""Reading a bevloc-host dataset folder (index format 3, shard format 2) without torch: shards, images, margin maps,
fresh and fixed deviations, mirror augmentation.

The format is in ``docs/formats/shard.md``. This module is what
:mod:`bevloc_model.data` wraps for torch and what ``scripts/check_shard.py`` uses in CI; it
needs numpy, safetensors and Pillow only.

Why lazy: shards are opened with ``safetensors.safe_open`` (memory-mapped) the first time a
sample of theirs is read, and only that sample's rows are read, so DataLoader workers share
the page cache. A shard is checked when it is opened: its size against ``index.json`` (a
truncated file is named as such before it is parsed), then every tensor's dtype and shape
against the schema that ``index.json`` carries (``tensors``, written by the Rust writer from
its one table, ``sim/src/dataset/schema.rs``); a mismatch names the shard, the tensor, the
expected and the actual value.

Deviations. A sample stores its map around the **true** pose (``lm_*``, true vehicle frame,
with a margin that holds every perturbed BEV box). An item pairs the sample with a deviation
``delta_init = (dx, dy, dyaw)``, composed as ``sim/README.md`` ("The training
perturbation") says::

    world_from_init = world_from_true * delta_init
    init_from_true  = delta_init^-1            # the target

and the map is re-cropped and encoded in the initial frame by
:func:`bevloc_model.map_encode.reframe_and_encode`. Where the deviation comes from:

- ``fresh``: item ``(i, key)`` draws it uniform in the index's perturbation bounds (times
  ``scale``, for a curriculum) from ``numpy.random.default_rng([seed, key, i, FRESH_TAG])``.
  :class:`bevloc_model.data.PairSampler` passes the epoch as ``key``, so every epoch draws a
  new deviation per sample and a resumed run draws the same ones.
- ``fixed``: ``key`` in ``range(fixed_count)``, from ``default_rng([fixed_seed, key, i,
  FIXED_TAG])``: the same deviations whatever the seed of training, for validation and test.
- ``stored``: ``key`` in ``range(K)``: the K deviations stored in the shard, with the map
  tensors the Rust encoder wrote at them (the golden reference; no Python encoding).

Mirror augmentation (``fresh`` only, where ``index.json`` ``meta.mirror.allowed``): with
probability 1/2 per item (drawn from the same generator) the world is mirrored in the
vehicle's x-z plane: images flipped left-right, left and right cameras swapped by the
``meta.mirror.pairs`` names, y negated in the margin map, ``vehicle_from_camera`` mirrored
(R -> M R F, t -> M t with M = diag(1, -1, 1), F = diag(-1, 1, 1)), ``cx -> W - 1 - cx``,
``bev_truth`` columns reversed, and the deviation mirrored (dy -> -dy, dyaw -> -dyaw), so the
target is the unmirrored one with y and yaw negated.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal, Protocol

import numpy as np
from numpy.typing import NDArray
from safetensors import safe_open

from .map_encode import ATTRS, MAX_ELEMENTS, MAX_VECTORS

INDEX_FORMAT_VERSION = 3
SHARD_FORMAT_VERSION = 2
# The model's map tensor (defined in map_encode, the encoder's mirror; the manifest records it
# as ``map_tensor``): a dataset whose stored ``map`` differs is refused.
MAP_ELEMENTS = MAX_ELEMENTS
MAP_VECTORS = MAX_VECTORS
MAP_ATTRS = ATTRS
# Tags that keep the fresh and fixed deviation streams apart from each other and from
# PairSampler's own generator.
FRESH_TAG = 0xF2E5
FIXED_TAG = 0xF1ED
# The fixed-deviation seed used when none is given: a constant, so that every model is
# validated on the same deviations.
DEFAULT_FIXED_SEED = 20240612

Mode = Literal["fresh", "fixed", "stored"]

_DTYPES = {"U8": np.uint8, "F32": np.float32, "F64": np.float64, "I64": np.int64}

#: The tensors of the K stored reference perturbations (present only when K >= 1), by name;
#: their dtypes and shapes come from ``index.json`` ``tensors`` (``stored: true``).
STORED: tuple[str, ...] = ("map", "element_mask", "vector_mask", "target", "init_pose", "has_cue")

#: A shard tensor's shape as ``index.json`` gives it: a length, ``"samples"`` (the shard's
#: sample count) or ``"ragged"`` (a sum over its samples, addressed by an offsets tensor).
Dim = int | Literal["samples", "ragged"]


class DatasetError(ValueError):
    """A dataset folder or shard that does not match the format; names file and tensor."""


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
class TensorRow:
    """One row of ``index.json`` ``tensors``."""

    name: str
    dtype: Any
    shape: tuple[Dim, ...]
    stored: bool


@dataclass(frozen=True)
class ShardEntry:
    file: str
    first_sample: int
    samples: int
    bytes: int


@dataclass(frozen=True)
class MarginMap:
    """One sample's map around the true pose, indices relative to the sample."""

    elements: NDArray[np.int64]  # [E, 6] id, class, shape, dash, first_run, run_count
    runs: NDArray[np.int64]  # [R, 4] first_point, point_count, start_is_real, end_is_real
    points: NDArray[np.float32]  # [P, 2] true vehicle frame x forward, y left, metres


class Encoded(Protocol):
    data: NDArray[np.float32]
    element_mask: NDArray[np.float32]
    vector_mask: NDArray[np.float32]
    has_cue: bool


Encoder = Callable[[NDArray[np.int64], NDArray[np.int64], NDArray[np.float32], tuple[float, float, float]], Encoded]


def parse_tensor_table(path: Path, raw: Any, lay: Layout) -> dict[str, TensorRow]:
    """``index.json`` ``tensors``, checked: known dtypes, shapes of lengths and symbols, the
    stored tensors exactly :data:`STORED` when K >= 1 (none when K = 0), and a stored ``map``
    of the model's size."""
    if not isinstance(raw, list) or not raw:
        raise DatasetError(f"{path}: tensors is missing or empty (written by bevloc-host dataset, index format 3)")
    table: dict[str, TensorRow] = {}
    for j, row in enumerate(raw):
        where = f"{path}: tensors[{j}]"
        try:
            name, dtype, shape, stored = str(row["name"]), row["dtype"], row["shape"], bool(row["stored"])
        except (KeyError, TypeError) as e:
            raise DatasetError(f"{where}: malformed ({type(e).__name__}: {e})") from None
        if dtype not in _DTYPES:
            raise DatasetError(f"{where} ({name}): dtype {dtype!r}, expected one of {sorted(_DTYPES)}")
        if not isinstance(shape, list) or not all(
                d in ("samples", "ragged") or (isinstance(d, int) and not isinstance(d, bool) and d >= 0)
                for d in shape):
            raise DatasetError(f"{where} ({name}): shape {shape!r} is not a list of lengths, 'samples' and 'ragged'")
        if name in table:
            raise DatasetError(f"{where}: tensor {name} listed twice")
        table[name] = TensorRow(name, _DTYPES[dtype], tuple(shape), stored)
    stored_names = {r.name for r in table.values() if r.stored}
    want = set(STORED) if lay.perturbations > 0 else set()
    if stored_names != want:
        raise DatasetError(f"{path}: tensors marks {sorted(stored_names)} stored, expected {sorted(want)} "
                           f"for K = {lay.perturbations}")
    if "map" in table and table["map"].shape[2:] != (MAP_ELEMENTS, MAP_VECTORS, MAP_ATTRS):
        raise DatasetError(f"{path}: tensors: map is {table['map'].shape[2:]} per pair, the model's map tensor is "
                           f"{(MAP_ELEMENTS, MAP_VECTORS, MAP_ATTRS)}")
    return table


def expected_tensors(n: int, table: dict[str, TensorRow]) -> dict[str, tuple[Any, tuple[int | None, ...]]]:
    """The tensors of a shard of ``n`` samples from the index's table: name -> (numpy dtype,
    shape); ``None`` is a ragged length (the sum over the shard's samples)."""
    return {r.name: (r.dtype, tuple(n if d == "samples" else None if d == "ragged" else int(d) for d in r.shape))
            for r in table.values()}


def image_tensor_name(meta: dict[str, Any]) -> str:
    codec = meta.get("images", {}).get("codec")
    if codec not in ("jpeg", "png"):
        raise DatasetError(f"index.json: meta.images.codec is {codec!r}, expected 'jpeg' or 'png'")
    return f"images_{codec}"


def read_index(root: Path) -> tuple[dict[str, Any], Layout, list[ShardEntry]]:
    """Reads and checks ``index.json``; its checked tensor table is ``index["tensor_table"]``
    (name -> :class:`TensorRow`)."""
    path = root / "index.json"
    try:
        index = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: not found (is {root} a bevloc-host dataset folder?)") from None
    except (OSError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: unreadable ({e})") from None
    if index.get("format") != "bevloc-dataset":
        raise DatasetError(f"{path}: format is {index.get('format')!r}, expected 'bevloc-dataset'")
    versions = (index.get("format_version"), index.get("shard_format_version"))
    if versions != (INDEX_FORMAT_VERSION, SHARD_FORMAT_VERSION):
        raise DatasetError(f"{path}: unsupported format version {versions[0]}/{versions[1]}, expected "
                           f"{INDEX_FORMAT_VERSION}/{SHARD_FORMAT_VERSION} (rewrite it with this bevloc-host dataset)")
    try:
        lay = Layout(**{k: int(v) for k, v in index["meta"]["layout"].items()})
        shards = [ShardEntry(s["file"], int(s["first_sample"]), int(s["samples"]), int(s["bytes"]))
                  for s in index["shards"]]
        image_tensor_name(index["meta"])
        index["meta"]["perturbation"]["longitudinal_m"]
    except (KeyError, TypeError) as e:
        raise DatasetError(f"{path}: malformed index ({type(e).__name__}: {e})") from None
    index["tensor_table"] = parse_tensor_table(path, index.get("tensors"), lay)
    image_tensor = image_tensor_name(index["meta"])
    if image_tensor not in index["tensor_table"]:
        raise DatasetError(f"{path}: tensors has no {image_tensor} (meta.images.codec)")
    if sum(s.samples for s in shards) != index.get("count"):
        raise DatasetError(f"{path}: shard sample counts do not add up to count {index.get('count')}")
    starts = [s.first_sample for s in shards]
    if starts != sorted(starts):
        raise DatasetError(f"{path}: shards not in sample order")
    return index, lay, shards


# ---- SE(2) and SO(3) helpers ---------------------------------------------------------------

def se2_inverse(p: tuple[float, float, float]) -> tuple[float, float, float]:
    """The inverse of the isometry (x, y, yaw)."""
    x, y, a = p
    c, s = math.cos(a), math.sin(a)
    return (-(c * x + s * y), s * x - c * y, -a)


def se2_compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """a * b."""
    c, s = math.cos(a[2]), math.sin(a[2])
    yaw = (a[2] + b[2] + math.pi) % (2 * math.pi) - math.pi
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], yaw)


def quat_to_matrix(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(qx, qy, qz, qw) unit quaternions [..., 4] to rotation matrices [..., 3, 3]."""
    x, y, z, w = (q[..., i] for i in range(4))
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quat(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices [..., 3, 3] to (qx, qy, qz, qw) with qw >= 0 (Shepperd's method)."""
    flat = r.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        if tr > 0:
            s = math.sqrt(tr + 1.0) * 2
            q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
            q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
        elif m[1, 1] > m[2, 2]:
            s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
            q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
        else:
            s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
            q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
        qa = np.array(q)
        out[i] = qa if qa[3] >= 0 else -qa
    return out.reshape(*r.shape[:-2], 4)


_M = np.diag([1.0, -1.0, 1.0])  # vehicle y negated
_F = np.diag([-1.0, 1.0, 1.0])  # image x flipped


def mirror_extrinsics(vfc: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mirrors ``vehicle_from_camera`` rows [..., 7] (t, q): (R, t) -> (M R F, M t)."""
    r = _M @ quat_to_matrix(vfc[..., 3:]) @ _F
    out = np.empty_like(vfc)
    out[..., :3] = vfc[..., :3] * np.array([1.0, -1.0, 1.0])
    out[..., 3:] = matrix_to_quat(r)
    return out


def mirror_permutation(meta: dict[str, Any]) -> list[int] | None:
    """Camera slot -> the camera whose mirrored image fills it, or None where the rig does not
    allow the mirror (``meta.mirror.allowed``)."""
    mirror = meta.get("mirror") or {}
    if not mirror.get("allowed"):
        return None
    names = [c["name"] for c in meta["cameras"]]
    perm = list(range(len(names)))
    for a, b in mirror["pairs"]:
        ia, ib = names.index(a), names.index(b)
        perm[ia], perm[ib] = ib, ia
    return perm


# ---- The reader -----------------------------------------------------------------------------

def decode_image(data: bytes | NDArray[np.uint8]) -> NDArray[np.uint8]:
    """One compressed camera image to RGB u8 [H, W, 3] (Pillow)."""
    from PIL import Image

    with Image.open(io.BytesIO(bytes(data))) as im:
        return np.asarray(im.convert("RGB"))


class DatasetReader:
    """A dataset folder, sample by sample, numpy only.

    ``item(i, key)`` is one (sample, deviation) pair as numpy arrays: ``images`` u8
    [C, H, W, 3]; ``map`` f32 [32, 128, 8]; ``element_mask`` f32 [32]; ``vector_mask`` f32
    [32, 128]; ``target`` f32 [3] (``init_from_true``: x m, y m, yaw rad); ``has_cue`` u8 [];
    ``bev_truth`` u8 [Hb, Wb]; ``vehicle_from_camera`` f64 [C, 7]; ``intrinsics`` f64 [C, 4];
    ``sample_index`` i64 []; ``perturbation`` i64 [] (the key); ``mirrored`` u8 [].
    """

    def __init__(self, root: str | Path, mode: Mode | Literal["auto"] = "auto", seed: int = 0,
                 scale: float = 1.0, mirror: bool = False, fixed_count: int = 1,
                 fixed_seed: int = DEFAULT_FIXED_SEED, encoder: Encoder | None = None,
                 expect_cams: int | None = None, expect_image_hw: tuple[int, int] | None = None) -> None:
        self.root = Path(root)
        self.index, self.layout, self.shards = read_index(self.root)
        self.meta: dict[str, Any] = self.index["meta"]
        lay = self.layout
        if expect_cams is not None and lay.n_cams != expect_cams:
            raise DatasetError(f"{self.root}: {lay.n_cams} cameras, the model expects {expect_cams}")
        if expect_image_hw is not None and (lay.image_h, lay.image_w) != expect_image_hw:
            raise DatasetError(f"{self.root}: images {lay.image_h}x{lay.image_w}, "
                               f"the model expects {expect_image_hw[0]}x{expect_image_hw[1]}")
        if mode == "auto":
            mode = "stored" if lay.perturbations > 0 else "fresh"
        if mode == "stored" and lay.perturbations == 0:
            raise DatasetError(f"{self.root}: no stored perturbations (K = 0); use mode 'fresh' or 'fixed'")
        if mode not in ("fresh", "fixed", "stored"):
            raise DatasetError(f"unknown deviation mode {mode!r}")
        if not (0.0 <= scale <= 1.0):
            raise DatasetError(f"deviation scale {scale} outside [0, 1] (the margin map holds only the index's bounds)")
        if fixed_count < 1:
            raise DatasetError(f"fixed_count {fixed_count} must be >= 1")
        self.mode: Mode = mode
        self.seed, self.scale, self.fixed_count, self.fixed_seed = seed, scale, fixed_count, fixed_seed
        self.mirror_perm = mirror_permutation(self.meta)
        if mirror and self.mirror_perm is None:
            reason = (self.meta.get("mirror") or {}).get("reason", "no mirror check in index.json")
            raise DatasetError(f"{self.root}: the rig does not allow mirror augmentation ({reason})")
        if mirror and mode != "fresh":
            raise DatasetError("mirror augmentation is for fresh deviations only")
        self.mirror = mirror
        p = self.meta["perturbation"]
        self.bounds = (float(p["longitudinal_m"]), float(p["lateral_m"]), float(p["yaw_rad"]))
        self.image_tensor = image_tensor_name(self.meta)
        self.count = int(self.index["count"])
        self._starts = np.array([s.first_sample for s in self.shards], dtype=np.int64)
        self._handles: dict[int, Any] = {}
        self._offsets: dict[int, tuple[NDArray[np.int64], NDArray[np.int64], tuple[int, int, int]]] = {}
        self._encoder = encoder

    # -- bookkeeping --

    @property
    def k(self) -> int:
        """Deviation keys per sample: K stored, ``fixed_count``, or 0 for fresh (any key)."""
        return {"stored": self.layout.perturbations, "fixed": self.fixed_count, "fresh": 0}[self.mode]

    def __len__(self) -> int:
        return self.count

    def __getstate__(self) -> dict[str, Any]:
        # Open file handles do not pickle; each worker reopens lazily.
        state = self.__dict__.copy()
        state["_handles"] = {}
        return state

    def encoder(self) -> Encoder:
        if self._encoder is None:
            from .map_encode import reframe_and_encode

            self._encoder = reframe_and_encode
        return self._encoder

    def locate(self, i: int) -> tuple[int, int]:
        """Global sample index -> (shard number, row in shard)."""
        if not 0 <= i < self.count:
            raise IndexError(f"sample {i} out of range [0, {self.count})")
        s = int(np.searchsorted(self._starts, i, side="right") - 1)
        return s, i - self.shards[s].first_sample

    def open(self, s: int) -> Any:
        """Shard ``s``'s safetensors handle, checked the first time."""
        h = self._handles.get(s)
        if h is not None:
            return h
        entry = self.shards[s]
        path = self.root / entry.file
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            raise DatasetError(f"{path}: shard file missing (index.json lists it)") from None
        if size != entry.bytes:
            raise DatasetError(f"{path}: {size} bytes, index.json says {entry.bytes} (truncated or overwritten)")
        try:
            h = safe_open(str(path), framework="numpy")
        except Exception as e:  # safetensors raises its own error types for bad headers
            raise DatasetError(f"{path}: unreadable shard ({type(e).__name__}: {e})") from None
        keys = set(h.keys())
        spec = expected_tensors(entry.samples, self.index["tensor_table"])
        lengths: dict[str, int] = {}
        for name, (dtype, shape) in spec.items():
            if name not in keys:
                raise DatasetError(f"{entry.file}: tensor '{name}' missing")
            sl = h.get_slice(name)
            got_dtype = _DTYPES.get(sl.get_dtype())
            if got_dtype is not dtype:
                raise DatasetError(f"{entry.file}:{name}: dtype {sl.get_dtype()}, expected {np.dtype(dtype)}")
            got = tuple(sl.get_shape())
            if len(got) != len(shape) or any(w is not None and g != w for g, w in zip(got, shape)):
                want = tuple("*" if w is None else w for w in shape)
                raise DatasetError(f"{entry.file}:{name}: shape {got}, expected {want}")
            lengths[name] = got[0]
        image_offsets = np.array(h.get_tensor("image_offsets"))
        lm_offsets = np.array(h.get_tensor("lm_offsets"))
        totals = (lengths["lm_elements"], lengths["lm_runs"], lengths["lm_points"])
        check_offsets(entry.file, image_offsets, lm_offsets, lengths[self.image_tensor], totals)
        self._handles[s] = h
        self._offsets[s] = (image_offsets, lm_offsets, totals)
        return h

    # -- per-sample reads --

    def rows(self, i: int, names: tuple[str, ...]) -> dict[str, NDArray[Any]]:
        """Raw numpy rows of sample ``i`` of fixed-shape tensors (stored ones: all K)."""
        s, row = self.locate(i)
        h = self.open(s)
        out = {}
        for n in names:
            if n in STORED and self.layout.perturbations == 0:
                raise DatasetError(f"{self.shards[s].file}: no stored perturbations, so no '{n}'")
            out[n] = np.array(h.get_slice(n)[row : row + 1][0])
        return out

    def encoded_images(self, i: int) -> list[bytes]:
        """Sample ``i``'s compressed camera images, rig order."""
        s, row = self.locate(i)
        h = self.open(s)
        offsets = self._offsets[s][0][row]
        blob = h.get_slice(self.image_tensor)
        return [bytes(np.asarray(blob[int(o) : int(o) + int(n)])) for o, n in offsets]

    def images(self, i: int) -> NDArray[np.uint8]:
        """Sample ``i``'s decoded images, u8 [C, H, W, 3]."""
        lay = self.layout
        out = np.stack([decode_image(b) for b in self.encoded_images(i)])
        if out.shape != (lay.n_cams, lay.image_h, lay.image_w, 3):
            raise DatasetError(f"{self.shards[self.locate(i)[0]].file}: sample {i} images decode to "
                               f"{out.shape}, expected {(lay.n_cams, lay.image_h, lay.image_w, 3)}")
        return out

    def margin_map(self, i: int) -> MarginMap:
        """Sample ``i``'s map around the true pose (O(1): three slices)."""
        s, row = self.locate(i)
        h = self.open(s)
        _, lm, totals = self._offsets[s]
        ends = lm[row + 1] if row + 1 < len(lm) else np.array(totals)
        (e0, r0, p0), (e1, r1, p1) = lm[row], ends
        return MarginMap(np.array(h.get_slice("lm_elements")[int(e0) : int(e1)]),
                         np.array(h.get_slice("lm_runs")[int(r0) : int(r1)]),
                         np.array(h.get_slice("lm_points")[int(p0) : int(p1)]))

    # -- deviations --

    def deviation(self, i: int, key: int) -> tuple[tuple[float, float, float], bool]:
        """``delta_init`` (dx, dy, dyaw) of item (i, key) and whether it is mirrored."""
        if self.mode == "fixed":
            if not 0 <= key < self.fixed_count:
                raise IndexError(f"fixed deviation {key} out of range [0, {self.fixed_count})")
            g = np.random.default_rng([self.fixed_seed, key, i, FIXED_TAG])
            scale = 1.0
        elif self.mode == "fresh":
            if key < 0:
                raise IndexError(f"deviation key {key} must be >= 0")
            g = np.random.default_rng([self.seed, key, i, FRESH_TAG])
            scale = self.scale
        else:
            raise DatasetError("stored deviations are read, not drawn")
        lon, lat, yaw = (b * scale for b in self.bounds)
        d = (float(g.uniform(-lon, lon)), float(g.uniform(-lat, lat)), float(g.uniform(-yaw, yaw)))
        mirrored = bool(self.mirror and g.random() < 0.5)
        if mirrored:
            d = (d[0], -d[1], -d[2])
        return d, mirrored

    def item(self, i: int, key: int) -> dict[str, NDArray[Any]]:
        """One (sample, deviation) pair (see the class docstring)."""
        i, key = int(i), int(key)
        fixed = self.rows(i, ("bev_truth", "vehicle_from_camera", "intrinsics"))
        out: dict[str, NDArray[Any]] = {}
        if self.mode == "stored":
            if not 0 <= key < self.layout.perturbations:
                raise IndexError(f"perturbation {key} out of range [0, {self.layout.perturbations})")
            st = self.rows(i, tuple(STORED))
            out.update({n: st[n][key] for n in ("map", "element_mask", "vector_mask", "target", "has_cue")})
            mirrored = False
            images = self.images(i)
        else:
            delta, mirrored = self.deviation(i, key)
            mm = self.margin_map(i)
            images = self.images(i)
            if mirrored:
                mm = MarginMap(mm.elements, mm.runs, mm.points * np.array([1.0, -1.0], np.float32))
            target = se2_inverse(delta)
            enc = self.encoder()(mm.elements, mm.runs, mm.points, target)
            out.update({"map": np.asarray(enc.data, np.float32),
                        "element_mask": np.asarray(enc.element_mask, np.float32),
                        "vector_mask": np.asarray(enc.vector_mask, np.float32),
                        "target": np.array(target, np.float32),
                        "has_cue": np.array(int(bool(enc.has_cue)), np.uint8)})
        vfc, intr, bev = fixed["vehicle_from_camera"], fixed["intrinsics"], fixed["bev_truth"]
        if mirrored:
            assert self.mirror_perm is not None
            perm = self.mirror_perm
            images = np.ascontiguousarray(images[perm, :, ::-1])
            vfc = mirror_extrinsics(vfc[perm])
            intr = intr[perm].copy()
            intr[:, 2] = self.layout.image_w - 1 - intr[:, 2]
            bev = np.ascontiguousarray(bev[:, ::-1])
        out.update({"images": images, "bev_truth": bev, "vehicle_from_camera": vfc, "intrinsics": intr,
                    "sample_index": np.array(i, np.int64), "perturbation": np.array(key, np.int64),
                    "mirrored": np.array(int(mirrored), np.uint8)})
        return out


def check_offsets(file: str, image_offsets: NDArray[np.int64], lm_offsets: NDArray[np.int64], blob_len: int,
                  totals: tuple[int, int, int]) -> None:
    """Image offsets contiguous within the blob; margin map offsets monotone within their
    tensors (the first row at 0)."""
    flat = image_offsets.reshape(-1, 2)
    if flat.size:
        starts, lens = flat[:, 0], flat[:, 1]
        ok = (starts[0] == 0 and bool(np.all(lens > 0)) and bool(np.all(starts[1:] == starts[:-1] + lens[:-1]))
              and int(starts[-1] + lens[-1]) == blob_len)
        if not ok:
            raise DatasetError(f"{file}:image_offsets: not contiguous, empty or past the blob of {blob_len} bytes")
    if len(lm_offsets):
        if np.any(lm_offsets[0] != 0):
            raise DatasetError(f"{file}:lm_offsets: first row {lm_offsets[0].tolist()}, expected [0, 0, 0]")
        full = np.vstack([lm_offsets, np.array(totals, np.int64)[None]])
        if np.any(np.diff(full, axis=0) < 0):
            raise DatasetError(f"{file}:lm_offsets: not monotone or past the lm_* tensors {totals}")
