"""The BEV cache's resume rule: a rerun continues only a cache made by the same front end."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bevloc_model.bev_cache import BLOCK, BevCache, fill


def _meta(front: str, count: int) -> dict:
    return {"front_end_sha256": {"trunk": front, "view": "v"}, "shape": [count, 2, 3, 4], "done": 0}


def _rows(calls: list[int], value: float):
    def row(i: int) -> np.ndarray:
        calls.append(i)
        return np.full((2, 3, 4), value + i, np.float32)
    return row


def test_resume_continues_after_the_last_block(tmp_path: Path) -> None:
    count = 2 * BLOCK + 5
    calls: list[int] = []
    fill(tmp_path, _meta("a", count), "front_end_sha256", _rows(calls, 0.0))
    assert calls == list(range(count))
    meta = json.loads((tmp_path / "meta.json").read_text())
    meta["done"] = BLOCK  # as if stopped after the first block
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    calls.clear()
    fill(tmp_path, _meta("a", count), "front_end_sha256", _rows(calls, 0.0))
    assert calls == list(range(BLOCK, count))
    cache = BevCache(tmp_path)
    assert float(cache.bev(3)[0, 0, 0]) == 3.0 and float(cache.bev(count - 1)[0, 0, 0]) == count - 1


def test_another_front_end_starts_again(tmp_path: Path) -> None:
    calls: list[int] = []
    fill(tmp_path, _meta("a", BLOCK), "front_end_sha256", _rows(calls, 0.0))
    calls.clear()
    fill(tmp_path, _meta("b", BLOCK), "front_end_sha256", _rows(calls, 100.0))
    assert calls == list(range(BLOCK))
    assert float(BevCache(tmp_path).bev(0)[0, 0, 0]) == 100.0
