"""train_head end to end on a synthetic dataset: trains, validates, writes fp16 checkpoints
under the size limit, calibrates sigma, resumes where it stopped, and re-calibrates."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from bevloc_model.checkpoint import load_checkpoint, save_atomic
from bevloc_model.config import to_dict
from bevloc_model.train_head import MIN_CALIBRATION_PAIRS, calibrated_sigma, fit_sigma_scale, main
from synth_shards import make_dataset

BUNDLE = Path(__file__).resolve().parents[1] / "artifacts" / "edge" / "f32"


def _fake_cache(folder: Path, count: int, seed: int, channels: int) -> Path:
    """A BEV cache of random grids (the trainer does not care where they came from)."""
    folder.mkdir(parents=True)
    shape = (count, channels, 120, 60)
    arr = np.memmap(folder / "bev.f16", dtype=np.float16, mode="w+", shape=shape)
    arr[:] = np.random.default_rng(seed).normal(size=shape).astype(np.float16)
    arr.flush()
    (folder / "meta.json").write_text(json.dumps({"shape": list(shape), "done": count, "bundle_sha256": {}}))
    return folder


def _ipm_cache(init: Path, data: Path, folder: Path) -> Path:
    """The IPM cache of ``init``'s trunk (what train_head checks a cache against)."""
    from bevloc_model.ipm_cache import build as build_ipm_cache

    assert build_ipm_cache(init, data, folder, None, 2) == 0
    return folder


@pytest.mark.skipif(not (BUNDLE / "manifest.json").exists(), reason="no shipped f32 bundle")
def test_trains_checkpoints_calibrates_and_resumes(tmp_path: Path) -> None:
    from bevloc_model.import_onnx import import_bundle

    cfg, sd = import_bundle(BUNDLE, "matching")
    init = tmp_path / "init.pt"
    torch.save({"model_config": to_dict(cfg), "model": sd}, init)
    data = make_dataset(tmp_path / "ds", n=8, k=2, shard_size=4)
    cache = _ipm_cache(init, data, tmp_path / "ds.ipm")  # the shipped bundle's view
    out = tmp_path / "run"
    common = ["--train", str(data), "--train-bev", str(cache), "--val", str(data), "--val-bev", str(cache),
              "--out", str(out), "--batch", "2", "--workers", "0", "--val-max", "4", "--threads", "2"]
    assert main(["--init", str(init), "--budget-min", "100", "--max-samples", "4", *common]) == 0
    best = load_checkpoint(out / "best.pt")
    assert best["model"]["head.matching.map_net.0.weight"].dtype == torch.float16
    assert (out / "best.pt").stat().st_size < 15e6
    cal = best["sigma_calibration"]
    assert np.asarray(cal["scale"]).shape == (2, 3) and np.all(np.asarray(cal["scale"]) > 0)
    assert best["model"]["head.matching.sigma_scale"].shape == (2, 3)
    assert len(cal["one_scale"]["scale"]) == 3 and cal["pairs"] == 4
    last = load_checkpoint(out / "last.pt")
    assert last["train_state"]["samples"] == 4
    assert main(["--resume", str(out / "last.pt"), "--budget-min", "100", "--max-samples", "8", *common]) == 0
    assert load_checkpoint(out / "last.pt")["train_state"]["samples"] == 8
    # A second cycle on new data: the schedule restarts at the resumed position and the
    # provenance keeps the first run's record beside the new one.
    assert main(["--resume", str(out / "last.pt"), "--new-cycle", "--budget-min", "100", "--max-samples", "12",
                 *common]) == 0
    again = load_checkpoint(out / "last.pt")
    assert again["train_state"]["cycle_start"] == 8 and again["train_state"]["samples"] == 12
    assert len(again["earlier_runs"]) == 2 and again["earlier_runs"][0]["args"]["init"] == str(init)
    # Its last step ran 2 samples (1 step of 2) into the new cycle's 200-step warm-up.
    assert again["optimizer"]["param_groups"][0]["lr"] == pytest.approx(1e-3 * 2 / 200, rel=1e-3)
    # A best.pt re-written at the end (sigma calibration) keeps the provenance of the run.
    kept = load_checkpoint(out / "best.pt")
    assert "earlier_runs" in kept and kept["train_config"]["trainer"] == "bevloc_model.train_head"
    # A resumed run that never beats the checkpoint's score writes no best.pt and says so,
    # so chain.sh commits and ships nothing.
    unbeatable = load_checkpoint(out / "last.pt")
    unbeatable["train_state"]["best"] = {**unbeatable["train_state"]["best"], "score": -1.0}
    save_atomic(unbeatable, tmp_path / "unbeatable.pt")
    out2 = tmp_path / "run2"
    args2 = [a if a != str(out) else str(out2) for a in common]
    assert main(["--resume", str(tmp_path / "unbeatable.pt"), "--budget-min", "100", "--max-samples", "14", *args2]) == 0
    assert (out2 / "last.pt").exists() and not (out2 / "best.pt").exists()
    # A fresh run initialised from a trained checkpoint (another head config, say) carries the
    # runs its weights came through, so its manifest still names every dataset.
    out3 = tmp_path / "run3"
    args3 = [a if a != str(out) else str(out3) for a in common]
    trained = load_checkpoint(out / "last.pt")
    assert main(["--init", str(out / "last.pt"), "--budget-min", "100", "--max-samples", "2", *args3]) == 0
    chained = load_checkpoint(out3 / "last.pt")
    assert chained["earlier_runs"] == [*trained["earlier_runs"], trained["train_config"]]
    # Re-validation and sigma re-calibration of a checkpoint (bevloc_model.calibrate): the
    # weights stay, the held-out record and the resumable best are measured again.
    from bevloc_model.calibrate import main as calibrate

    best = load_checkpoint(out / "best.pt")  # the later runs' validations may have replaced it
    recal = tmp_path / "recal.pt"
    assert calibrate(["--checkpoint", str(out / "best.pt"), "--val", str(data), "--val-bev", str(cache),
                      "--out", str(recal), "--val-max", "4"]) == 0
    rc = load_checkpoint(recal)
    assert torch.equal(rc["model"]["head.matching.map_net.0.weight"], best["model"]["head.matching.map_net.0.weight"])
    assert rc["sigma_calibration"]["pairs"] == 4 and rc["train_state"]["best"] == rc["val"]
    assert rc["val"]["n"] == 4
    # A readout change the weights allow (--set): the saved config carries it, the weights stay;
    # one they do not (a field that is not the config's) is refused.
    wide = tmp_path / "wide.pt"
    assert calibrate(["--checkpoint", str(out / "best.pt"), "--val", str(data), "--val-bev", str(cache),
                      "--out", str(wide), "--val-max", "4", "--set", "matching.window=3"]) == 0
    rw = load_checkpoint(wide)
    assert rw["model_config"]["matching"]["window"] == 3 != best["model_config"]["matching"]["window"]
    assert torch.equal(rw["model"]["head.matching.map_net.0.weight"], best["model"]["head.matching.map_net.0.weight"])
    assert calibrate(["--checkpoint", str(out / "best.pt"), "--val", str(data), "--val-bev", str(cache),
                      "--out", str(tmp_path / "bad.pt"), "--val-max", "4", "--set", "matching.no_such=1"]) == 2


def test_sigma_scale_gives_one_sigma_coverage_with_and_without_a_cue() -> None:
    """Pairs without a cue whose true sigma is 3 x the posterior's, pairs with one at 1.5 x:
    each row of the fitted scale recovers its group's factor (one scale for all could not)."""
    g = np.random.default_rng(0)
    n = 6000
    var = g.uniform(0.01, 1.0, (n, 3))
    cue = (np.arange(n) % 3 != 0).astype(np.float32)  # two thirds with a cue
    factor = np.where(cue[:, None] > 0, 1.5, 3.0)
    err = np.abs(g.normal(size=(n, 3)) * np.sqrt(var) * factor)
    pred = {"delta": err, "target": np.zeros_like(err), "var": var, "map_cue": cue}
    s = fit_sigma_scale(pred, (0.0, 0.0, 0.0))
    assert s.shape == (2, 3)
    assert np.allclose(s[0], 3.0, rtol=0.08) and np.allclose(s[1], 1.5, rtol=0.08), s
    # Too few pairs in a group, or no cue record: that row takes the scale of all pairs.
    few = {k: v[: MIN_CALIBRATION_PAIRS + 5] for k, v in pred.items()}  # 3 without a cue
    few["map_cue"] = np.ones(len(few["delta"]), np.float32)
    few["map_cue"][:3] = 0.0
    f = fit_sigma_scale(few, (0.0, 0.0, 0.0))
    assert np.array_equal(f[0], fit_sigma_scale({k: v for k, v in few.items() if k != "map_cue"}, (0.0,) * 3)[0])
    assert not np.array_equal(f[0], f[1])


@pytest.mark.skipif(not (BUNDLE / "manifest.json").exists(), reason="no shipped f32 bundle")
def test_set_widens_a_fresh_head_and_on_resume_only_keeps_weights(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from bevloc_model.import_onnx import import_bundle

    cfg, sd = import_bundle(BUNDLE, "matching")
    init = tmp_path / "init.pt"
    torch.save({"model_config": to_dict(cfg), "model": sd}, init)
    data = make_dataset(tmp_path / "ds", n=4, k=2, shard_size=4)
    cache = _ipm_cache(init, data, tmp_path / "ds.ipm")
    out = tmp_path / "run"
    common = ["--train", str(data), "--train-bev", str(cache), "--val", str(data), "--val-bev", str(cache),
              "--out", str(out), "--batch", "2", "--workers", "0", "--val-max", "2", "--threads", "2",
              "--budget-min", "100", "--max-samples", "2"]
    wide = ["--set", "matching.bev_channels=[24, 24]", "--set", "matching.map_channels=[8, 8]"]
    assert main(["--init", str(init), *wide, *common]) == 0
    best = load_checkpoint(out / "best.pt")
    assert best["model_config"]["matching"]["bev_channels"] == [24, 24]
    assert best["model"]["head.matching.bev_net.3.weight"].shape == (24, 24, 3, 3)
    assert best["model"]["head.matching.map_net.2.weight"].shape == (8, 8, 3, 3)
    # The widths are the checkpoint's on a resume: a --set there that changes a weight's shape
    # is an error, not ignored; one that keeps every weight (a readout key) carries on.
    narrow = ["--set", "matching.bev_channels=[16, 16]"]
    assert main(["--resume", str(out / "last.pt"), *narrow, *common]) == 2
    assert "changes the weights" in capsys.readouterr().err
    resumed = [*common[:-1], "4"]  # two samples more than the checkpoint's
    assert main(["--resume", str(out / "last.pt"), "--set", "matching.symmetric_shifts=true", *resumed]) == 0
    last = load_checkpoint(out / "last.pt")
    assert last["model_config"]["matching"]["symmetric_shifts"] is True
    assert last["model_config"]["matching"]["bev_channels"] == [24, 24]
    assert main(["--init", str(init), "--set", "matching.feat_dims=4", *common]) == 2
    assert "feat_dims" in capsys.readouterr().err


@pytest.mark.skipif(not (BUNDLE / "manifest.json").exists(), reason="no shipped f32 bundle")
def test_end_to_end_trains_the_trunk_through_the_ipm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--end-to-end: no BEV cache; the trunk's weights move (at their own learning rate), its
    batch-norm statistics do not, and the BEV it computes is the IPM cache's."""
    from bevloc_model.import_onnx import import_bundle
    from bevloc_model.ipm_cache import build as build_ipm_cache

    cfg, sd = import_bundle(BUNDLE, "matching")
    assert cfg.view == "ipm"
    init = tmp_path / "init.pt"
    torch.save({"model_config": to_dict(cfg), "model": sd}, init)
    data = make_dataset(tmp_path / "ds", n=4, k=2, shard_size=4)
    common = ["--train", str(data), "--val", str(data), "--batch", "2", "--workers", "0", "--val-max", "2",
              "--threads", "2", "--budget-min", "100", "--max-samples", "2", "--seed", "3"]
    assert main(["--init", str(init), "--view", "ipm", "--end-to-end", "--trunk-lr", "0.5", "--out",
                 str(tmp_path / "e2e"), *common]) == 0
    e2e = load_checkpoint(tmp_path / "e2e" / "last.pt")
    conv, bn = "trunk.backbone.body.0.0.weight", "trunk.backbone.body.0.1.running_mean"
    assert not torch.equal(e2e["model"][conv], sd[conv].half())
    assert torch.equal(e2e["model"][bn], sd[bn].half())
    groups = e2e["optimizer"]["param_groups"]
    assert [g["lr_mult"] for g in groups] == [1.0, 0.5] and groups[1]["lr"] == pytest.approx(groups[0]["lr"] * 0.5)
    # The BEV it computes from a sample's images and rig is the IPM cache's of the same trunk.
    from bevloc_model.ipm import IpmSpec
    from bevloc_model.network import build_model
    from bevloc_model.train_head import MapPairs, bev_of

    cache = tmp_path / "ds.ipm"
    assert build_ipm_cache(init, data, cache, None, 2) == 0
    model = build_model(cfg)
    model.load_state_dict(sd, strict=False)
    model.eval()
    pairs = MapPairs(data, None, 3, ipm=IpmSpec.from_model(cfg))
    cached = MapPairs(data, cache, 3)
    item = {k: v[None] for k, v in pairs[(1, 0)].items()}
    with torch.no_grad():
        bev = bev_of(model, item)[0]
    ref = cached[(1, 0)]["bev"]
    assert "bev" not in item and ref.shape == bev.shape
    assert torch.allclose(bev, ref, atol=2e-2 * float(ref.abs().max()))
    assert float((bev - ref).abs().max()) > 0  # computed, not read from the cache
    # Its sigma is re-fitted from the images too (no cache holds its trunk's BEV).
    from bevloc_model.calibrate import main as calibrate

    recal = tmp_path / "e2e-recal.pt"
    assert calibrate(["--checkpoint", str(tmp_path / "e2e" / "last.pt"), "--val", str(data), "--out", str(recal),
                      "--val-max", "2"]) == 0
    assert load_checkpoint(recal)["sigma_calibration"]["pairs"] == 2
    # Head-only needs its caches; end to end needs the IPM view.
    assert main(["--init", str(init), "--out", str(tmp_path / "x"), *common]) == 2
    assert "--end-to-end" in capsys.readouterr().err


@pytest.mark.skipif(not (BUNDLE / "manifest.json").exists(), reason="no shipped f32 bundle")
def test_a_cache_from_another_trunk_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A head-only run checks that its IPM caches are its own trunk's: grids another trunk made
    (here random ones) are refused, naming the cache and the command that rebuilds it."""
    from bevloc_model.import_onnx import import_bundle
    from bevloc_model.network.model import bev_channels

    cfg, sd = import_bundle(BUNDLE, "matching")
    init = tmp_path / "init.pt"
    torch.save({"model_config": to_dict(cfg), "model": sd}, init)
    data = make_dataset(tmp_path / "ds", n=4, k=2, shard_size=4)
    foreign = _fake_cache(tmp_path / "foreign.ipm", 4, 0, bev_channels(cfg))
    own = _ipm_cache(init, data, tmp_path / "ds.ipm")
    args = ["--init", str(init), "--train", str(data), "--val", str(data), "--out", str(tmp_path / "run"),
            "--batch", "2", "--workers", "0", "--val-max", "2", "--threads", "2", "--budget-min", "100",
            "--max-samples", "2"]
    assert main([*args, "--train-bev", str(own), "--val-bev", str(foreign)]) == 2
    err = capsys.readouterr().err
    assert str(foreign) in err and "another trunk" in err and "bevloc_model.ipm_cache --init" in err
    assert main([*args, "--train-bev", str(own), "--val-bev", str(own)]) == 0


def test_the_closed_form_sigma_is_the_heads() -> None:
    """calibrate_sigma derives the calibrated head's sigma from the uncalibrated pass: the
    closed form must be what MatchingHead.readout computes, per cue row, floor included."""
    import dataclasses

    from bevloc_model.config import load_model_config
    from bevloc_model.network.matching import MatchingHead
    from conftest import CONFIGS

    cfg = dataclasses.replace(load_model_config(CONFIGS / "edge.toml"), pose_head="matching")
    head = MatchingHead(cfg, 4).eval()
    scale = np.array([[2.0, 0.7, 1.3], [0.5, 1.1, 0.9]], np.float32)
    floor = (0.02, 0.03, 0.001)
    head.sigma_scale.copy_(torch.from_numpy(scale))
    head.sigma_floor.copy_(torch.tensor(floor))
    logits = torch.randn(6, head.grid.hypotheses, generator=torch.Generator().manual_seed(1)) * 3
    cue = torch.tensor([0.0, 1.0, 1.0, 0.0, 1.0, 0.0])
    with torch.no_grad():
        want = head.readout(logits, cue).sigma.numpy()
        p = torch.softmax(logits, 1)
        mean = p @ head.coords
        var = (p @ head.coords**2 - mean**2).clamp(min=0).numpy()
    got = calibrated_sigma(var, scale, floor, cue.numpy())
    assert np.allclose(got, want, rtol=1e-4, atol=1e-6)
    assert not np.allclose(calibrated_sigma(var, scale[0], floor), want, rtol=1e-3)


@pytest.mark.skipif(not (BUNDLE / "manifest.json").exists(), reason="no shipped f32 bundle")
def test_several_training_sets_train_as_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--train A B: one set of both sets' samples, each indexed as its own, with its own
    deviations, end to end or (one BEV cache per set) head only; the checkpoint records both;
    a cache count that does not match the sets' is refused."""
    from bevloc_model.import_onnx import import_bundle
    from bevloc_model.ipm import IpmSpec
    from bevloc_model.train_head import JoinedPairs, MapPairs, training_pairs

    cfg, sd = import_bundle(BUNDLE, "matching")
    init = tmp_path / "init.pt"
    torch.save({"model_config": to_dict(cfg), "model": sd}, init)
    a = make_dataset(tmp_path / "a", n=4, k=2, shard_size=4)
    b = make_dataset(tmp_path / "b", n=2, k=2, shard_size=4, seed=5)
    spec = IpmSpec.from_model(cfg)
    joined = training_pairs([str(a), str(b)], None, 3, None, spec)
    assert isinstance(joined, JoinedPairs) and len(joined) == 6 and joined.cached() == 6
    own_b = MapPairs(b, None, 3 + 1000, ipm=spec)[(1, 0)]
    got = joined[(5, 0)]
    assert int(got["sample_index"]) == 1 and torch.equal(got["images"], own_b["images"])
    assert torch.equal(got["target"], own_b["target"])
    with pytest.raises(IndexError):
        joined[(6, 0)]
    common = ["--val", str(a), "--batch", "2", "--workers", "0", "--val-max", "2", "--threads", "2",
              "--budget-min", "100", "--max-samples", "2", "--seed", "3"]
    out = tmp_path / "run"
    assert main(["--init", str(init), "--end-to-end", "--train", str(a), str(b), "--out", str(out), *common]) == 0
    rec = load_checkpoint(out / "last.pt")["train_config"]
    assert [r["dir"] for r in rec["train"]] == [str(a), str(b)] and [r["samples_used"] for r in rec["train"]] == [4, 2]
    assert rec["data"]["train_dirs"] == [str(a), str(b)]
    cache_a, cache_b = _ipm_cache(init, a, tmp_path / "a.ipm"), _ipm_cache(init, b, tmp_path / "b.ipm")
    cached = training_pairs([str(a), str(b)], [str(cache_a), str(cache_b)], 3, None, None)
    assert isinstance(cached, JoinedPairs) and len(cached) == 6
    own_b = MapPairs(b, cache_b, 3 + 1000)[(1, 0)]
    got = cached[(5, 0)]
    assert torch.equal(got["bev"], own_b["bev"]) and torch.equal(got["target"], own_b["target"])
    assert not torch.equal(got["bev"], cached[(1, 0)]["bev"])  # sample 1 of A is not sample 1 of B
    head_only = tmp_path / "head-only"
    assert main(["--init", str(init), "--train", str(a), str(b), "--train-bev", str(cache_a), str(cache_b),
                 "--val-bev", str(cache_a), "--out", str(head_only), *common]) == 0
    rec = load_checkpoint(head_only / "last.pt")["train_config"]
    assert [r["samples_used"] for r in rec["train"]] == [4, 2]
    assert main(["--init", str(init), "--train", str(a), str(b), "--train-bev", str(cache_a), "--val-bev", "y",
                 "--out", str(tmp_path / "x"), *common]) == 2
    assert "one cache per folder" in capsys.readouterr().err


def test_map_dropout_cuts_the_training_maps_and_is_refused_where_it_cannot_run(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--map-dropout: the training pairs' maps keep part of their elements (the images and the
    target unchanged); a bad share and a set of stored deviations (whose stored tensors the
    encoder never touches) are refused with exit 2."""
    from bevloc_model.map_dropout import ElementDropout
    from bevloc_model.train_head import MapPairs

    fresh = make_dataset(tmp_path / "fresh", n=4, k=0, shard_size=4)
    full = MapPairs(fresh, _fake_cache(tmp_path / "c", 4, 0, 8), 3)
    cut = MapPairs(fresh, tmp_path / "c", 3, encoder=ElementDropout(1.0, keep=(0.0, 0.0)))
    several = 0
    for i in range(4):
        a, b = full[(i, 1)], cut[(i, 1)]
        assert torch.equal(a["target"], b["target"]) and torch.equal(a["bev"], b["bev"])
        if a["element_mask"].sum() > 1:
            several += 1
            assert b["element_mask"].sum() == 1
    assert several > 0  # the synthetic maps hold several elements, so the cut is seen
    common = ["--train-bev", str(tmp_path / "c"), "--val-bev", str(tmp_path / "c"), "--val", str(fresh),
              "--out", str(tmp_path / "run"), "--budget-min", "1"]
    for bad in ("1.5", "-0.2"):
        assert main(["--init", "none.pt", "--train", str(fresh), "--map-dropout", bad, *common]) == 2
        assert "outside [0, 1]" in capsys.readouterr().err
    if not (BUNDLE / "manifest.json").exists():
        return
    from bevloc_model.import_onnx import import_bundle

    cfg, sd = import_bundle(BUNDLE, "matching")
    init = tmp_path / "init.pt"
    torch.save({"model_config": to_dict(cfg), "model": sd}, init)
    stored = make_dataset(tmp_path / "stored", n=4, k=2, shard_size=4)
    assert main(["--init", str(init), "--end-to-end", "--train", str(stored), "--val", str(fresh),
                 "--out", str(tmp_path / "run"), "--budget-min", "1", "--map-dropout", "0.3"]) == 2
    assert "needs fresh deviations" in capsys.readouterr().err
