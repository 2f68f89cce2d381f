"""Train the matching head on cached BEV grids with fresh deviations, under a time budget.

Stage one of the matching model (model/doc/experiments.md, "Heads"): the front end (trunk, View
Relation, view fusion) is the shipped bundle's, imported by :mod:`bevloc_model.import_onnx`
and frozen, so each sample's BEV grid comes from :mod:`bevloc_model.bev_cache` and only the
head trains. Every use of a sample draws a fresh deviation (the dataset's bounds) and
re-encodes its margin map in that initial frame (:mod:`bevloc_model.map_encode`, the Rust
encoder's numpy mirror), so the head never sees the same (sample, deviation) pair twice.

    python -m bevloc_model.train_head --init runs/imported.pt \
        --train data/towns-train --train-bev data/towns-train.bev \
        --val data/towns-val --val-bev data/towns-val.bev --out runs/matching --budget-min 60
    python -m bevloc_model.train_head ... --resume runs/matching/last.pt   (or the committed
        model/checkpoints/matching.pt)

End to end (``--end-to-end``, the IPM view's matching model only): no cache; each sample
brings its six images and its rig's IPM tables, and the trunk trains with the head (at
``--trunk-lr`` times the head's learning rate; its batch norms keep their statistics):

    python -m bevloc_model.train_head --resume model/checkpoints/matching.pt --end-to-end \
        --train data/towns-train --val data/towns-val --out runs/e2e --budget-min 60

Writes ``<out>/last.pt`` (every ``--checkpoint-min`` and at the end: weights, optimizer, step,
log) and ``<out>/best.pt`` (fp16 weights, config and log; replaced when the held-out towns'
score improves), ``<out>/log.jsonl``. The budget stops the run cleanly after a checkpoint.
At the end the sigma calibration (per-axis scale: 68.3 % of held-out errors within one sigma)
is fitted on the validation set and written into ``best.pt``.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from .bev_cache import BevCache
from .checkpoint import load_checkpoint, save_atomic, weights_misfit
from .ipm import IpmSpec, ipm_tables_numpy
from .config import (ConfigError, LossConfig, ModelConfig, model_config_from_dict, parse_overrides,
                     to_dict)
from .loss import pose_loss
from .map_dropout import ElementDropout
from .network import BevLocator, build_model
from .network.matching import Grid, map_cue, matching_loss
from .shard_reader import STORED, DatasetReader, Encoder, se2_inverse

AXES = ("x", "y", "yaw")
ONE_SIGMA = 0.6827


class MapPairs(Dataset[dict[str, torch.Tensor]]):
    """(sample, key) -> cached BEV, map tensors, target, has_cue (no images decoded).

    With ``bev=None`` and an ``ipm`` spec (the end-to-end mode) a sample carries its images
    and its own rig's IPM tables instead of a cached BEV, so the trunk trains through them."""

    def __init__(self, data: str | Path, bev: str | Path | None, seed: int, limit: int | None = None,
                 ipm: IpmSpec | None = None, encoder: Encoder | None = None) -> None:
        self.reader = DatasetReader(data, mode="auto", seed=seed, encoder=encoder)
        self.limit = len(self.reader) if limit is None else min(limit, len(self.reader))
        self.bev_dir = Path(bev) if bev is not None else None
        self.ipm = ipm
        if self.bev_dir is None:
            if ipm is None:
                raise ValueError(f"{data}: neither a BEV cache nor the IPM tables to compute the BEV from images")
            self.cache = None
            self.count = self.limit
        else:
            self.cache = BevCache(self.bev_dir)
            self.count = min(self.limit, self.cache.count)
        if self.count == 0:
            raise ValueError(f"{bev or data}: no samples")

    def cached(self) -> int:
        """Samples cached now (the cache may still be growing); every sample from images."""
        if self.bev_dir is None:
            return self.limit
        done = int(json.loads((self.bev_dir / "meta.json").read_text())["done"])
        return min(self.limit, done)

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, item: tuple[int, int]) -> dict[str, torch.Tensor]:
        i, key = int(item[0]), int(item[1])
        r = self.reader
        if r.mode == "stored":
            st = r.rows(i, tuple(STORED))
            k = key % r.layout.perturbations
            out = {n: np.asarray(st[n][k]) for n in ("map", "element_mask", "vector_mask", "target", "has_cue")}
        else:
            delta, _ = r.deviation(i, key)
            mm = r.margin_map(i)
            target = se2_inverse(delta)
            enc = r.encoder()(mm.elements, mm.runs, mm.points, target)
            out = {"map": np.asarray(enc.data, np.float32), "element_mask": np.asarray(enc.element_mask, np.float32),
                   "vector_mask": np.asarray(enc.vector_mask, np.float32), "target": np.array(target, np.float32),
                   "has_cue": np.array(int(bool(enc.has_cue)), np.uint8)}
        if self.cache is not None:
            out["bev"] = self.cache.bev(i).astype(np.float32)
        else:
            assert self.ipm is not None
            rig = r.rows(i, ("vehicle_from_camera", "intrinsics"))
            t = ipm_tables_numpy(rig["vehicle_from_camera"], rig["intrinsics"], self.ipm)
            out.update({"images": r.images(i), "ipm_index": t.index, "ipm_weight": t.weight,
                        "ipm_coverage": t.coverage})
        out["sample_index"] = np.array(i, np.int64)
        return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in out.items()}


class JoinedPairs(Dataset[dict[str, torch.Tensor]]):
    """Several end-to-end training sets as one: index ``i`` is sample ``i`` of the first set,
    then of the next (``sample_index`` stays the set's own). Set ``p`` draws its deviations
    from seed ``seed + 1000 p``, so equal indices of two sets do not share a deviation.
    Each set's count is fixed here: a BEV cache still growing would move every later set's
    indices, so its samples cached after this point are not drawn (a growing cache trains
    alone, ``FreshPairs`` reading its count each epoch)."""

    def __init__(self, parts: list[MapPairs]) -> None:
        if not parts:
            raise ValueError("joined training sets need one or more sets")
        self.parts = parts
        self.starts = np.cumsum([0] + [p.count for p in parts])
        self.count = int(self.starts[-1])

    def cached(self) -> int:
        return self.count

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, item: tuple[int, int]) -> dict[str, torch.Tensor]:
        i, key = int(item[0]), int(item[1])
        if not 0 <= i < self.count:
            raise IndexError(f"sample {i} of {self.count}")
        part = int(np.searchsorted(self.starts, i, side="right")) - 1
        return self.parts[part][(i - int(self.starts[part]), key)]


def training_pairs(folders: list[str], bevs: list[str] | None, seed: int, limit: int | None,
                   ipm: IpmSpec | None, encoder: Encoder | None = None) -> MapPairs | JoinedPairs:
    """One training set, or several joined (``limit`` applies to each); ``bevs``: one BEV
    cache per folder, or None end to end; ``encoder``: the map encoder of fresh deviations
    (None: the plain one; `map_dropout.ElementDropout` for sparse maps)."""
    if bevs is not None and len(bevs) != len(folders):
        raise ValueError(f"{len(folders)} training sets and {len(bevs)} BEV caches: give one cache per set")
    caches: list[str | None] = list(bevs) if bevs is not None else [None] * len(folders)
    if len(folders) == 1:
        return MapPairs(folders[0], caches[0], seed, limit, ipm, encoder)
    return JoinedPairs([MapPairs(f, c, seed + 1000 * k, limit, ipm, encoder)
                        for k, (f, c) in enumerate(zip(folders, caches))])


class FreshPairs(torch.utils.data.Sampler[tuple[int, int]]):
    """Epoch e: a permutation of the samples cached so far (``count()``, read at the start of
    each epoch, so training can start while the cache is still being built), from (seed, e),
    each with deviation key e."""

    def __init__(self, count: Callable[[], int], seed: int, epoch: int = 0, start: int = 0) -> None:
        self.count, self.seed, self.epoch, self.start = count, seed, epoch, start

    def __iter__(self):  # type: ignore[override]
        while True:
            perm = np.random.default_rng([self.seed, self.epoch]).permutation(self.count())
            for i in perm[self.start :]:
                yield (int(i), self.epoch)
            self.epoch, self.start = self.epoch + 1, 0

    def __len__(self) -> int:
        return 2**62


# The front end's modules: frozen while the head trains on cached BEV grids.
FRONT = ("trunk", "head.vrm", "head.vfm", "head.seg")


def _frozen_front(model: BevLocator) -> list[torch.nn.Parameter]:
    """Freezes the front end; returns the head's parameters (the matching head, or for the
    regression A/B the paper's reduction CNN, map encoder, transformer and pose decoder)."""
    params = []
    for name, p in model.named_parameters():
        train = not any(name == f or name.startswith(f + ".") for f in FRONT)
        p.requires_grad_(train)
        if train:
            params.append(p)
    return params


def _frozen_trunk_bn(model: BevLocator) -> list[torch.nn.Parameter]:
    """The end-to-end mode: every parameter but the auxiliary seg head's trains; the trunk's
    batch norms keep their statistics (``model.trunk.eval()`` in the loop), so only its
    weights move. Returns the trunk's parameters (they get their own learning rate)."""
    trunk = []
    for name, p in model.named_parameters():
        aux = name.startswith("head.seg.")
        p.requires_grad_(not aux)
        if name.startswith("trunk."):
            trunk.append(p)
    return trunk


def bev_of(model: BevLocator, b: dict[str, torch.Tensor]) -> torch.Tensor:
    """A batch's BEV grid: the cached one, or (end to end) the trunk's features on the ground
    with each sample's IPM tables."""
    if "bev" in b:
        return b["bev"]
    feats = model.features(b["images"])
    return model.head.vfm.fuse(model.head.stacked_topviews(feats), b["ipm_index"], b["ipm_weight"], b["ipm_coverage"])


# How far a cached IPM grid may be from the model's own (relative to the grid's largest
# value): fp16 storage and fp16 checkpoint weights stay well inside it (measured: 0.0039
# absolute); a trunk trained further (end to end) does not.
CACHE_TRUNK_TOL = 0.02


@torch.no_grad()
def check_cache_trunk(model: BevLocator, data: str | Path, cache_dir: str | Path, src: str,
                      samples: tuple[int, ...] = (0, 1)) -> float:
    """Refuses (``ValueError`` naming the cache) an IPM cache that another trunk than the
    model's made: the head would train on BEV grids the shipped model never computes (a
    cache from the imported bundle under a checkpoint whose trunk trained end to end).
    Recomputes the given samples from their images; returns the largest relative difference."""
    cfg = model.cfg
    pairs = MapPairs(data, None, seed=0, ipm=IpmSpec.from_model(cfg))
    cache = BevCache(Path(cache_dir))
    was_training = model.training
    model.eval()
    worst = 0.0
    try:
        for i in samples:
            if i >= min(cache.count, pairs.count):
                continue
            b = {k: v[None].to(next(model.parameters()).device) for k, v in pairs[(i, 0)].items()}
            ours = bev_of(model, b)[0].float().cpu().numpy()
            cached = cache.bev(i).astype(np.float32)
            rel = float(np.abs(ours - cached).max() / max(float(np.abs(cached).max()), 1e-6))
            worst = max(worst, rel)
            if rel > CACHE_TRUNK_TOL:
                raise ValueError(
                    f"{cache_dir}: its BEV grids come from another trunk than {src}'s (sample {i}: largest "
                    f"difference {rel:.3f} of the grid's range, tolerance {CACHE_TRUNK_TOL}); rebuild it with "
                    f"python -m bevloc_model.ipm_cache --init {src} --data {data} --out CACHE, or train --end-to-end")
    finally:
        model.train(was_training)
    return worst


def run_head(model: BevLocator, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """(delta, sigma, logits) of a batch from its BEV; sigma and logits only for the
    matching head."""
    bev = bev_of(model, b)
    if model.head.matching is not None:
        mo = model.head.matching(bev, b["map"], b["element_mask"], b["vector_mask"])
        return mo.delta, mo.sigma, mo.logits
    return model.head.from_bev(bev, b["map"], b["element_mask"], b["vector_mask"]).delta, None, None


@torch.no_grad()
def predict(model: BevLocator, loader: DataLoader, limit: int | None = None) -> dict[str, np.ndarray]:
    model.eval()
    outs: dict[str, list[np.ndarray]] = {"delta": [], "sigma": [], "target": [], "has_cue": [], "var": [],
                                         "map_cue": []}
    seen = 0
    m = model.head.matching
    dev = next(model.parameters()).device
    for b in loader:
        b = {k: v.to(dev) for k, v in b.items()}
        delta, sigma, logits = run_head(model, b)
        if m is not None and logits is not None and sigma is not None:
            p = torch.softmax(logits, 1)
            mean = p @ m.coords
            outs["var"].append((p @ (m.coords**2) - mean**2).clamp(min=0).cpu().numpy())
            outs["sigma"].append(sigma.cpu().numpy())
            outs["map_cue"].append(map_cue(b["map"], b["vector_mask"], b["element_mask"]).cpu().numpy())
        outs["delta"].append(delta.cpu().numpy())
        outs["target"].append(b["target"].cpu().numpy())
        outs["has_cue"].append(b["has_cue"].cpu().numpy())
        seen += len(b["target"])
        if limit is not None and seen >= limit:
            break
    return {k: np.concatenate(v) for k, v in outs.items() if v}


def summarize(pred: dict[str, np.ndarray]) -> dict[str, Any]:
    err = np.abs(pred["delta"] - pred["target"])
    err[:, 2] = np.degrees(err[:, 2])
    init = np.abs(pred["target"]).copy()
    init[:, 2] = np.degrees(init[:, 2])
    cue = pred["has_cue"].reshape(-1).astype(bool)
    out: dict[str, Any] = {"n": int(len(err)), "cue_frac": float(cue.mean())}
    for j, a in enumerate(AXES):
        out[f"mae_{a}"] = float(err[:, j].mean())
        out[f"p90_{a}"] = float(np.quantile(err[:, j], 0.9))
        out[f"init_{a}"] = float(init[:, j].mean())
        if cue.any():
            out[f"mae_{a}_cue"] = float(err[cue, j].mean())
        if (~cue).any():
            out[f"mae_{a}_nocue"] = float(err[~cue, j].mean())
    # One number to select on: each axis relative to its initial error.
    out["score"] = float(sum(out[f"mae_{a}"] / max(out[f"init_{a}"], 1e-9) for a in AXES) / 3)
    return out


def _fit_axis_scales(err: np.ndarray, var: np.ndarray, floor: tuple[float, float, float]) -> np.ndarray:
    """Per-axis scale s with 68.3 % of |error| within sqrt(s^2 var + floor^2)."""
    scales = []
    for j in range(3):
        lo, hi = 1e-3, 100.0
        for _ in range(60):  # bisection on the coverage, monotone in s
            s = math.sqrt(lo * hi)
            cov = float((err[:, j] <= np.sqrt(s * s * var[:, j] + floor[j] ** 2)).mean())
            lo, hi = (s, hi) if cov < ONE_SIGMA else (lo, s)
        scales.append(math.sqrt(lo * hi))
    return np.asarray(scales, np.float32)


def fit_sigma_scale(pred: dict[str, np.ndarray], floor: tuple[float, float, float]) -> np.ndarray:
    """The head's ``sigma_scale`` [2, 3]: per axis, the scale that puts 68.3 % of the errors
    within one sigma, fitted separately on the pairs whose map has no longitudinal cue (row 0)
    and on those with one (row 1, ``map_cue``). A group with fewer than
    ``MIN_CALIBRATION_PAIRS`` pairs (or predictions without ``map_cue``) takes the scale of all
    pairs: a coverage quantile from a handful of pairs is noise."""
    err = np.abs(pred["delta"] - pred["target"])
    var = pred["var"]
    every = _fit_axis_scales(err, var, floor)
    cue = pred["map_cue"].reshape(-1) > 0.5 if "map_cue" in pred else None
    rows = []
    for group in (False, True):
        sel = None if cue is None else cue == group
        if sel is None or int(sel.sum()) < MIN_CALIBRATION_PAIRS:
            rows.append(every)
        else:
            rows.append(_fit_axis_scales(err[sel], var[sel], floor))
    return np.stack(rows)


def calibrated_sigma(var: np.ndarray, scale: np.ndarray, floor: tuple[float, float, float],
                     map_cue: np.ndarray | None = None) -> np.ndarray:
    """The sigma :meth:`MatchingHead.readout` gives for posterior variances ``var`` [n, 3]
    under ``scale``: one row [3] for all pairs, or the head's [2, 3] picked per pair by
    ``map_cue`` (row 1 where the map holds a cue). The poses do not depend on the scale, so a
    calibration needs one pass of the network, not one per scale tried."""
    s = np.asarray(scale, np.float64)
    if s.ndim == 2:
        if map_cue is None:
            raise ValueError("a per-cue scale [2, 3] needs map_cue")
        s = s[(np.asarray(map_cue).reshape(-1) > 0.5).astype(int)]
    return np.sqrt(var * s**2 + np.asarray(floor, np.float64) ** 2)


def coverage(pred: dict[str, np.ndarray], select: np.ndarray | None = None) -> list[float]:
    """Per axis, the share of |error| within sigma (of the pairs in ``select``, default all)."""
    err = np.abs(pred["delta"] - pred["target"]) <= pred["sigma"]
    if select is not None:
        err = err[select]
    return [float(err[:, j].mean()) if len(err) else float("nan") for j in range(3)]


MIN_CALIBRATION_PAIRS = 50
SIGMA_FLOOR = (0.02, 0.02, math.radians(0.05))  # m, m, rad: below what the grid resolves


def calibrate_sigma(model: BevLocator, val_loader: DataLoader) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Fits the matching head's per-axis sigma scale on held-out pairs (68.3 % of errors
    within one sigma, with and without a longitudinal cue in the map: :func:`fit_sigma_scale`)
    and stores it in the head; returns the record for the checkpoint and
    the calibrated head's predictions on those pairs (its coverage pass, reusable: the
    poses do not depend on the scale)."""
    m = model.head.matching
    if m is None:
        raise ValueError("sigma calibration needs the matching head")
    dev = m.sigma_scale.device
    m.sigma_floor.copy_(torch.tensor(SIGMA_FLOOR, device=dev))
    m.sigma_scale.fill_(1.0)
    pred = predict(model, val_loader)
    scale = fit_sigma_scale(pred, SIGMA_FLOOR)
    m.sigma_scale.copy_(torch.from_numpy(scale).float().to(dev))
    # The calibrated head's sigma on the same pairs, from the pass just made (closed form).
    calibrated = {**pred, "sigma": calibrated_sigma(pred["var"], scale, SIGMA_FLOOR, pred["map_cue"])}
    cue = pred["map_cue"].reshape(-1) > 0.5
    # The same pairs under one scale for all (the calibration before the per-cue rows), for
    # the record: what the rows change on the towns.
    one = _fit_axis_scales(np.abs(pred["delta"] - pred["target"]), pred["var"], SIGMA_FLOOR)
    one_sigma = {**pred, "sigma": calibrated_sigma(pred["var"], one, SIGMA_FLOOR)}
    record = {"scale": m.sigma_scale.tolist(), "scale_rows": ["no longitudinal cue in the map", "cue in the map"],
              "floor": list(SIGMA_FLOOR), "coverage_val": coverage(calibrated),
              "coverage_val_no_cue": coverage(calibrated, ~cue), "coverage_val_cue": coverage(calibrated, cue),
              "one_scale": {"scale": one.tolist(), "coverage_val_no_cue": coverage(one_sigma, ~cue),
                            "coverage_val_cue": coverage(one_sigma, cue)},
              "pairs": int(len(pred["delta"])), "pairs_cue": int(cue.sum())}
    return record, calibrated


def _fp16_payload(model: BevLocator) -> dict[str, Any]:
    sd = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    return {"model": sd, "model_config": to_dict(model.cfg)}


def _git_commit() -> str | None:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def data_record(folder: str | Path, used: int) -> dict[str, Any]:
    """What the manifest records of a dataset: its seed, places, sample counts."""
    meta = DatasetReader(folder, mode="auto").meta
    pl = meta.get("places") or {}
    names = pl.get("places") or []
    places = {"count": len(names), "first": names[0], "last": names[-1], "per_place": pl.get("per_place")} if names else None
    return {"dir": str(folder), "seed": meta.get("seed"), "places": places,
            "map": (meta.get("map") or {}).get("name"), "samples_used": used}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--init", help="imported front end (import_onnx) or any matching checkpoint")
    ap.add_argument("--pose-head", choices=("matching", "regression"), default=None,
                    help="with --init: the head to train (default: the init file's)")
    ap.add_argument("--view", choices=("linear", "ipm"), default=None,
                    help="with --init: the view module (default: the init file's); ipm needs an IPM "
                         "cache (bevloc_model.ipm_cache) as --train-bev and --val-bev")
    ap.add_argument("--resume", help="a last.pt or committed checkpoint to continue from")
    ap.add_argument("--set", action="append", default=[],
                    help="model config override, e.g. matching.feat_dim=16 for a fresh head; with --resume "
                         "only keys that leave every weight's name and shape as they are (a readout key)")
    ap.add_argument("--symmetric-shifts", action="store_true",
                    help="read the softmax over the hypotheses symmetric about the initial pose "
                         "(the same as --set matching.symmetric_shifts=true)")
    ap.add_argument("--train", required=True, nargs="+",
                    help="training set folder; several train as one set, e.g. the towns of two seeds, "
                         "so a resumed run adds data instead of replacing it")
    ap.add_argument("--train-bev", nargs="+",
                    help="the training sets' BEV caches, one per --train folder in its order (not with --end-to-end)")
    ap.add_argument("--val", required=True)
    ap.add_argument("--val-bev", help="the validation set's BEV cache (not with --end-to-end)")
    ap.add_argument("--end-to-end", action="store_true",
                    help="train the trunk too, through the IPM view, from the images (no BEV cache)")
    ap.add_argument("--trunk-lr", type=float, default=0.3,
                    help="the trunk's learning rate as a fraction of --lr (--end-to-end)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--budget-min", type=float, required=True, help="stop (after a checkpoint) after this long")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--total-samples", type=int, default=400_000, help="cosine schedule length")
    ap.add_argument("--new-cycle", action="store_true",
                    help="with --resume: a fresh warm-up and cosine schedule of --total-samples from the "
                         "resumed position (a run that ended on the schedule's floor learns again)")
    ap.add_argument("--max-samples", type=int, default=None, help="stop after this many (the A/B's equal budget)")
    ap.add_argument("--train-limit", type=int, default=None,
                    help="train on the first N samples only (an A/B on the same data while a cache grows)")
    ap.add_argument("--mean-weight", type=float, default=1.0)
    ap.add_argument("--val-every-min", type=float, default=10.0)
    ap.add_argument("--val-max", type=int, default=1000)
    ap.add_argument("--checkpoint-min", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--map-dropout", type=float, default=0.0,
                    help="share of training pairs whose map keeps only part of its elements (map_dropout.py)")
    ap.add_argument("--map-dropout-keep", type=float, nargs=2, default=(0.1, 0.6), metavar=("LOW", "HIGH"),
                    help="the share of elements such a pair keeps, uniform in [LOW, HIGH]")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args(argv)
    if not a.end_to_end and (a.train_bev is None or a.val_bev is None):
        print("error: give --train-bev and --val-bev (the BEV caches), or --end-to-end", file=sys.stderr)
        return 2
    if not a.end_to_end and len(a.train_bev) != len(a.train):
        print(f"error: {len(a.train)} --train folders and {len(a.train_bev)} --train-bev caches: "
              "give one cache per folder, in the same order", file=sys.stderr)
        return 2
    try:
        dropout = ElementDropout(a.map_dropout, tuple(a.map_dropout_keep), a.seed) if a.map_dropout != 0 else None
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    t_start = time.time()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)

    state: dict[str, Any] = {"step": 0, "samples": 0, "epoch": 0, "start": 0, "best": None, "log": [],
                             "cycle_start": 0}
    src = a.resume or a.init
    if src is None:
        print("error: give --init (imported front end) or --resume", file=sys.stderr)
        return 2
    ck = torch.load(src, map_location="cpu", weights_only=False) if not a.resume else load_checkpoint(src)
    mc = copy.deepcopy(ck["model_config"])
    if a.pose_head is not None and not a.resume:
        mc["pose_head"] = a.pose_head
    if a.view is not None and not a.resume:
        mc["view"] = a.view
    if a.symmetric_shifts:
        a.set = [*a.set, "matching.symmetric_shifts=true"]
    try:
        overrides = parse_overrides(a.set)
        cfg: ModelConfig = model_config_from_dict(mc, f"{src}:model_config", overrides)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if a.resume and a.set:
        # A resumed run continues its checkpoint's weights (and optimizer state): only keys
        # that keep every tensor's name and shape.
        misfit = weights_misfit(cfg, ck["model"])
        if misfit is not None:
            print(f"error: --set {' '.join(a.set)} changes the weights of {src}, which --resume continues "
                  f"({misfit}); start a fresh head with --init instead", file=sys.stderr)
            return 2
    if a.end_to_end and (cfg.view != "ipm" or cfg.pose_head != "matching"):
        print(f"error: --end-to-end trains the IPM view's matching model; {src} is view {cfg.view}, "
              f"head {cfg.pose_head}", file=sys.stderr)
        return 2
    model = build_model(cfg)
    weights = ck["model"]
    if a.set:
        # A head of other widths starts fresh where its shapes changed; the rest carries over.
        own = model.state_dict()
        changed = [k for k, v in weights.items() if k in own and own[k].shape != v.shape]
        weights = {k: v for k, v in weights.items() if k not in changed}
        if changed:
            print(f"--set: {len(changed)} tensors of {src} start fresh (their shapes changed)")
    if cfg.view != ck["model_config"].get("view", "linear"):
        # Another view module: the trunk carries over; the View Relation weights have no
        # place, and the heads that read the BEV (seg, matching) see other channels.
        own = model.state_dict()
        weights = {k: v for k, v in weights.items() if k in own and own[k].shape == v.shape}
        print(f"view {cfg.view}: {len(ck['model']) - len(weights)} tensors of {src} left out")
    missing, unexpected = model.load_state_dict(weights, strict=False)
    if any(k.startswith("head.vrm.") for k in missing):
        # The View Relation Module is frozen here: fresh, it would feed the head noise.
        print(f"error: {src} has no View Relation weights (an IPM import?): train the linear view from a "
              f"linear bundle's import, or give --view ipm", file=sys.stderr)
        return 2
    if unexpected:
        print(f"error: {src}: weights the model does not have: {unexpected[:5]}", file=sys.stderr)
        return 2
    # A CUDA GPU when there is one (the same command runs there), else the CPU threads.
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    model.to(device)
    if a.end_to_end:
        trunk_params = _frozen_trunk_bn(model)
        trunk_ids = {id(p) for p in trunk_params}
        params = [p for p in model.parameters() if p.requires_grad]
        groups = [{"params": [p for p in params if id(p) not in trunk_ids], "lr_mult": 1.0},
                  {"params": trunk_params, "lr_mult": a.trunk_lr}]
    else:
        params = _frozen_front(model)
        groups = [{"params": params, "lr_mult": 1.0}]
    opt = torch.optim.AdamW(groups, lr=a.lr, weight_decay=1e-4)
    if a.resume:
        if "optimizer" in ck:
            try:
                opt.load_state_dict(ck["optimizer"])
            except ValueError:
                # A head-only run's state resumed end to end (or back): other parameter groups.
                print(f"{src}: its optimizer state has other parameter groups; the optimizer starts fresh")
            for g in opt.param_groups:  # the multipliers are this run's, not the checkpoint's
                g["lr_mult"] = a.trunk_lr if g is opt.param_groups[-1] and a.end_to_end else 1.0
        state.update({k: ck["train_state"][k] for k in state if k in ck.get("train_state", {})})
        if a.new_cycle:
            state["cycle_start"] = state["samples"]
        print(f"resumed from {src} at step {state['step']} ({state['samples']} samples)")
    elif missing:
        print(f"initialised from {src}; fresh: {len(missing)} tensors (the head)")

    spec = IpmSpec.from_model(cfg) if a.end_to_end else None
    train = training_pairs(a.train, None if a.end_to_end else a.train_bev, a.seed, a.train_limit, spec, dropout)
    parts = train.parts if isinstance(train, JoinedPairs) else [train]
    stored = [f for f, p in zip(a.train, parts) if p.reader.mode == "stored"]
    if dropout is not None and stored:
        # A set of stored deviations reads its stored map tensors: the encoder, and so the
        # dropout, would never run.
        print(f"error: --map-dropout needs fresh deviations; {stored[0]} stores its perturbations", file=sys.stderr)
        return 2
    val = MapPairs(a.val, None if a.end_to_end else a.val_bev, a.seed, None, spec)
    if not a.end_to_end and cfg.view == "ipm":
        try:
            for d, c in (*zip(a.train, a.train_bev), (a.val, a.val_bev)):
                check_cache_trunk(model, d, c, src)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    grid = Grid.of(cfg)
    sampler = FreshPairs(train.cached, a.seed, state["epoch"], state["start"])
    loader = DataLoader(train, batch_size=a.batch, sampler=sampler, num_workers=a.workers,
                        persistent_workers=a.workers > 0, prefetch_factor=4 if a.workers > 0 else None)
    val_pairs = [(i, 0) for i in range(min(val.count, a.val_max))]
    val_loader = DataLoader(val, batch_size=32, sampler=val_pairs, num_workers=0)
    train_config = {"trainer": "bevloc_model.train_head", "args": vars(a), "commit": _git_commit(),
                    "data": {"train_dir": str(a.train[0]), "val_dir": str(a.val),
                             **({"train_dirs": [str(f) for f in a.train]} if len(a.train) > 1 else {})}}
    # What the resumed or initialising weights were trained on before, so the provenance names
    # every dataset (an --init from a trained checkpoint carries its runs too; an imported
    # front end has none).
    earlier: list[dict[str, Any]] = [*ck.get("earlier_runs", []), *([ck["train_config"]] if "train_config" in ck else [])]

    def train_record() -> dict[str, Any] | list[dict[str, Any]]:
        # One set: its record, as before; several: one record each.
        if isinstance(train, JoinedPairs):
            return [data_record(f, pt.count) for f, pt in zip(a.train, train.parts)]
        return data_record(a.train[0], train.cached())

    def provenance() -> dict[str, Any]:
        return {"step": state["step"], "samples_seen": state["samples"], "earlier_runs": earlier,
                "train_config": {**train_config, "train": train_record(),
                                 "val": data_record(a.val, len(val_pairs))}}

    logf = open(out / "log.jsonl", "a")
    warm = 200

    def lr_at(samples: int) -> float:
        into = samples - state.get("cycle_start", 0)
        f = min(1.0, (into / a.batch + 1) / warm)
        prog = min(1.0, into / a.total_samples)
        return a.lr * f * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * prog)))

    def save_last() -> None:
        save_atomic({**_fp16_payload(model), **provenance(), "optimizer": opt.state_dict(),
                     "train_state": dict(state)}, out / "last.pt")

    def validate() -> dict[str, Any]:
        s = summarize(predict(model, val_loader))
        s.update({"step": state["step"], "samples": state["samples"], "minutes": (time.time() - t_start) / 60})
        model.train()
        model.trunk.eval()  # its batch norms keep their statistics (end to end too)
        if state["best"] is None or s["score"] < state["best"]["score"]:
            state["best"] = s
            save_atomic({**_fp16_payload(model), **provenance(), "train_state": dict(state), "val": s},
                        out / "best.pt")
        logf.write(json.dumps({"val": s}) + "\n")
        logf.flush()
        print("val " + " ".join(f"{k}={v:.3f}" for k, v in s.items() if isinstance(v, float)), flush=True)
        return s

    model.train()
    model.trunk.eval()
    last_val = last_ck = time.time()
    run_loss: list[float] = []
    for batch in loader:
        for g in opt.param_groups:
            g["lr"] = lr_at(state["samples"]) * g["lr_mult"]
        batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=device.type == "cuda"):
            if model.head.matching is not None:
                mo = model.head.matching(bev_of(model, batch), batch["map"], batch["element_mask"],
                                         batch["vector_mask"])
                loss, parts = matching_loss(mo, batch["target"], grid, cfg.target_scale(), a.mean_weight)
            else:  # the paper's head, for the A/B: its normalised Smooth-L1 (loss.py)
                delta = model.head.from_bev(bev_of(model, batch), batch["map"], batch["element_mask"],
                                            batch["vector_mask"]).delta
                loss, *_ = pose_loss(delta, batch["target"], torch.tensor(cfg.target_scale()), LossConfig())
                parts = {}
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 5.0)
        opt.step()
        state["step"] += 1
        state["samples"] += len(batch["target"])
        pos = state["samples"]
        # A resumed run starts the epoch after the one in progress: fresh deviations, none
        # repeated (the loader prefetches, so a position inside an epoch would be inexact).
        state["epoch"], state["start"] = sampler.epoch + 1, 0
        run_loss.append(float(loss.detach()))
        if state["step"] % 25 == 0:
            rec = {"step": state["step"], "samples": pos, "loss": float(np.mean(run_loss)), **parts,
                   "lr": lr_at(pos),
                   "minutes": (time.time() - t_start) / 60}
            run_loss.clear()
            logf.write(json.dumps(rec) + "\n")
            logf.flush()
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in rec.items()), flush=True)
        now = time.time()
        over = (now - t_start) / 60 >= a.budget_min or (a.max_samples is not None and pos >= a.max_samples)
        if now - last_val >= a.val_every_min * 60 or over:
            validate()
            last_val = time.time()
        if now - last_ck >= a.checkpoint_min * 60 or over:
            save_last()
            last_ck = time.time()
        if over:
            break
    logf.close()
    if model.head.matching is None:
        return 0
    if not (out / "best.pt").exists():
        # A resumed run keeps the checkpoint's best score: no validation of this run beat it.
        print(f"no validation beat the resumed checkpoint's score {state['best']['score']:.4f}: "
              f"{out / 'best.pt'} not written", flush=True)
        return 0
    # Calibrate sigma on the held-out towns with the best weights and store it in best.pt,
    # keeping its provenance (earlier_runs, train_config).
    best = load_checkpoint(out / "best.pt")
    model.load_state_dict(best["model"])
    model.to(device)
    calib, _ = calibrate_sigma(model, val_loader)
    kept = {k: v for k, v in best.items() if k not in ("model", "model_config", "optimizer", "sigma_calibration")}
    save_atomic({**_fp16_payload(model), **kept, "sigma_calibration": calib}, out / "best.pt")
    print(f"sigma scale {calib['scale']} -> coverage on val {calib['coverage_val']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
