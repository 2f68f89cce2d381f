"""The view fusion's tables for a model config, whichever view module it has.

``linear`` (the View Relation Module): :func:`bevloc_model.warp_np.warp_tables_numpy`, from
the extrinsics alone. ``ipm``: :func:`bevloc_model.ipm.ipm_tables_numpy`, from the extrinsics
and the model-input intrinsics. Both give ``index``/``weight`` [C, 4, N] and ``coverage`` [N]
for the same fusion; this is the one place that chooses. Torch-free.
"""

from __future__ import annotations

from numpy.typing import NDArray
import numpy as np

from .config import ModelConfig
from .ipm import IpmSpec, ipm_tables_numpy
from .warp_np import WarpSpec, WarpTablesNp, warp_tables_numpy

ViewSpec = WarpSpec | IpmSpec


def view_spec(cfg: ModelConfig) -> ViewSpec:
    return IpmSpec.from_model(cfg) if cfg.view == "ipm" else WarpSpec.from_model(cfg)


def view_tables(spec: ViewSpec, vehicle_from_camera: NDArray[np.float64],
                intrinsics: NDArray[np.float64] | None = None) -> WarpTablesNp:
    """The tables of one rig (or a batch); ``intrinsics`` [..., C, 4] is needed by the IPM."""
    if isinstance(spec, IpmSpec):
        if intrinsics is None:
            raise ValueError("the IPM view's tables need the cameras' model-input intrinsics")
        return ipm_tables_numpy(vehicle_from_camera, intrinsics, spec)
    return warp_tables_numpy(vehicle_from_camera, spec)
