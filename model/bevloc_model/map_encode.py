"""Re-frame and encode a stored margin map per training sample, exactly as bevloc-map does.

A training shard stores, per sample, the local map around the TRUE pose in a box with a margin
(`CompiledMap::query_margin` with `margin_range`, in the ragged layout below). For every use
the data loader draws a fresh initial-pose deviation and calls `reframe_and_encode`, which
mirrors, in numpy only (no torch):

- `runtime/map-core/src/query/reframe.rs`, `LocalMap::reframe`: the points move into the initial
  vehicle frame (f64) and are clipped to the range with the query's own rules from
  `runtime/map-core/src/query.rs`: `transform_fn`, `clip_piece` (points, rings walked from their
  first vertex outside the box, chains), `clip_chain`, `clip_segment` (Liang-Barsky on the
  closed box, f64), `RunWriter` (cast to f32, consecutive duplicates merged, a chain run of one
  point dropped) and `ElementSink` (element order kept, an element with no run left out);
- `runtime/map-core/src/encode.rs`, `encode`: tiers, the sort key (tier, floor(distance / 1 cm), id,
  index), `next_kept` simplification (5 cm), `run_vectors` resampling (<= 1 m), `TensorWriter`
  slots (32 x 128, splitting into the next slot), flags and masks, all in f32 as there;
- `LocalMap::has_longitudinal_cue` (`has_cue`).

The f64 / f32 steps are the Rust ones, operation by operation (numpy does not fuse multiply and
add, and `math.sin` / `math.cos` are the same libm calls as Rust's `sin_cos`), so the result
equals Rust's bit for bit in practice; `model/tests/test_map_encode.py` checks it against
golden cases written by `runtime/map/tests/map_encode_golden.rs`.

Convention: `delta_init` = the initial pose in the true vehicle frame (dx forward, dy left,
dyaw CCW radians), `world_from_init = world_from_true * delta_init`; the re-frame takes
`init_from_true = delta_init^-1` as (x, y, yaw) (`init_from_true_of`).

Ragged layout of one local map (`runtime/map-core/src/query/ragged.rs`):
- `elements`: int64 [E, 6] = (id, class 0..4 boundary/divider/stop_line/crossing/pole,
  shape 0 point / 1 polyline / 2 polygon, dash 0 solid / 1 mapped / 2 unmapped, first_run,
  run_count), `first_run` indexing `runs`;
- `runs`: int64 [R, 4] = (first_point, point_count, start_is_real 0/1, end_is_real 0/1),
  `first_point` indexing `points`;
- `points`: float32 [P, 2] = vehicle-frame x forward, y left, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# The map tensor's shape: bevloc-core's MAP_ELEMENTS, MAP_VECTORS, MAP_ATTRS on the Rust side
# (core/src/limits.rs). Python's one copy: the dataset reader and the manifest take it from
# here, and the Rust side checks both contracts (index.json `tensors`, manifest `map_tensor`).
MAX_ELEMENTS = 32
MAX_VECTORS = 128
ATTRS = 8
#: The attributes of one vector, by index (docs/formats/map-tensor.md; encode.rs).
ATTRIBUTES = ("x_start", "y_start", "x_end", "y_end", "shape", "class", "start_is_real", "end_is_real")
# encode.rs
MAX_VECTOR_LENGTH_M = np.float32(1.0)
BEND_TOLERANCE_M = np.float32(0.05)
DISTANCE_KEY_STEP_M = np.float32(0.01)
MAX_MERGED_VERTICES = 64
# query.rs
MAX_QUERY_ELEMENTS = 256
MAX_QUERY_RUNS = 1024
MAX_QUERY_POINTS = 8192

CLASS_STOP_LINE, CLASS_CROSSING, CLASS_POLE = 2, 3, 4
SHAPE_POINT, SHAPE_POLYLINE, SHAPE_POLYGON = 0, 1, 2

_F32_0 = np.float32(0.0)
_F32_1 = np.float32(1.0)
_F32_EPS_LEN = np.float32(1e-6)
_F32_SLACK = np.float32(1e-4)


class MapEncodeError(ValueError):
    """Arrays that do not form a local map; the message names array, row and field."""


@dataclass(frozen=True)
class BevRange:
    """The BEV box in the vehicle frame, metres: x in [x_min_m, x_max_m), y in [y_min_m, y_max_m)."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    def is_valid(self) -> bool:
        v = (self.x_min_m, self.x_max_m, self.y_min_m, self.y_max_m)
        return all(math.isfinite(x) for x in v) and self.x_min_m < self.x_max_m and self.y_min_m < self.y_max_m


PAPER = BevRange(-30.0, 30.0, -15.0, 15.0)


@dataclass
class LocalMapArrays:
    """One local map in the ragged layout (module docstring)."""

    elements: np.ndarray  # int64 [E, 6]
    runs: np.ndarray  # int64 [R, 4]
    points: np.ndarray  # float32 [P, 2]


@dataclass
class EncodedMap:
    """The map tensor of `bevloc_map::encode` and what was left out.

    `stats` holds the `EncodeStats` counters of encode.rs (elements_in, elements_written,
    elements_dropped, elements_split, elements_partial, slots_used, vectors_written,
    vectors_dropped, cue_elements_in, cue_elements_written) and the re-frame's counts
    (reframe_elements, reframe_runs, reframe_points, reframe_elements_dropped).
    """

    data: np.ndarray  # float32 [32, 128, 8]
    element_mask: np.ndarray  # float32 [32]
    vector_mask: np.ndarray  # float32 [32, 128]
    has_cue: bool
    stats: dict[str, int] = field(default_factory=dict)


def init_from_true_of(dx: float, dy: float, dyaw: float) -> tuple[float, float, float]:
    """`delta_init^-1` as (x, y, yaw), with nalgebra's `Isometry2::inverse` arithmetic."""
    c, s = math.cos(dyaw), math.sin(dyaw)
    # R^-1 (-t), R^-1 = (c, -s): (c * -dx - (-s) * -dy, (-s) * -dx + c * -dy).
    return (c * -dx - s * dy, s * dx + c * -dy, -dyaw)


def _ragged_ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenation of arange(s, s + c) for each (s, c)."""
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offsets = np.cumsum(counts) - counts
    return np.arange(total, dtype=np.int64) - np.repeat(offsets - starts, counts)


def validate(local: LocalMapArrays) -> None:
    """Checks dtypes, shapes, codes, flags and index ranges; raises `MapEncodeError`."""
    e, r, p = local.elements, local.runs, local.points
    for name, a, cols, kind in (("elements", e, 6, "i"), ("runs", r, 4, "i"), ("points", p, 2, "f")):
        if not isinstance(a, np.ndarray) or a.ndim != 2 or a.shape[1] != cols or a.dtype.kind != kind:
            shape = getattr(a, "shape", None)
            dtype = getattr(a, "dtype", None)
            raise MapEncodeError(f"{name}: expected a [N, {cols}] {'int' if kind == 'i' else 'float'} array, got {shape} {dtype}")
    checks = (
        ("elements", e, 1, "class", 0, 4),
        ("elements", e, 2, "shape", 0, 2),
        ("elements", e, 3, "dash", 0, 2),
        ("runs", r, 2, "start_is_real", 0, 1),
        ("runs", r, 3, "end_is_real", 0, 1),
    )
    for name, a, col, fname, lo, hi in checks:
        bad = np.flatnonzero((a[:, col] < lo) | (a[:, col] > hi))
        if bad.size:
            raise MapEncodeError(f"{name}[{bad[0]}].{fname} = {a[bad[0], col]} is not in {lo}..{hi}")
    for name, a, target, n in (("elements", e, "runs", len(r)), ("runs", r, "points", len(p))):
        first, count = a[:, -2 if name == "elements" else 0], a[:, -1 if name == "elements" else 1]
        bad = np.flatnonzero((first < 0) | (count < 0) | (first + count > n))
        if bad.size:
            i = bad[0]
            raise MapEncodeError(f"{name}[{i}] names {target}[{first[i]}..{first[i]}+{count[i]}], but {target} has {n} rows")
    empty = np.flatnonzero(r[:, 1] == 0)
    if empty.size:
        raise MapEncodeError(f"runs[{empty[0]}] has no point")
    bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
    if bad.size:
        raise MapEncodeError(f"points[{bad[0]}] is not finite: {p[bad[0]].tolist()}")


def _clip_segments(
    ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray, rng: BevRange
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """query.rs `clip_segment` on many segments: (inside, t0, t1), f64."""
    dx, dy = bx - ax, by - ay
    n = len(ax)
    t0, t1 = np.zeros(n), np.ones(n)
    reject = np.zeros(n, dtype=bool)
    for p, q in ((-dx, ax - rng.x_min_m), (dx, rng.x_max_m - ax), (-dy, ay - rng.y_min_m), (dy, rng.y_max_m - ay)):
        zero = p == 0.0
        reject |= zero & (q < 0.0)
        t = np.divide(q, p, out=np.zeros(n), where=~zero)
        t0 = np.where(~zero & (p < 0.0), np.maximum(t0, t), t0)
        t1 = np.where(~zero & (p > 0.0), np.minimum(t1, t), t1)
    zero_length = (dx == 0.0) & (dy == 0.0)
    inside = ~reject & (t0 <= t1) & ((t0 < t1) | zero_length)
    return inside, t0, t1


def reframe(
    local: LocalMapArrays,
    init_from_true: tuple[float, float, float],
    rng: BevRange = PAPER,
    *,
    check: bool = True,
) -> tuple[LocalMapArrays, dict[str, int]]:
    """`LocalMap::reframe(init_from_true, rng)`: the map in the new frame, contiguous ragged.

    `init_from_true` = (x, y, yaw) of the isometry (`init_from_true_of(dx, dy, dyaw)`)."""
    tx, ty, yaw = (float(v) for v in init_from_true)
    if not (math.isfinite(tx) and math.isfinite(ty) and math.isfinite(yaw)):
        raise MapEncodeError(f"init_from_true is not finite: {init_from_true}")
    # nalgebra's UnitComplex::new(yaw): (cos, sin) from libm, as math.cos / math.sin.
    return reframe_cs(local, (tx, ty, math.cos(yaw), math.sin(yaw)), rng, check=check)


def reframe_cs(
    local: LocalMapArrays,
    init_from_true_cs: tuple[float, float, float, float],
    rng: BevRange = PAPER,
    *,
    check: bool = True,
) -> tuple[LocalMapArrays, dict[str, int]]:
    """`reframe` with the rotation given as (x, y, cos, sin) (the isometry's complex number)."""
    if check:
        validate(local)
    tx, ty, c, s = (float(v) for v in init_from_true_cs)
    if not all(math.isfinite(v) for v in (tx, ty, c, s)):
        raise MapEncodeError(f"init_from_true is not finite: {init_from_true_cs}")
    if not rng.is_valid():
        raise MapEncodeError(f"BEV range {rng} is empty or not finite")
    el, ru, pts = local.elements, local.runs, local.points

    # Runs in element order, points in run order (any in-bounds layout is accepted).
    run_ids = _ragged_ranges(el[:, 4], el[:, 5])
    run_elem = np.repeat(np.arange(len(el)), el[:, 5])
    r_first, r_count = ru[run_ids, 0], ru[run_ids, 1]
    r_start_real, r_end_real = ru[run_ids, 2] == 1, ru[run_ids, 3] == 1
    pt_ids = _ragged_ranges(r_first, r_count)
    n_runs, n_pos = len(run_ids), len(pt_ids)
    pos_run = np.repeat(np.arange(n_runs), r_count)
    r_pos0 = np.cumsum(r_count) - r_count  # first position of each run

    p64 = pts[pt_ids].astype(np.float64)
    px, py = p64[:, 0], p64[:, 1]
    gx = c * px - s * py + tx
    gy = s * px + c * py + ty

    shape = el[run_elem, 2]
    is_point = (shape == SHAPE_POINT) | (r_count == 1)
    last_pos = r_pos0 + r_count - 1
    p32 = pts[pt_ids]
    closed = (r_count > 3) & (p32[r_pos0] == p32[last_pos]).all(axis=1)
    is_ring = (shape == SHAPE_POLYGON) & ~is_point & closed
    start_real = r_start_real & ~is_ring
    end_real = r_end_real & ~is_ring

    # Rings are walked from their first vertex outside the box: permute within the run.
    seq = np.arange(n_pos)
    for r in np.flatnonzero(is_ring):
        p0, m = int(r_pos0[r]), int(r_count[r]) - 1
        vx, vy = gx[p0 : p0 + m], gy[p0 : p0 + m]
        outside = ~((vx >= rng.x_min_m) & (vx <= rng.x_max_m) & (vy >= rng.y_min_m) & (vy <= rng.y_max_m))
        k = int(np.argmax(outside)) if outside.any() else 0
        seq[p0 : p0 + m + 1] = p0 + (k + np.arange(m + 1)) % m
    vx, vy = gx[seq], gy[seq]

    # Segments in walk order: (j, j + 1) inside a chain, (j, j) for each vertex of a point run.
    pt_of_pos = is_point[pos_run]
    nxt_same = np.zeros(n_pos, dtype=bool)
    if n_pos > 1:
        nxt_same[:-1] = pos_run[1:] == pos_run[:-1]
    seg_a = np.flatnonzero(pt_of_pos | nxt_same)
    seg_pt = pt_of_pos[seg_a]
    seg_b = np.where(seg_pt, seg_a, seg_a + 1)
    seg_run = pos_run[seg_a]
    ax, ay, bx, by = vx[seg_a], vy[seg_a], vx[seg_b], vy[seg_b]
    inside, t0, t1 = _clip_segments(ax, ay, bx, by, rng)

    first_in_chain = seg_a == r_pos0[seg_run]
    last_in_chain = seg_b == last_pos[seg_run]
    n_seg = len(seg_a)
    prev_open = np.zeros(n_seg, dtype=bool)
    if n_seg > 1:
        prev_open[1:] = (
            (seg_run[1:] == seg_run[:-1]) & ~seg_pt[1:] & inside[:-1] & (t1[:-1] == 1.0)
        )
    begin = inside & (seg_pt | ~prev_open | (t0 > 0.0))

    # Emitted points: [start if a run begins here] + end, for each segment inside.
    kept = np.flatnonzero(inside)
    k_begin, k_pt = begin[kept], seg_pt[kept]
    dxk, dyk = (bx - ax)[kept], (by - ay)[kept]
    axk, ayk, bxk, byk, t0k, t1k = ax[kept], ay[kept], bx[kept], by[kept], t0[kept], t1[kept]
    sx = np.where(t0k == 0.0, axk, axk + dxk * t0k)
    sy = np.where(t0k == 0.0, ayk, ayk + dyk * t0k)
    ex = np.where(t1k == 1.0, bxk, axk + dxk * t1k)
    ey = np.where(t1k == 1.0, byk, ayk + dyk * t1k)
    ex = np.where(k_pt, axk, ex)
    ey = np.where(k_pt, ayk, ey)
    with_start = k_begin & ~k_pt
    n_emit = 1 + with_start.astype(np.int64)
    emit_seg = np.repeat(np.arange(len(kept)), n_emit)
    is_start_pt = np.zeros(len(emit_seg), dtype=bool)
    first_emit = np.cumsum(n_emit) - n_emit
    is_start_pt[first_emit[with_start]] = True
    out_x = np.where(is_start_pt, sx[emit_seg], ex[emit_seg])
    out_y = np.where(is_start_pt, sy[emit_seg], ey[emit_seg])
    out_run_of_seg = np.cumsum(k_begin) - 1
    emit_run = out_run_of_seg[emit_seg]
    q = np.stack([out_x, out_y], axis=1).astype(np.float32)

    # RunWriter: consecutive equal f32 points of a run merge.
    keep = np.ones(len(q), dtype=bool)
    if len(q) > 1:
        keep[1:] = (emit_run[1:] != emit_run[:-1]) | (q[1:] != q[:-1]).any(axis=1)
    q, emit_run = q[keep], emit_run[keep]

    # Per output run: source run, flags, point count, minimum points.
    begin_segs = kept[k_begin]
    n_out = len(begin_segs)
    o_src = seg_run[begin_segs]
    o_pt = seg_pt[begin_segs]
    o_start = np.where(
        o_pt, start_real[o_src], start_real[o_src] & first_in_chain[begin_segs] & (t0[begin_segs] == 0.0)
    )
    k_run = out_run_of_seg  # nondecreasing over the kept segments, each run has one or more
    last_seg_of_run = kept[np.flatnonzero(np.r_[k_run[1:] != k_run[:-1], True])] if n_out else kept[:0]
    o_end = np.where(o_pt, end_real[o_src], end_real[o_src] & last_in_chain[last_seg_of_run] & (t1[last_seg_of_run] == 1.0))
    o_count = np.bincount(emit_run, minlength=n_out).astype(np.int64)
    o_ok = o_count >= np.where(o_pt, 1, 2)
    pt_ok = o_ok[emit_run]
    q, emit_run = q[pt_ok], emit_run[pt_ok]
    o_src, o_start, o_end, o_count = o_src[o_ok], o_start[o_ok], o_end[o_ok], o_count[o_ok]
    o_elem = run_elem[o_src]

    # ElementSink: elements with runs, in order; whole elements beyond the pools are dropped.
    e_runs = np.bincount(o_elem, minlength=len(el)).astype(np.int64)
    e_points = np.bincount(o_elem, weights=o_count, minlength=len(el)).astype(np.int64)
    present = np.flatnonzero(e_runs > 0)
    dropped = 0
    if len(present) > MAX_QUERY_ELEMENTS or o_count.sum() > MAX_QUERY_POINTS or len(o_src) > MAX_QUERY_RUNS:
        fit: list[int] = []
        n_r, n_p = 0, 0
        for e in present:
            if len(fit) < MAX_QUERY_ELEMENTS and n_r + e_runs[e] <= MAX_QUERY_RUNS and n_p + e_points[e] <= MAX_QUERY_POINTS:
                fit.append(int(e))
                n_r += int(e_runs[e])
                n_p += int(e_points[e])
            else:
                dropped += 1
        fit_mask = np.zeros(len(el), dtype=bool)
        fit_mask[np.asarray(fit, dtype=np.int64)] = True
        run_keep = fit_mask[o_elem]
        q = q[run_keep[emit_run]]
        o_start, o_end, o_count, o_elem = o_start[run_keep], o_end[run_keep], o_count[run_keep], o_elem[run_keep]
        present = np.asarray(fit, dtype=np.int64)

    n_e = len(present)
    out_el = np.zeros((n_e, 6), dtype=np.int64)
    out_el[:, :4] = el[present, :4]
    counts = np.bincount(o_elem, minlength=len(el))[present]
    out_el[:, 5] = counts
    out_el[:, 4] = np.cumsum(counts) - counts
    out_runs = np.zeros((len(o_count), 4), dtype=np.int64)
    out_runs[:, 1] = o_count
    out_runs[:, 0] = np.cumsum(o_count) - o_count
    out_runs[:, 2] = o_start
    out_runs[:, 3] = o_end
    stats = {
        "reframe_elements": n_e,
        "reframe_runs": len(o_count),
        "reframe_points": len(q),
        "reframe_elements_dropped": dropped,
    }
    return LocalMapArrays(out_el, out_runs, np.ascontiguousarray(q, dtype=np.float32)), stats


def has_longitudinal_cue(local: LocalMapArrays) -> bool:
    """`LocalMap::has_longitudinal_cue`: a stop line, crossing or pole, or any real run end."""
    cls = local.elements[:, 1]
    by_class = bool((cls >= CLASS_STOP_LINE).any())  # stop line, crossing, pole: classes 2..4
    return by_class or bool((local.runs[:, 2:4] == 1).any())


def _dist_to_segment(
    px: np.ndarray, py: np.ndarray, ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray
) -> np.ndarray:
    """encode.rs `distance_to_segment`, f32 elementwise."""
    dx, dy = bx - ax, by - ay
    len2 = dx * dx + dy * dy
    pos = len2 > _F32_0
    num = (px - ax) * dx + (py - ay) * dy
    t = np.divide(num, len2, out=np.zeros_like(num), where=pos)
    t = np.where(pos, np.clip(t, _F32_0, _F32_1), _F32_0).astype(np.float32)
    return np.hypot(px - ax - dx * t, py - ay - dy * t)


def _next_kept(x: np.ndarray, y: np.ndarray, anchors: np.ndarray, run_end: np.ndarray) -> np.ndarray:
    """encode.rs `next_kept` for every anchor at once (level by level); run_end exclusive."""
    nxt = anchors + 1
    active = np.flatnonzero(anchors + 2 < run_end)
    level = 1
    while active.size and level < MAX_MERGED_VERTICES:
        a = anchors[active]
        b = a + level + 1
        q = a[:, None] + np.arange(1, level + 1)[None, :]
        d = _dist_to_segment(x[q], y[q], x[a][:, None], y[a][:, None], x[b][:, None], y[b][:, None])
        ok = (d <= BEND_TOLERANCE_M).all(axis=1)
        nxt[active[ok]] = b[ok]
        level += 1
        still = ok & (a + level + 1 < run_end[active])
        active = active[still]
    return nxt


def encode(local: LocalMapArrays, rng: BevRange = PAPER, *, check: bool = True) -> EncodedMap:
    """`bevloc_map::encode(local, rng)` (see the module docstring)."""
    if check:
        validate(local)
    el, ru, pts = local.elements, local.runs, local.points
    data = np.zeros((MAX_ELEMENTS, MAX_VECTORS, ATTRS), dtype=np.float32)
    element_mask = np.zeros(MAX_ELEMENTS, dtype=np.float32)
    vector_mask = np.zeros((MAX_ELEMENTS, MAX_VECTORS), dtype=np.float32)
    n_el = len(el)
    stats = dict.fromkeys(
        (
            "elements_in", "elements_written", "elements_dropped", "elements_split", "elements_partial",
            "slots_used", "vectors_written", "vectors_dropped", "cue_elements_in", "cue_elements_written",
        ),
        0,
    )
    stats["elements_in"] = n_el
    if not rng.is_valid():
        raise MapEncodeError(f"BEV range {rng} is empty or not finite")
    cx = np.float32((rng.x_min_m + rng.x_max_m) * 0.5)
    cy = np.float32((rng.y_min_m + rng.y_max_m) * 0.5)
    hx = np.float32((rng.x_max_m - rng.x_min_m) * 0.5)
    hy = np.float32((rng.y_max_m - rng.y_min_m) * 0.5)
    has_cue = has_longitudinal_cue(local)
    if n_el == 0:
        return EncodedMap(data, element_mask, vector_mask, has_cue, stats)

    run_ids = _ragged_ranges(el[:, 4], el[:, 5])
    run_elem = np.repeat(np.arange(n_el), el[:, 5])
    r_count = ru[run_ids, 1]
    r_start, r_end = ru[run_ids, 2] == 1, ru[run_ids, 3] == 1
    pt_ids = _ragged_ranges(ru[run_ids, 0], r_count)
    p = pts[pt_ids].astype(np.float32)
    x, y = p[:, 0], p[:, 1]
    n_runs = len(run_ids)
    r_pos0 = np.cumsum(r_count) - r_count
    r_pos_end = r_pos0 + r_count
    pos_run = np.repeat(np.arange(n_runs), r_count)

    # Sort key: tier (cue first), floor(distance / 1 cm), id, index.
    run_real = r_start | r_end
    cue = el[:, 1] >= CLASS_STOP_LINE  # stop line, crossing, pole
    cue |= np.bincount(run_elem, weights=run_real, minlength=n_el) > 0
    stats["cue_elements_in"] = int(cue.sum())
    seg = np.flatnonzero(np.r_[pos_run[1:] == pos_run[:-1], False]) if len(p) else np.zeros(0, np.int64)
    zero = np.zeros(len(seg), dtype=np.float32)
    seg_d = _dist_to_segment(zero, zero, x[seg], y[seg], x[seg + 1], y[seg + 1])
    run_d = np.full(n_runs, np.inf, dtype=np.float32)
    np.minimum.at(run_d, pos_run[seg], seg_d)
    single = r_count == 1
    run_d[single] = np.hypot(x[r_pos0[single]], y[r_pos0[single]])
    el_d = np.full(n_el, np.inf, dtype=np.float32)
    np.minimum.at(el_d, run_elem, run_d)
    steps_f = np.floor(el_d / DISTANCE_KEY_STEP_M)
    steps = np.where(np.isfinite(steps_f), steps_f, 0).astype(np.int64)
    steps[~np.isfinite(steps_f)] = np.iinfo(np.int64).max
    order = np.lexsort((np.arange(n_el), el[:, 0], steps, (~cue).astype(np.int64)))

    # Slots in order; vectors are computed for the first elements in order only (each written
    # element takes at least one slot), a batch at a time.
    n_vec = np.full(n_el, -1, dtype=np.int64)
    batches: list[tuple[np.ndarray, np.ndarray]] = []  # (vectors, first vector of each element)
    where: dict[int, tuple[int, int]] = {}  # element -> (batch, offset in batch)
    computed = 0
    next_slot = 0
    writes: list[tuple[int, int, int, int]] = []  # (element, batch, offset, count), slot order
    for idx in order.tolist():
        if next_slot >= MAX_ELEMENTS:
            stats["elements_dropped"] += 1
            continue
        if n_vec[idx] < 0:
            batch = order[computed : computed + MAX_ELEMENTS]
            computed += len(batch)
            vecs, counts = _element_vectors(batch, el, run_elem, r_pos0, r_pos_end, r_count, r_start, r_end, pos_run, x, y)
            offsets = np.cumsum(counts) - counts
            for e, n, off in zip(batch.tolist(), counts.tolist(), offsets.tolist()):
                n_vec[e] = n
                where[e] = (len(batches), off)
            batches.append((vecs, offsets))
        n = int(n_vec[idx])
        if n == 0:
            continue
        written = min(n, (MAX_ELEMENTS - next_slot) * MAX_VECTORS)
        slots = -(-written // MAX_VECTORS)
        b, off = where[idx]
        writes.append((idx, b, off, written))
        next_slot += slots
        stats["elements_written"] += 1
        stats["cue_elements_written"] += int(cue[idx])
        stats["elements_split"] += int(slots > 1)
        stats["elements_partial"] += int(written < n)
        stats["vectors_written"] += written
        stats["vectors_dropped"] += n - written
    stats["slots_used"] = next_slot
    if writes:
        w = np.asarray(writes, dtype=np.int64)
        all_v = np.concatenate([v for v, _ in batches])
        base = np.cumsum([0] + [len(v) for v, _ in batches])[:-1]
        src = _ragged_ranges(base[w[:, 1]] + w[:, 2], w[:, 3])
        slot_start = np.cumsum(-(-w[:, 3] // MAX_VECTORS))
        slot_start -= -(-w[:, 3] // MAX_VECTORS)
        k = _ragged_ranges(np.zeros(len(w), dtype=np.int64), w[:, 3])
        owner = np.repeat(np.arange(len(w)), w[:, 3])
        sl = slot_start[owner] + k // MAX_VECTORS
        vi = k % MAX_VECTORS
        v = all_v[src]
        e_of = w[owner, 0]
        d = np.empty((len(src), ATTRS), dtype=np.float32)
        d[:, 0] = (v[:, 0] - cx) / hx
        d[:, 1] = (v[:, 1] - cy) / hy
        d[:, 2] = (v[:, 2] - cx) / hx
        d[:, 3] = (v[:, 3] - cy) / hy
        d[:, 4] = el[e_of, 2].astype(np.float32) / np.float32(2.0)
        d[:, 5] = el[e_of, 1].astype(np.float32) / np.float32(4.0)
        d[:, 6] = v[:, 4]
        d[:, 7] = v[:, 5]
        data[sl, vi] = d
        vector_mask[sl, vi] = 1.0
        element_mask[:next_slot] = 1.0
    return EncodedMap(data, element_mask, vector_mask, has_cue, stats)


def _element_vectors(
    batch: np.ndarray,
    el: np.ndarray,
    run_elem: np.ndarray,
    r_pos0: np.ndarray,
    r_pos_end: np.ndarray,
    r_count: np.ndarray,
    r_start: np.ndarray,
    r_end: np.ndarray,
    pos_run: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """encode.rs `run_vectors` for every run of the `batch` elements: float32 [n, 6] rows of
    (sx, sy, ex, ey, start_flag, end_flag) in metres, element by element in batch order, runs
    in order, and the number of rows of each batch element."""
    in_batch = np.zeros(len(el), dtype=bool)
    in_batch[batch] = True
    runs = np.flatnonzero(in_batch[run_elem])
    shape = el[run_elem[runs], 2]
    point_run = (shape == SHAPE_POINT) | (r_count[runs] == 1)
    line_runs = runs[~point_run]

    # Simplification: anchor chains per line run.
    anchors = _ragged_ranges(r_pos0[line_runs], r_count[line_runs] - 1)
    a_run_end = np.repeat(r_pos_end[line_runs], r_count[line_runs] - 1)
    nxt = np.empty(len(x), dtype=np.int64)
    nxt[anchors] = _next_kept(x, y, anchors, a_run_end)
    seg_a: list[int] = []
    for r in line_runs:
        a, end = int(r_pos0[r]), int(r_pos_end[r]) - 1
        while a < end:
            seg_a.append(a)
            a = int(nxt[a])
    sa = np.asarray(seg_a, dtype=np.int64)
    sb = nxt[sa]
    ax, ay, bx, by = x[sa], y[sa], x[sb], y[sb]
    ln = np.hypot(bx - ax, by - ay)
    ok = np.isfinite(ln) & (ln > _F32_EPS_LEN)
    sa, ax, ay, bx, by, ln = sa[ok], ax[ok], ay[ok], bx[ok], by[ok], ln[ok]
    pieces = np.minimum(np.maximum(np.ceil(ln / MAX_VECTOR_LENGTH_M - _F32_SLACK), _F32_1).astype(np.int64), MAX_ELEMENTS * MAX_VECTORS)
    rep = np.repeat(np.arange(len(sa)), pieces)
    k = _ragged_ranges(np.ones(len(sa), dtype=np.int64), pieces)
    pf = pieces[rep].astype(np.float32)
    t_e = k.astype(np.float32) / pf
    t_s = (k - 1).astype(np.float32) / pf
    axr, ayr, bxr, byr = ax[rep], ay[rep], bx[rep], by[rep]
    dxr, dyr = bxr - axr, byr - ayr
    last = k == pieces[rep]
    first = k == 1
    ex = np.where(last, bxr, axr + dxr * t_e)
    ey = np.where(last, byr, ayr + dyr * t_e)
    sx = np.where(first, axr, axr + dxr * t_s)
    sy = np.where(first, ayr, ayr + dyr * t_s)
    v_run = pos_run[sa[rep]]
    line_v = np.zeros((len(rep), 6), dtype=np.float32)
    line_v[:, 0], line_v[:, 1], line_v[:, 2], line_v[:, 3] = sx, sy, ex, ey
    if len(rep):
        newrun = np.r_[True, v_run[1:] != v_run[:-1]]
        endrun = np.r_[v_run[1:] != v_run[:-1], True]
        line_v[:, 4] = newrun & r_start[v_run]
        line_v[:, 5] = endrun & r_end[v_run]

    # Point runs: one vector at the first point.
    pr = runs[point_run]
    p0 = r_pos0[pr]
    pt_v = np.zeros((len(pr), 6), dtype=np.float32)
    pt_v[:, 0], pt_v[:, 1], pt_v[:, 2], pt_v[:, 3] = x[p0], y[p0], x[p0], y[p0]
    pt_v[:, 4], pt_v[:, 5] = r_start[pr], r_end[pr]

    # Merge: by position of the element in the batch, then run order.
    all_v = np.concatenate([line_v, pt_v])
    all_run = np.concatenate([v_run if len(rep) else np.zeros(0, np.int64), pr])
    pos_in_batch = np.full(len(el), -1, dtype=np.int64)
    pos_in_batch[batch] = np.arange(len(batch))
    bpos = pos_in_batch[run_elem[all_run]]
    o = np.lexsort((all_run, bpos))
    counts = np.bincount(bpos, minlength=len(batch)).astype(np.int64)
    return all_v[o], counts


def reframe_and_encode(
    elements: np.ndarray,
    runs: np.ndarray,
    points: np.ndarray,
    init_from_true: tuple[float, float, float],
    rng: BevRange = PAPER,
) -> EncodedMap:
    """`encode(reframe(margin map, init_from_true, rng), rng)`, with `has_cue` of the re-framed
    map and both steps' counters in `stats`."""
    local = LocalMapArrays(elements, runs, points)
    framed, rstats = reframe(local, init_from_true, rng)
    enc = encode(framed, rng, check=False)
    enc.stats.update(rstats)
    return enc
