"""ElementDropout: the sparse-map encoder of training (bevloc_model/map_dropout.py)."""

from __future__ import annotations

import numpy as np
import pytest

from bevloc_model.map_dropout import ElementDropout
from bevloc_model.map_encode import reframe_and_encode


def parallel_lines(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` dividers along x, 3 m apart, each one run of two points (the ragged layout)."""
    elements = np.array([[100 + k, 1, 1, 0, k, 1] for k in range(n)], np.int64)
    runs = np.array([[2 * k, 2, 0, 0] for k in range(n)], np.int64)
    points = np.array([[x, 3.0 * k - 6.0] for k in range(n) for x in (-20.0, 20.0)], np.float32)
    return elements, runs, points


TARGET = (0.4, -0.2, 0.01)


def test_probability_zero_is_the_plain_encoder() -> None:
    e, r, p = parallel_lines(5)
    got = ElementDropout(0.0)(e, r, p, TARGET)
    want = reframe_and_encode(e, r, p, TARGET)
    assert np.array_equal(got.data, want.data)
    assert np.array_equal(got.element_mask, want.element_mask)


def test_a_dropped_pair_keeps_a_share_and_at_least_one() -> None:
    e, r, p = parallel_lines(5)
    enc = ElementDropout(1.0, keep=(0.0, 0.0))
    out = enc(e, r, p, TARGET)
    assert out.element_mask.sum() == 1  # share 0 still keeps one element
    kept = ElementDropout(1.0, keep=(0.6, 0.6)).subset(5, TARGET)
    assert kept is not None and len(kept) == 3 and list(kept) == sorted(kept)


def test_the_draw_is_a_function_of_the_pair() -> None:
    enc = ElementDropout(0.5, seed=3)
    draws = [enc.subset(20, (0.1 * k, 0.0, 0.0)) for k in range(200)]
    again = [enc.subset(20, (0.1 * k, 0.0, 0.0)) for k in range(200)]
    assert all((a is None and b is None) or np.array_equal(a, b) for a, b in zip(draws, again))
    sparse = sum(d is not None for d in draws)
    assert 70 <= sparse <= 130  # about half the pairs, by the probability
    other = [ElementDropout(0.5, seed=4).subset(20, (0.1 * k, 0.0, 0.0)) for k in range(200)]
    assert any((a is None) != (b is None) for a, b in zip(draws, other))


def test_the_kept_elements_encode_as_a_map_of_them_alone() -> None:
    e, r, p = parallel_lines(6)
    enc = ElementDropout(1.0, keep=(0.5, 0.5), seed=1)
    keep = enc.subset(6, TARGET)
    assert keep is not None
    got = enc(e, r, p, TARGET)
    alone = reframe_and_encode(e[keep], r, p, TARGET)
    assert np.array_equal(got.data, alone.data)
    assert got.element_mask.sum() == len(keep)


@pytest.mark.parametrize("bad", [dict(probability=1.5), dict(probability=0.3, keep=(0.7, 0.2)),
                                 dict(probability=0.3, keep=(-0.1, 0.5))])
def test_bad_settings_are_refused(bad: dict) -> None:
    with pytest.raises(ValueError):
        ElementDropout(**bad)
