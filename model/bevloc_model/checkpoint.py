"""Checkpoints: written atomically, read with clear errors.

A checkpoint is a ``torch.save`` dict with ``format = "bevloc-checkpoint"``, the model's state
dict, its model config (so a checkpoint alone rebuilds the network, pruned widths included) and,
for training checkpoints, optimizer, scheduler, step, epoch position and RNG states.

Atomic: written to a temporary file in the same folder, fsynced, then renamed over the
target, so a kill at any moment leaves either the old or the new checkpoint, never half of
one. A missing, truncated or foreign file is a :class:`CheckpointError` naming the path.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from .config import ModelConfig, model_config_from_dict, to_dict
from .network import BevLocator, build_model

FORMAT = "bevloc-checkpoint"
VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used; the message names the file."""


def save_atomic(payload: dict[str, Any], path: str | Path) -> None:
    """``torch.save`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "version": VERSION, **payload}
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Reads and checks a checkpoint written by :func:`save_atomic`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        ck = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as e:  # truncated zip, wrong magic, unpickling error...
        raise CheckpointError(f"{path}: corrupted or not a checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a bevloc checkpoint (format {ck.get('format') if isinstance(ck, dict) else type(ck).__name__!r})")
    if ck.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {ck.get('version')}, this code reads {VERSION}")
    for key in ("model", "model_config"):
        if key not in ck:
            raise CheckpointError(f"{path}: checkpoint has no '{key}'")
    return ck


def model_payload(model: BevLocator) -> dict[str, Any]:
    """The part of a checkpoint that rebuilds the model."""
    return {"model": model.state_dict(), "model_config": to_dict(model.cfg)}


def load_model(path: str | Path, map_location: str | torch.device = "cpu") -> tuple[BevLocator, dict[str, Any]]:
    """The model of a checkpoint (eval mode) and the whole checkpoint dict."""
    ck = load_checkpoint(path, map_location)
    cfg: ModelConfig = model_config_from_dict(ck["model_config"], f"{path}:model_config")
    model = build_model(cfg)
    try:
        model.load_state_dict(ck["model"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit its model config ({e})") from None
    return model.eval(), ck


def weights_misfit(cfg: ModelConfig, weights: dict[str, Any]) -> str | None:
    """Why ``weights`` do not load strictly into the model ``cfg`` builds (other names or
    shapes), or None when they do: the test that a config change (a readout key such as
    ``matching.symmetric_shifts``) leaves a checkpoint's weights as they are."""
    try:
        build_model(cfg).load_state_dict(weights)
    except RuntimeError as e:
        return str(e).splitlines()[0] if str(e) else type(e).__name__
    return None
