"""model/scripts/map_class_counts.py: an element counts as its vectors' majority class."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

_spec = importlib.util.spec_from_file_location(
    "map_class_counts", Path(__file__).resolve().parents[1] / "scripts" / "map_class_counts.py")
assert _spec is not None and _spec.loader is not None
mcc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mcc)


def test_elements_count_by_their_written_vectors_majority_class() -> None:
    m = np.zeros((4, 3, 8), np.float32)
    m[0, :, 5] = 0.0  # a boundary, 3 vectors written
    m[1, :, 5] = [0.5, 0.5, 0.25]  # a stop line (2 of 3 vectors), 3 written
    m[2, :, 5] = 1.0  # a pole whose element slot is empty: not counted
    m[3, :, 5] = 0.25  # a divider with one written vector
    element_mask = np.array([1, 1, 0, 1], np.float32)
    vector_mask = np.array([[1, 1, 1], [1, 1, 1], [1, 0, 0], [0, 1, 0]], np.float32)
    el, vec = mcc.class_counts(m, element_mask, vector_mask)
    assert el.tolist() == [1, 1, 1, 0, 0]
    assert vec.tolist() == [3, 1, 3, 0, 0]
