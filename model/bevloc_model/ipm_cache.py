"""The IPM BEV grid of every sample, through a frozen trunk (torch), for the matching head.

Like :mod:`bevloc_model.bev_cache` (same files, read by :class:`bevloc_model.bev_cache.BevCache`),
with the IPM view (:mod:`bevloc_model.ipm`) in place of the View Relation Module: the trunk's
1/8 stage and its 1/16 output at 1/8 (``network/trunk.py``), put on the ground with each
sample's own extrinsics and intrinsics. The trunk is the imported shipped one
(:mod:`bevloc_model.import_onnx`), frozen, so the BEV depends on the images and rig only.

    python -m bevloc_model.ipm_cache --init runs/imported.pt --data data/towns-train \
        --out data/towns-train.ipm [--limit N] [--threads 1]

Resumable: rerunning continues after the last finished block.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .bev_cache import fill
from .config import model_config_from_dict, to_dict
from .ipm import IpmSpec, ipm_tables_numpy
from .network import build_model
from .network.model import bev_channels
from .shard_reader import DatasetReader

def ipm_config(init: dict[str, Any]) -> dict[str, Any]:
    """The init checkpoint's model config with the IPM view and the matching head."""
    mc = dict(init["model_config"])
    mc["view"], mc["pose_head"] = "ipm", "matching"
    return mc


def trunk_state(init: dict[str, Any]) -> dict[str, torch.Tensor]:
    return {k: v for k, v in init["model"].items() if k.startswith("trunk.")}


def build(init_path: Path, data: Path, out: Path, limit: int | None, threads: int) -> int:
    torch.set_num_threads(threads)
    init = torch.load(init_path, map_location="cpu", weights_only=False)
    cfg = model_config_from_dict(ipm_config(init), f"{init_path}:model_config")
    model = build_model(cfg)
    model.trunk.load_state_dict({k[len("trunk."):]: v for k, v in trunk_state(init).items()})
    model.eval()
    spec = IpmSpec.from_model(cfg)
    reader = DatasetReader(data, mode="auto")
    count = len(reader) if limit is None else min(limit, len(reader))
    shape = (count, bev_channels(cfg), cfg.bev.rows, cfg.bev.cols)
    h = hashlib.sha256()
    for k, v in sorted(trunk_state(init).items()):
        h.update(k.encode())
        h.update(v.float().numpy().tobytes())
    meta = {"view": "ipm", "init": str(init_path), "trunk_sha256": h.hexdigest(), "data": str(data),
            "shape": list(shape), "model_config": to_dict(cfg), "done": 0}

    @torch.no_grad()
    def row(i: int) -> np.ndarray:
        rig = reader.rows(i, ("vehicle_from_camera", "intrinsics"))
        t = ipm_tables_numpy(rig["vehicle_from_camera"], rig["intrinsics"], spec)
        images = torch.from_numpy(np.ascontiguousarray(reader.images(i)))[None]
        stacked = model.head.stacked_topviews(model.features(images))
        bev = model.head.vfm.fuse(stacked, torch.from_numpy(t.index)[None], torch.from_numpy(t.weight)[None],
                                  torch.from_numpy(t.coverage)[None])
        return bev[0].numpy()

    fill(out, meta, "trunk_sha256", row)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--init", default="runs/imported.pt")
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    return build(Path(a.init), Path(a.data), Path(a.out), a.limit, a.threads)


if __name__ == "__main__":
    sys.exit(main())
