"""The torch-free dataset reader: format checks, O(1) slices, fresh / fixed / stored
deviations, mirror augmentation, bad input. Runs without torch:
``python -m pytest --noconftest model/tests/test_shard_reader.py``."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bevloc_model.shard_reader import (  # noqa: E402
    DatasetError,
    DatasetReader,
    matrix_to_quat,
    mirror_extrinsics,
    quat_to_matrix,
    se2_compose,
    se2_inverse,
)
from synth_shards import PERTURBATION, make_dataset  # noqa: E402


@dataclass
class StubEncoded:
    data: np.ndarray
    element_mask: np.ndarray
    vector_mask: np.ndarray
    has_cue: bool


@dataclass
class Recorder:
    """An encoder that records its inputs; the map is all zero but for the element count."""

    calls: list[tuple[Any, ...]] = field(default_factory=list)

    def __call__(self, elements: np.ndarray, runs: np.ndarray, points: np.ndarray,
                 init_from_true: tuple[float, float, float]) -> StubEncoded:
        self.calls.append((elements.copy(), runs.copy(), points.copy(), init_from_true))
        em = np.zeros(32, np.float32)
        em[: min(len(elements), 32)] = 1
        return StubEncoded(np.zeros((32, 128, 8), np.float32), em, np.zeros((32, 128), np.float32),
                           bool(np.isin(elements[:, 1], (2, 3, 4)).any()))


def stub_encoder(elements: np.ndarray, runs: np.ndarray, points: np.ndarray,
                 init_from_true: tuple[float, float, float]) -> StubEncoded:
    return Recorder()(elements, runs, points, init_from_true)


def test_stored_items_and_o1_slices(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "d", n=7, k=2, shard_size=3, seed=1)
    r = DatasetReader(root)
    assert r.mode == "stored" and r.k == 2 and len(r) == 7
    it = r.item(4, 1)
    assert it["images"].shape == (6, 128, 320, 3) and it["images"].dtype == np.uint8
    assert it["map"].shape == (32, 128, 8) and it["target"].dtype == np.float32
    st = load_file(str(root / "shard-00001.safetensors"))
    np.testing.assert_array_equal(it["map"], st["map"][1, 1])
    np.testing.assert_array_equal(it["target"], st["target"][1, 1])
    # The margin map of sample 4 (row 1 of shard 1) is its slice of the ragged tensors.
    mm = r.margin_map(4)
    e0, r0, p0 = st["lm_offsets"][1]
    e1, r1, p1 = st["lm_offsets"][2]
    np.testing.assert_array_equal(mm.elements, st["lm_elements"][e0:e1])
    np.testing.assert_array_equal(mm.points, st["lm_points"][p0:p1])
    # The last sample of a shard ends at the tensors' ends.
    last = r.margin_map(5)
    assert len(last.points) == len(st["lm_points"]) - st["lm_offsets"][2, 2]
    # Its rows index its own runs and points.
    assert int((last.elements[:, 4] + last.elements[:, 5]).max()) <= len(last.runs)
    assert int((last.runs[:, 0] + last.runs[:, 1]).max()) <= len(last.points)
    with pytest.raises(IndexError):
        r.item(4, 2)
    with pytest.raises(IndexError):
        r.item(7, 0)


def test_jpeg_images_decode_to_the_layout_size(tmp_path: Path) -> None:
    r = DatasetReader(make_dataset(tmp_path / "d", n=2, k=0, codec="jpeg"), encoder=stub_encoder)
    assert r.images(1).shape == (6, 128, 320, 3)


def test_fresh_deviations_are_reproducible_bounded_and_composed_as_the_readme_says(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "d", n=4, k=0, shard_size=4)
    rec = Recorder()
    r = DatasetReader(root, seed=5, encoder=rec)
    assert r.mode == "fresh" and r.k == 0
    d1, _ = r.deviation(2, 7)
    assert d1 == r.deviation(2, 7)[0]  # same (seed, key, index), same draw
    assert d1 != r.deviation(2, 8)[0] and d1 != r.deviation(3, 7)[0]
    assert d1 != DatasetReader(root, seed=6, encoder=rec).deviation(2, 7)[0]
    draws = np.array([r.deviation(i % 4, key)[0] for key in range(200) for i in range(4)])
    bounds = np.array([PERTURBATION["longitudinal_m"], PERTURBATION["lateral_m"], PERTURBATION["yaw_rad"]])
    assert np.all(np.abs(draws) <= bounds) and np.all(np.abs(draws).max(axis=0) > 0.9 * bounds)
    half = DatasetReader(root, seed=5, scale=0.5, encoder=rec)
    np.testing.assert_allclose(half.deviation(2, 7)[0], np.array(d1) * 0.5)

    it = r.item(2, 7)
    target = tuple(float(v) for v in it["target"])
    np.testing.assert_allclose(target, se2_inverse(d1), atol=1e-6)
    back = se2_compose(d1, se2_inverse(d1))
    np.testing.assert_allclose(back, (0.0, 0.0, 0.0), atol=1e-12)
    # The encoder got the sample's margin map in the true frame and init_from_true.
    elements, _, points, init_from_true = rec.calls[-1]
    np.testing.assert_array_equal(points, r.margin_map(2).points)
    np.testing.assert_allclose(init_from_true, se2_inverse(d1))
    assert int(it["perturbation"]) == 7 and int(it["mirrored"]) == 0
    assert it["has_cue"].dtype == np.uint8 and it["map"].shape == (32, 128, 8)
    with pytest.raises(DatasetError, match="scale"):
        DatasetReader(root, scale=1.5)


def test_fixed_deviations_do_not_depend_on_the_training_seed(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "d", n=3, k=0)
    a = DatasetReader(root, mode="fixed", seed=1, fixed_count=2, encoder=stub_encoder)
    b = DatasetReader(root, mode="fixed", seed=2, fixed_count=2, encoder=stub_encoder)
    assert a.k == 2
    assert a.deviation(1, 1) == b.deviation(1, 1)
    assert a.deviation(1, 0) != a.deviation(1, 1)
    with pytest.raises(IndexError):
        a.deviation(1, 2)
    with pytest.raises(DatasetError, match="no stored perturbations"):
        DatasetReader(root, mode="stored")


def test_mirror_flips_images_swaps_cameras_and_negates_y(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "d", n=2, k=0, mirror_allowed=True)
    rec_m, rec = Recorder(), Recorder()
    rm = DatasetReader(root, seed=9, mirror=True, encoder=rec_m)
    r = DatasetReader(root, seed=9, encoder=rec)
    assert rm.mirror_perm == [2, 1, 0, 5, 4, 3]
    flags = [rm.deviation(0, key)[1] for key in range(64)]
    assert 10 < sum(flags) < 54  # about half
    key = flags.index(True)
    dm, d = rm.deviation(0, key)[0], r.deviation(0, key)[0]
    assert dm == (d[0], -d[1], -d[2])
    a, b = rm.item(0, key), r.item(0, key)
    assert int(a["mirrored"]) == 1
    np.testing.assert_array_equal(a["images"][0], b["images"][2][:, ::-1])
    np.testing.assert_array_equal(a["images"][1], b["images"][1][:, ::-1])
    np.testing.assert_allclose(a["target"], b["target"] * np.array([1, -1, -1], np.float32), atol=1e-6)
    np.testing.assert_allclose(a["intrinsics"][0, 2], 319 - b["intrinsics"][2, 2])
    np.testing.assert_allclose(a["vehicle_from_camera"][0], mirror_extrinsics(b["vehicle_from_camera"][2]))
    np.testing.assert_array_equal(a["bev_truth"], b["bev_truth"][:, ::-1])
    np.testing.assert_array_equal(rec_m.calls[-1][2], rec.calls[-1][2] * np.array([1, -1], np.float32))
    with pytest.raises(DatasetError, match="does not allow mirror"):
        DatasetReader(make_dataset(tmp_path / "e", n=1, k=0), mirror=True)


def test_mirrored_camera_sees_the_mirrored_world_flipped() -> None:
    g = np.random.default_rng(0)
    q = g.normal(size=4)
    q /= np.linalg.norm(q)
    vfc = np.concatenate([g.normal(size=3), q])
    m = mirror_extrinsics(vfc)
    r, rm = quat_to_matrix(vfc[3:]), quat_to_matrix(m[3:])
    assert abs(np.linalg.det(rm) - 1) < 1e-12
    x = g.normal(size=3) * 10  # a vehicle-frame point
    cam = r.T @ (x - vfc[:3])
    cam_m = rm.T @ (x * [1, -1, 1] - m[:3])
    np.testing.assert_allclose(cam_m, cam * [-1, 1, 1], atol=1e-12)
    np.testing.assert_allclose(mirror_extrinsics(m)[:3], vfc[:3])
    np.testing.assert_allclose(quat_to_matrix(mirror_extrinsics(m)[3:]), r, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(r)), r, atol=1e-12)


def test_missing_and_truncated_shards_are_named(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "d", n=4, k=1, shard_size=2)
    (root / "shard-00000.safetensors").unlink()
    p = root / "shard-00001.safetensors"
    p.write_bytes(p.read_bytes()[:-10])
    r = DatasetReader(root)
    with pytest.raises(DatasetError, match=r"shard-00000.safetensors: shard file missing"):
        r.item(0, 0)
    with pytest.raises(DatasetError, match=r"shard-00001.safetensors: \d+ bytes, index.json says \d+ \(truncated"):
        r.item(2, 0)


def test_bad_tensors_and_index_are_named(tmp_path: Path) -> None:
    def bad_offsets(shard: int, t: dict[str, np.ndarray]) -> None:
        if shard == 1:
            t["lm_offsets"][1, 2] = 10**6

    r = DatasetReader(make_dataset(tmp_path / "a", n=4, k=1, shard_size=2, mutate=bad_offsets))
    r.item(0, 0)
    with pytest.raises(DatasetError, match=r"shard-00001.safetensors:lm_offsets: not monotone"):
        r.item(2, 0)

    def bad_dtype(shard: int, t: dict[str, np.ndarray]) -> None:
        t["lm_points"] = t["lm_points"].astype(np.float64)

    r = DatasetReader(make_dataset(tmp_path / "b", n=2, k=1, mutate=bad_dtype))
    with pytest.raises(DatasetError, match=r"shard-00000.safetensors:lm_points: dtype F64, expected float32"):
        r.item(0, 0)

    def no_images(shard: int, t: dict[str, np.ndarray]) -> None:
        del t["images_png"]

    r = DatasetReader(make_dataset(tmp_path / "c", n=2, k=1, mutate=no_images))
    with pytest.raises(DatasetError, match="tensor 'images_png' missing"):
        r.item(0, 0)

    root = make_dataset(tmp_path / "v", n=2, k=1)
    index = json.loads((root / "index.json").read_text())
    index["format_version"] = 1
    (root / "index.json").write_text(json.dumps(index))
    with pytest.raises(DatasetError, match="unsupported format version 1/2"):
        DatasetReader(root)


def test_the_index_tensor_table_is_the_schema_the_shards_are_checked_against(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "t", n=2, k=1)
    index = json.loads((root / "index.json").read_text())
    table = {r["name"]: r for r in index["tensors"]}
    assert table["map"]["shape"] == ["samples", 1, 32, 128, 8] and table["map"]["stored"]
    # A shard tensor that differs from the index's table is named with both shapes.
    table["bev_truth"]["shape"] = ["samples", 60, 60]
    (root / "index.json").write_text(json.dumps(index))
    r = DatasetReader(root)
    with pytest.raises(DatasetError, match=r"bev_truth: shape \(2, 120, 60\), expected \(2, 60, 60\)"):
        r.item(0, 0)

    def broken(edit: Callable[[dict[str, Any]], None], name: str) -> Path:
        d = make_dataset(tmp_path / name, n=2, k=1)
        ix = json.loads((d / "index.json").read_text())
        edit(ix)
        (d / "index.json").write_text(json.dumps(ix))
        return d

    with pytest.raises(DatasetError, match="tensors is missing"):
        DatasetReader(broken(lambda ix: ix.pop("tensors"), "a"))
    with pytest.raises(DatasetError, match=r"tensors\[0\] \(images_png\): dtype 'U9'"):
        DatasetReader(broken(lambda ix: ix["tensors"][0].update(dtype="U9"), "b"))
    # A map tensor of another size than the model's is refused at the index, not in training.
    def other_map(ix: dict[str, Any]) -> None:
        next(r for r in ix["tensors"] if r["name"] == "map")["shape"] = ["samples", 1, 16, 128, 8]

    with pytest.raises(DatasetError, match="the model's map tensor is"):
        DatasetReader(broken(other_map, "c"))
    with pytest.raises(DatasetError, match="marks"):
        DatasetReader(broken(lambda ix: [r.update(stored=False) for r in ix["tensors"]], "d"))


def test_the_real_encoder_when_it_is_there(tmp_path: Path) -> None:
    try:
        from bevloc_model.map_encode import reframe_and_encode  # noqa: F401
    except ImportError:
        pytest.skip("bevloc_model.map_encode not there yet")
    r = DatasetReader(make_dataset(tmp_path / "d", n=2, k=0), seed=1)
    it = r.item(1, 3)
    assert it["map"].shape == (32, 128, 8) and it["map"].dtype == np.float32
    assert it["element_mask"].shape == (32,) and it["vector_mask"].shape == (32, 128)
    assert math.isfinite(float(it["map"].sum()))


def test_save_file_round_trip_of_a_zero_row_tensor(tmp_path: Path) -> None:
    # A shard whose samples have no map elements has zero-row lm_* tensors; they must load.
    p = tmp_path / "z.safetensors"
    save_file({"lm_points": np.zeros((0, 2), np.float32)}, str(p))
    assert load_file(str(p))["lm_points"].shape == (0, 2)
