"""Dataset reading and its errors, the pair sampler, checkpoint errors."""

from pathlib import Path

import numpy as np
import pytest
import torch

from bevloc_model.checkpoint import CheckpointError, load_checkpoint, load_model, model_payload, save_atomic
from bevloc_model.data import BevlocDataset, DatasetError, PairSampler
from bevloc_model.network import build_model

from conftest import make_dataset


def test_items(synth_data: Path) -> None:
    ds = BevlocDataset(synth_data)
    assert len(ds) == 8 and ds.pairs == 16
    it = ds[(5, 1)]
    shapes = {k: (v.dtype, tuple(v.shape)) for k, v in it.items()}
    assert shapes["images"] == (torch.uint8, (6, 128, 320, 3))
    assert shapes["map"] == (torch.float32, (32, 128, 8))
    assert shapes["element_mask"] == (torch.float32, (32,))
    assert shapes["vector_mask"] == (torch.float32, (32, 128))
    assert shapes["target"] == (torch.float32, (3,))
    assert shapes["has_cue"] == (torch.uint8, ())
    assert shapes["bev_truth"] == (torch.uint8, (120, 60))
    assert shapes["vehicle_from_camera"] == (torch.float64, (6, 7))
    assert shapes["intrinsics"] == (torch.float64, (6, 4))
    assert int(it["sample_index"]) == 5 and int(it["perturbation"]) == 1
    assert int(it["mirrored"]) == 0
    raw = ds.read(5, ("map", "target", "images"))
    np.testing.assert_array_equal(raw["images"], it["images"].numpy())
    np.testing.assert_array_equal(raw["map"][1], it["map"].numpy())
    np.testing.assert_array_equal(raw["target"][1], it["target"].numpy())


def test_random_perturbation_per_access(synth_data: Path) -> None:
    ds = BevlocDataset(synth_data, seed=0)
    ks = {int(ds[3]["perturbation"]) for _ in range(40)}
    assert ks == {0, 1}


def test_fresh_deviations_are_keyed_by_epoch(tmp_path: Path) -> None:
    from test_shard_reader import stub_encoder

    ds = BevlocDataset(make_dataset(tmp_path / "d", n=6, k=0, shard_size=4), seed=3, encoder=stub_encoder)
    assert ds.k == 0 and ds.pairs == 6
    s = PairSampler(len(ds), ds.k, seed=3)
    s.set_epoch(4)
    pairs = list(s)
    assert {k for _, k in pairs} == {4}
    a, b = ds[pairs[0]], ds[pairs[0]]
    torch.testing.assert_close(a["target"], b["target"])
    c = ds[(pairs[0][0], 5)]
    assert not torch.equal(a["target"], c["target"])
    assert a["map"].shape == (32, 128, 8) and a["has_cue"].dtype == torch.uint8


def test_pair_sampler_deterministic_and_resumable() -> None:
    s = PairSampler(10, 3, seed=5)
    s.set_epoch(2)
    full = list(s)
    s.set_epoch(2, start=4)
    assert list(s) == full[4:]
    assert sorted(i for i, _ in full) == list(range(10))
    s.set_epoch(3)
    assert list(s) != full
    r0, r1 = PairSampler(10, 3, 5, 0, 2), PairSampler(10, 3, 5, 1, 2)
    r0.set_epoch(2)
    r1.set_epoch(2)
    assert sorted([*r0, *r1]) == sorted(full)


def test_wrong_shape_names_shard_tensor_and_shapes(tmp_path: Path) -> None:
    def bad(shard: int, t: dict) -> None:
        if shard == 1:
            t["map"] = t["map"][:, :, :16].copy()

    root = make_dataset(tmp_path / "d", n=8, mutate=bad)
    ds = BevlocDataset(root)
    ds[0]  # shard 0 is fine
    with pytest.raises(DatasetError) as e:
        ds[5]
    msg = str(e.value)
    assert "shard-00001.safetensors" in msg and "map" in msg
    assert "(4, 2, 16, 128, 8)" in msg and "(4, 2, 32, 128, 8)" in msg


def test_wrong_dtype(tmp_path: Path) -> None:
    def bad(shard: int, t: dict) -> None:
        t["target"] = t["target"].astype(np.float64)

    ds = BevlocDataset(make_dataset(tmp_path / "d", n=4, mutate=bad))
    with pytest.raises(DatasetError, match=r"shard-00000.safetensors:target: dtype F64, expected float32"):
        ds[0]


def test_missing_tensor(tmp_path: Path) -> None:
    def bad(shard: int, t: dict) -> None:
        del t["vehicle_from_camera"]

    ds = BevlocDataset(make_dataset(tmp_path / "d", n=4, mutate=bad))
    with pytest.raises(DatasetError, match="tensor 'vehicle_from_camera' missing"):
        ds[0]


def test_missing_index_and_shard(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="index.json: not found"):
        BevlocDataset(tmp_path)
    root = make_dataset(tmp_path / "d", n=4)
    (root / "shard-00000.safetensors").unlink()
    with pytest.raises(DatasetError, match="shard-00000.safetensors: shard file missing"):
        BevlocDataset(root)[0]


def test_corrupted_checkpoint(tmp_path: Path, tiny_cfg) -> None:
    model = build_model(tiny_cfg)
    p = tmp_path / "ck.pt"
    save_atomic({**model_payload(model), "kind": "model"}, p)
    m2, _ = load_model(p)
    for a, b in zip(model.state_dict().values(), m2.state_dict().values()):
        assert torch.equal(a, b)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupted"):
        load_checkpoint(p)
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    torch.save({"something": 1}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a bevloc checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
