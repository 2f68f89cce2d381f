"""The Python mirror of bevloc-map's re-frame + encoder against Rust golden cases, and edge cases.

No torch: run it alone with `python3 -m pytest -q --noconftest model/tests/test_map_encode.py`
(conftest.py imports torch). The golden file is written by
`cargo test -p bevloc-map --test map_encode_golden -- --ignored write_golden`.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

try:
    from bevloc_model import map_encode as me
except ImportError:  # not installed (CI without torch): import from the source tree
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from bevloc_model import map_encode as me

import os

# BEVLOC_GOLDEN: another file of the same layout (`write_many` in the Rust test) for a wider check.
GOLDEN = Path(os.environ.get("BEVLOC_GOLDEN", Path(__file__).resolve().parent / "data" / "map_encode_golden.safetensors"))
STATS = (
    "elements_in", "elements_written", "elements_dropped", "elements_split", "elements_partial",
    "slots_used", "vectors_written", "vectors_dropped", "cue_elements_in", "cue_elements_written",
)


def golden_cases() -> list[dict[str, np.ndarray]]:
    g = load_file(str(GOLDEN))
    cases, o = [], np.zeros(4, dtype=np.int64)
    for c in range(len(g["case_map"])):
        n = g["case_counts"][c]
        cases.append(
            {
                "elements": g["elements"][o[0] : o[0] + n[0]],
                "runs": g["runs"][o[1] : o[1] + n[1]],
                "points": g["points"][o[2] : o[2] + n[2]],
                "vectors": g["vectors"][o[3] : o[3] + n[3]],
                "init": g["case_init_from_true"][c],
                "map": g["case_map"][c],
                "element_mask": g["element_mask"][c],
                "vector_count": g["vector_count"][c],
                "has_cue": g["has_cue"][c],
                "stats": g["encode_stats"][c],
            }
        )
        o += n
    return cases


def expected_tensor(case: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    data = np.zeros((32, 128, 8), dtype=np.float32)
    vmask = np.zeros((32, 128), dtype=np.float32)
    v = 0
    for slot, n in enumerate(case["vector_count"]):
        data[slot, :n] = case["vectors"][v : v + n]
        vmask[slot, :n] = 1.0
        v += n
    return data, vmask


def assert_matches(enc: me.EncodedMap, case: dict[str, np.ndarray], tol: float) -> float:
    data, vmask = expected_tensor(case)
    np.testing.assert_array_equal(enc.element_mask, case["element_mask"])
    np.testing.assert_array_equal(enc.vector_mask, vmask)
    np.testing.assert_array_equal(enc.data[..., 4:], data[..., 4:])
    worst = float(np.abs(enc.data[..., :4] - data[..., :4]).max())
    assert worst <= tol, worst
    assert enc.has_cue == bool(case["has_cue"])
    assert [enc.stats[k] for k in STATS] == case["stats"].tolist()
    return worst


def test_golden_cases_match_rust() -> None:
    cases = golden_cases()
    assert len(cases) >= 12 and {int(c["map"]) for c in cases} == {0, 1}
    for case in cases:
        local = me.LocalMapArrays(case["elements"], case["runs"], case["points"])
        framed, _ = me.reframe_cs(local, tuple(case["init"]))
        assert_matches(me.encode(framed), case, 1e-5)


def test_yaw_entry_point_matches_rust() -> None:
    # The (x, y, yaw) API recomputes cos / sin: the same tensors, to f32 rounding.
    for case in golden_cases():
        x, y, c, s = case["init"]
        enc = me.reframe_and_encode(case["elements"], case["runs"], case["points"], (x, y, math.atan2(s, c)))
        assert_matches(enc, case, 1e-5)


def test_init_from_true_of_inverts_the_deviation() -> None:
    dx, dy, dyaw = 1.3, -0.7, math.radians(1.5)
    x, y, yaw = me.init_from_true_of(dx, dy, dyaw)
    # init_from_true * (dx, dy) = origin.
    c, s = math.cos(yaw), math.sin(yaw)
    assert abs(c * dx - s * dy + x) < 1e-12 and abs(s * dx + c * dy + y) < 1e-12
    assert yaw == -dyaw


def ragged(elements: list[list[int]], runs: list[list[int]], points: list[list[float]]) -> me.LocalMapArrays:
    return me.LocalMapArrays(
        np.asarray(elements, dtype=np.int64).reshape(-1, 6),
        np.asarray(runs, dtype=np.int64).reshape(-1, 4),
        np.asarray(points, dtype=np.float32).reshape(-1, 2),
    )


def test_empty_map() -> None:
    enc = me.reframe_and_encode(*vars(ragged([], [], [])).values(), (0.0, 0.0, 0.0))
    assert not enc.data.any() and not enc.element_mask.any() and not enc.vector_mask.any()
    assert not enc.has_cue and enc.stats["elements_in"] == 0


def test_pole_inside_and_outside() -> None:
    m = ragged([[7, 4, 0, 0, 0, 1]], [[0, 1, 1, 1]], [[10.0, 5.0]])
    enc = me.reframe_and_encode(m.elements, m.runs, m.points, (0.0, 0.0, 0.0))
    np.testing.assert_array_equal(enc.data[0, 0], np.float32([10 / 30, 5 / 15, 10 / 30, 5 / 15, 0, 1, 1, 1]))
    assert enc.vector_mask.sum() == 1 and enc.has_cue
    # init_from_true shifts points 25 m forward: the pole is 35 m ahead, out of the box.
    enc = me.reframe_and_encode(m.elements, m.runs, m.points, (25.0, 0.0, 0.0))
    assert enc.vector_mask.sum() == 0 and not enc.has_cue


def test_polygon_crossing_the_box_edge_is_walked_from_outside() -> None:
    ring = [[20.0, -5.0], [40.0, -5.0], [40.0, 5.0], [20.0, 5.0], [20.0, -5.0]]
    m = ragged([[4, 3, 2, 0, 0, 1]], [[0, 5, 0, 0]], ring)
    framed, _ = me.reframe(m, (0.0, 0.0, 0.0))
    # As the Rust unit test `polygons_clip_as_one_ring_without_real_ends`: one run from the
    # entry at x = 30 through vertex 0 to the exit.
    np.testing.assert_array_equal(framed.points, np.float32([[30, 5], [20, 5], [20, -5], [30, -5]]))
    np.testing.assert_array_equal(framed.runs, [[0, 4, 0, 0]])
    enc = me.encode(framed)
    assert enc.vector_mask[0].sum() == 30 and enc.data[0, 0, 4] == 1.0 and enc.data[0, 0, 5] == 0.75
    assert not enc.data[0, :, 6:].any(), "ring runs have no real ends"


def test_cut_ends_lose_their_flags() -> None:
    # A stop line from 20 m to 40 m ahead, both ends real: cut at 30 m.
    m = ragged([[1, 2, 1, 0, 0, 1]], [[0, 2, 1, 1]], [[20.0, 0.0], [40.0, 0.0]])
    framed, _ = me.reframe(m, (-1.5, 0.0, 0.0))
    np.testing.assert_array_equal(framed.points, np.float32([[18.5, 0], [30, 0]]))
    np.testing.assert_array_equal(framed.runs, [[0, 2, 1, 0]])


def test_long_element_splits_into_the_next_slot() -> None:
    # A zigzag of 150 segments of about 0.45 m: every vertex bends (> 5 cm), one vector each.
    n = 151
    pts = [[-29.0 + 0.38 * i, 0.0 if i % 2 == 0 else 0.25] for i in range(n)]
    m = ragged([[9, 0, 1, 0, 0, 1]], [[0, n, 0, 0]], pts)
    enc = me.reframe_and_encode(m.elements, m.runs, m.points, (0.0, 0.0, 0.0))
    assert enc.vector_mask[0].sum() == 128 and enc.vector_mask[1].sum() == 22
    assert enc.stats["elements_split"] == 1 and enc.stats["slots_used"] == 2
    # The second slot continues where the first stopped, same codes.
    np.testing.assert_array_equal(enc.data[1, 0, :2], enc.data[0, 127, 2:4])
    np.testing.assert_array_equal(enc.data[1, 0, 4:6], enc.data[0, 0, 4:6])


def test_more_than_32_elements_keeps_the_nearest() -> None:
    elements, runs, points = [], [], []
    for i in range(40):
        y = 14.0 - 0.7 * i  # lateral offsets 14 .. -13.3 m
        elements.append([100 + i, 0, 1, 0, i, 1])
        runs.append([2 * i, 2, 0, 0])
        points += [[-2.0, y], [2.0, y]]
    enc = me.reframe_and_encode(*vars(ragged(elements, runs, points)).values(), (0.0, 0.0, 0.0))
    assert enc.element_mask.sum() == 32 and enc.stats["elements_dropped"] == 8
    first_y = enc.data[:, 0, 1] * 15.0
    assert abs(first_y[0]) <= 0.35 and np.all(np.diff(np.abs(first_y)) >= -1e-6)


def test_bad_arrays_name_the_field() -> None:
    m = ragged([[1, 7, 1, 0, 0, 1]], [[0, 2, 0, 0]], [[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(me.MapEncodeError, match=r"elements\[0\]\.class = 7"):
        me.reframe_and_encode(m.elements, m.runs, m.points, (0.0, 0.0, 0.0))
    m = ragged([[1, 1, 1, 0, 0, 1]], [[1, 2, 0, 0]], [[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(me.MapEncodeError, match=r"runs\[0\] names points"):
        me.reframe_and_encode(m.elements, m.runs, m.points, (0.0, 0.0, 0.0))
    with pytest.raises(me.MapEncodeError, match="not finite"):
        me.reframe_and_encode(m.elements, m.runs, m.points, (math.nan, 0.0, 0.0))


def test_speed_on_golden_karlsruhe_cases() -> None:
    """Prints ms per sample (the figure in runtime/map/README.md); asserts a loose bound."""
    cases = [c for c in golden_cases() if int(c["map"]) == 0]
    reps = 20
    t = time.perf_counter()
    for _ in range(reps):
        for c in cases:
            me.reframe_and_encode(c["elements"], c["runs"], c["points"], (0.5, -0.3, 0.01))
    ms = (time.perf_counter() - t) * 1e3 / (reps * len(cases))
    print(f"reframe_and_encode: {ms:.2f} ms per Karlsruhe sample")
    assert ms < 50.0
