"""check_lanelet2.py: Lanelet2 takes the bundled Karlsruhe map and refuses a broken one."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("lanelet2")

ROOT = Path(__file__).resolve().parents[2]
KARLSRUHE = ROOT / "runtime/map/maps/karlsruhe_fzi/mapping_example.osm"

_spec = importlib.util.spec_from_file_location("check_lanelet2", ROOT / "model/scripts/check_lanelet2.py")
assert _spec is not None and _spec.loader is not None
check_lanelet2 = importlib.util.module_from_spec(_spec)
sys.modules["check_lanelet2"] = check_lanelet2
_spec.loader.exec_module(check_lanelet2)


def test_karlsruhe_passes() -> None:
    report = check_lanelet2.check_map(KARLSRUHE)
    assert report.ok, report.line()
    assert report.lanelets == 371


def test_a_lanelet_without_its_bound_fails(tmp_path: Path) -> None:
    text = KARLSRUHE.read_text()
    at = text.index("role='left'")
    start = text.rindex("ref='", 0, at) + len("ref='")
    end = text.index("'", start)
    broken = tmp_path / "broken.osm"
    broken.write_text(text[:start] + "999999999" + text[end:])
    report = check_lanelet2.check_map(broken)
    assert not report.ok
    assert report.load_errors
    assert check_lanelet2.main([str(broken)]) == 1
    assert check_lanelet2.main([str(KARLSRUHE)]) == 0
