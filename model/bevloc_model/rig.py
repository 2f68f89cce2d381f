"""Camera rigs as the model sees them: ``vehicle_from_camera`` rows (tx, ty, tz, qx, qy, qz, qw).

The default is the repository's ``calib/rigs/nuscenes_like.json`` (copied here so the package
stands alone; a test checks it against a dataset's ``index.json``). Rigs can also be read from
the native rig JSON.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

DEFAULT_RIG_NAME = "nuscenes_like"
_DEFAULT = (
    (1.5, 0.5, 1.52, -0.6749679736761166, 0.21281658463218123, -0.21244547338316666, 0.6737909591676435),  # CAM_FRONT_LEFT
    (1.7, 0.02, 1.51, -0.5013072819717014, 0.5013072819717014, -0.4986892910842834, 0.4986892910842834),  # CAM_FRONT
    (1.5, -0.5, 1.52, -0.214110361427589, 0.6790713094358499, -0.6696552686611045, 0.21114149517527658),  # CAM_FRONT_RIGHT
    (1.0, 0.5, 1.56, -0.7018119385326794, -0.12374838014662215, 0.12181965366119252, 0.6908735870808471),  # CAM_BACK_LEFT
    (0.0, 0.0, 1.56, -0.5021768950027405, -0.5021768950027405, 0.49781358571799394, 0.497813585717994),  # CAM_BACK
    (1.0, -0.5, 1.56, -0.12374838014662215, -0.7018119385326794, 0.6908735870808471, 0.12181965366119252),  # CAM_BACK_RIGHT
)
CAMERA_NAMES = ('CAM_FRONT_LEFT', 'CAM_FRONT', 'CAM_FRONT_RIGHT', 'CAM_BACK_LEFT', 'CAM_BACK', 'CAM_BACK_RIGHT')


# (fx, fy, cx, cy) of each camera of the default rig as the model sees it: the 1600 x 900
# image cropped to rows 260..900 and resized to 320 x 128 (calib's `Camera::cropped_resized`;
# a dataset's index.json `meta.cameras`).
_DEFAULT_INTRINSICS = tuple((253.2, 253.2, 162.8, 45.8) if name != "CAM_BACK" else (160.0, 160.0, 162.8, 45.8)
                            for name in CAMERA_NAMES)


def default_intrinsics() -> NDArray[np.float64]:
    """[6, 4] f64: the default rig's model-input intrinsics (fx, fy, cx, cy), in rig order."""
    return np.array(_DEFAULT_INTRINSICS, dtype=np.float64)


def default_rig() -> NDArray[np.float64]:
    """[6, 7] f64: the nominal nuscenes_like rig."""
    return np.array(_DEFAULT, dtype=np.float64)


def rig_from_file(path: str | Path) -> NDArray[np.float64]:
    """A native bevloc rig JSON (``translation_m``, ``rotation_wxyz`` per camera), [C, 7] f64.

    Each quaternion is normalized exactly as the Rust loader does (``calib/src/validate.rs``:
    the squares summed in w, x, y, z order, one correctly rounded sqrt, four divisions), so
    both sides compute the warp tables from the same bits.
    """
    d = json.loads(Path(path).read_text())
    rows = []
    for cam in d["cameras"]:
        w, x, y, z = (float(v) for v in cam["rotation_wxyz"])
        n = math.sqrt(w * w + x * x + y * y + z * z)
        rows.append([*cam["translation_m"], x / n, y / n, z / n, w / n])
    return np.array(rows, dtype=np.float64)
