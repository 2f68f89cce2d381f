"""The fused BEV grid of every sample of a dataset, through a shipped bundle's front end.

The BEV features (trunk x 6, View Relation, view fusion) depend on the images and the rig
only, not on the initial-pose deviation, which only moves the map. While the front end is
frozen (the matching head's first stage, ``model/doc/experiments.md`` "Heads"), each sample's BEV is
computed once, here, through onnxruntime exactly as the runtime computes it, and the head
then trains on fresh deviations at a fraction of the cost of the whole network.

    python -m bevloc_model.bev_cache --bundle model/artifacts/edge/f32 --data data/towns-train \
        --out data/towns-train.bev [--limit N] [--threads 2]

writes ``<out>/bev.f16`` (float16 [count, C, rows, cols], row-major) and ``<out>/meta.json``
(the front end's file hashes, dataset, shape, count done). Resumable: rerunning continues after the last
finished block. Needs numpy and onnxruntime only.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .config import model_config_from_dict
from .onnx_runner import OnnxPair
from .shard_reader import DatasetReader
from .view_tables import view_spec, view_tables

BLOCK = 64  # samples between progress saves
FRONT_END_FILES = ("trunk", "view")  # the bundle files that make the BEV grid


class BevCache:
    """A finished (or partial) cache: ``bev(i)`` float16 [C, rows, cols]."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.meta: dict[str, Any] = json.loads((self.folder / "meta.json").read_text())
        shape = tuple(self.meta["shape"])
        self.data = np.memmap(self.folder / "bev.f16", dtype=np.float16, mode="r", shape=shape)
        self.count = int(self.meta["done"])

    def bev(self, i: int) -> np.ndarray:
        # Not checked against ``count``: a trainer may read rows cached after it opened this.
        if not 0 <= i < self.data.shape[0]:
            raise IndexError(f"{self.folder}: sample {i} outside the cache ({self.data.shape[0]} rows)")
        return np.asarray(self.data[i])


def build(bundle: Path, data: Path, out: Path, limit: int | None, threads: int) -> int:
    pair = OnnxPair.open(bundle, threads)
    cfg = model_config_from_dict(pair.manifest["model_config"])
    spec = view_spec(cfg)  # the bundle's view: its own tables
    reader = DatasetReader(data, mode="auto")
    count = len(reader) if limit is None else min(limit, len(reader))
    shape = (count, int(pair.manifest["feature_map"]["shape"][1]), cfg.bev.rows, cfg.bev.cols)
    # The grids come from the trunk and the view alone: a head-only ship leaves the cache valid.
    front = {k: v["sha256"] for k, v in pair.manifest["files"].items() if k in FRONT_END_FILES}
    meta = {"bundle": str(bundle), "front_end_sha256": front,
            "data": str(data), "shape": list(shape), "done": 0}

    def row(i: int) -> np.ndarray:
        rig = reader.rows(i, ("vehicle_from_camera", "intrinsics"))
        tables = view_tables(spec, rig["vehicle_from_camera"], rig["intrinsics"])
        return pair.bev(pair.features(reader.images(i)), tables)[0]

    fill(out, meta, "front_end_sha256", row)
    return 0


def fill(out: Path, meta: dict[str, Any], source_key: str, row: Callable[[int], np.ndarray]) -> None:
    """Writes ``row(i)`` as float16 for every sample of ``meta["shape"]`` into ``out/bev.f16``,
    saving ``meta`` (with ``done``) every ``BLOCK`` samples; continues after the last finished
    block of an earlier run whose shape and ``meta[source_key]`` (what made the grids) match."""
    shape = tuple(meta["shape"])
    count = shape[0]
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "meta.json"
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        if old["shape"] == meta["shape"] and old.get(source_key) == meta[source_key]:
            meta["done"] = int(old["done"])
    mode = "r+" if (out / "bev.f16").exists() and meta["done"] > 0 else "w+"
    arr = np.memmap(out / "bev.f16", dtype=np.float16, mode=mode, shape=shape)
    t0, start = time.time(), meta["done"]
    for i in range(start, count):
        arr[i] = row(i).astype(np.float16)
        if (i + 1) % BLOCK == 0 or i + 1 == count:
            arr.flush()
            meta["done"] = i + 1
            meta_path.write_text(json.dumps(meta, indent=1))
            rate = (i + 1 - start) / max(time.time() - t0, 1e-9)
            print(f"{out}: {i + 1}/{count} ({rate:.1f} samples/s)", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bundle", default="model/artifacts/edge/f32")
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    return build(Path(a.bundle), Path(a.data), Path(a.out), a.limit, a.threads)


if __name__ == "__main__":
    sys.exit(main())
