"""Localization metrics, as in the paper's tables: MAE and 90th percentile of the
longitudinal, lateral and yaw error, computed in the true vehicle frame.

A prediction ``p`` is an estimate of ``init_from_true`` (the target ``t``). The refined pose
is ``world_from_init * p``; its error is ``world_from_true^-1 * world_from_init * p = t^-1 * p``,
whose x is the longitudinal error (m), y the lateral error (m) and yaw the heading error. The
unrefined initial pose is ``p = 0`` (its error is the perturbation itself).

Shared by training-time validation and :mod:`bevloc_model.evaluate` (torch and ONNX), so the
numbers are computed by one piece of code.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray


def wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles wrapped to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def pose_errors(pred: NDArray[Any], target: NDArray[Any]) -> NDArray[np.float64]:
    """[N, 3] (longitudinal m, lateral m, yaw rad) of ``target^-1 * pred`` (both [N, 3])."""
    p = np.asarray(pred, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    c, s = np.cos(t[:, 2]), np.sin(t[:, 2])
    dx, dy = p[:, 0] - t[:, 0], p[:, 1] - t[:, 1]
    ex = c * dx + s * dy
    ey = -s * dx + c * dy
    return np.stack([ex, ey, wrap(p[:, 2] - t[:, 2])], axis=1)


def summarize(err: NDArray[np.float64]) -> dict[str, float]:
    """MAE and p90 of |longitudinal|, |lateral| (m) and |yaw| (deg); NaN for no samples."""
    a = np.abs(err)
    out: dict[str, float] = {"n": float(len(a))}
    for j, name in enumerate(("lon", "lat", "yaw")):
        v = a[:, j] * (180.0 / math.pi if name == "yaw" else 1.0)
        out[f"{name}_mae"] = float(v.mean()) if len(v) else float("nan")
        out[f"{name}_p90"] = float(np.percentile(v, 90)) if len(v) else float("nan")
    return out


def report(pred: NDArray[Any], target: NDArray[Any], has_cue: NDArray[Any]) -> dict[str, Any]:
    """Refined vs initial, and the longitudinal error split by whether a cue was in range."""
    err = pose_errors(pred, target)
    init = pose_errors(np.zeros_like(np.asarray(target, dtype=np.float64)), target)
    cue = np.asarray(has_cue).reshape(-1).astype(bool)
    return {
        "refined": summarize(err),
        "initial": summarize(init),
        "refined_cue": summarize(err[cue]),
        "refined_no_cue": summarize(err[~cue]),
        "initial_cue": summarize(init[cue]),
        "initial_no_cue": summarize(init[~cue]),
    }
