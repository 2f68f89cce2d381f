"""ship_gate: a candidate worse on any axis is refused; the same figures up to float summation
order (a re-export of the same weights) are not."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import ship_gate  # noqa: E402


def _metrics(path: Path, lat: float, pairs: int = 1000) -> Path:
    path.write_text(json.dumps({"pairs": pairs, "data": "data/tokyo-test",
                                "refined": {"lat_mae": lat, "lon_mae": 0.348, "yaw_mae": 0.438}}))
    return path


def test_worse_is_refused_and_float_noise_is_not(tmp_path: Path) -> None:
    old = _metrics(tmp_path / "old.json", 0.1760356)
    assert ship_gate.main([str(_metrics(tmp_path / "same.json", 0.1760356 + 4e-8)), str(old)]) == 0
    assert ship_gate.main([str(_metrics(tmp_path / "better.json", 0.170)), str(old)]) == 0
    assert ship_gate.main([str(_metrics(tmp_path / "worse.json", 0.1770)), str(old)]) == 1
    assert ship_gate.main([str(_metrics(tmp_path / "worse.json", 0.1770)), str(old), "--tolerance", "0.01"]) == 0
    assert ship_gate.main([str(_metrics(tmp_path / "other.json", 0.17, pairs=999)), str(old)]) == 1
