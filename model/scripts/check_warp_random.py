"""The runtime's warp tables against the Python reference, bit for bit, on random extrinsics.

For each of ``--rigs`` random rigs (the default rig's intrinsics; each camera moved up to
0.5 m, 0.5 to 3 m above the ground, turned to any heading, pitched up to 12 deg below the
horizon and rolled up to 5 deg) it writes the rig as native JSON, has ``bevloc-host warp``
compute the tables the runtime uses, and compares every byte of index, weight and coverage
with :func:`bevloc_model.warp_np.warp_tables_numpy` on the same file, or, for a bundle with the
IPM view, with :func:`bevloc_model.ipm.ipm_tables_numpy` on the file's cameras cropped and
resized as the manifest's ``normalization.preprocess`` says. numpy and safetensors only (no
torch), so CI runs it:

  python3 model/scripts/check_warp_random.py --host target/debug/bevloc-host --rigs 64 --seed 20261221

Exits 1 naming the first rig and table that differ (the rig file is kept for the report).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from safetensors.numpy import load_file

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "model"))
from bevloc_model.config import BevGridConfig, TopViewConfig  # noqa: E402
from bevloc_model.rig import rig_from_file  # noqa: E402
from bevloc_model.ipm import IpmSpec, ipm_tables_numpy  # noqa: E402
from bevloc_model.warp_np import WarpSpec, WarpTablesNp, warp_tables_numpy  # noqa: E402

BASE_RIG = ROOT / "calib/rigs/nuscenes_like.json"
# The shipped model's grids (the host tool takes them from its manifest; checked below).
SPEC = WarpSpec(BevGridConfig(), TopViewConfig())


def quat_wxyz(yaw: float, pitch: float, roll: float) -> list[float]:
    """vehicle_from_camera rotation: an OpenCV camera (x right, y down, z forward) whose optical
    axis has heading ``yaw`` (CCW from vehicle x), points ``pitch`` below the horizon and is
    rolled by ``roll`` about itself; as (w, x, y, z), normalised."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    fwd = np.array([cy * cp, sy * cp, -sp])  # camera z
    left = np.array([-sy, cy, 0.0])
    right0 = -left  # camera x before roll
    down0 = np.cross(fwd, right0)  # camera y = z cross x
    cr, sr = math.cos(roll), math.sin(roll)
    right = cr * right0 + sr * down0
    down = np.cross(fwd, right)
    r = np.stack([right, down, fwd], axis=1)  # columns: camera axes in the vehicle frame
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2.0, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2.0, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2.0, r[1, 0] - r[0, 1])
    q = np.array([w, x, y, z])
    return (q / np.linalg.norm(q)).tolist()


def random_rig(rng: np.random.Generator, k: int) -> dict:
    """The default rig with every camera moved and turned at random (see the module doc)."""
    rig = json.loads(BASE_RIG.read_text())
    rig["name"] = f"random_{k}"
    for cam in rig["cameras"]:
        tx, ty, _ = cam["translation_m"]
        cam["translation_m"] = [
            tx + float(rng.uniform(-0.5, 0.5)),
            ty + float(rng.uniform(-0.5, 0.5)),
            float(rng.uniform(0.5, 3.0)),
        ]
        cam["rotation_wxyz"] = quat_wxyz(
            float(rng.uniform(-math.pi, math.pi)),
            math.radians(float(rng.uniform(0.0, 12.0))),
            math.radians(float(rng.uniform(-5.0, 5.0))),
        )
    return rig


def rust_tables(host: Path, model: Path, rig: Path, out: Path) -> dict[str, NDArray]:
    subprocess.run([str(host), "warp", "--rig", str(rig), "--model", str(model), "--out", str(out)], check=True,
                   stdout=subprocess.DEVNULL, env={**os.environ, "RUST_LOG": "warn"})
    return load_file(str(out))


def model_intrinsics(rig: dict, pre: dict) -> NDArray[np.float64]:
    """[C, 4] of the rig file's cameras after the crop and resize (calib's
    ``Camera::cropped_resized``, the same operations)."""
    sx, sy = pre["crop_w"] / pre["out_w"], pre["crop_h"] / pre["out_h"]
    return np.array([[c["fx"] / sx, c["fy"] / sy, (c["cx"] - pre["crop_x"] + 0.5) / sx - 0.5,
                      (c["cy"] - pre["crop_y"] + 0.5) / sy - 0.5] for c in rig["cameras"]], np.float64)


def reference(manifest: dict, path: Path) -> WarpTablesNp:
    """The Python tables for the rig file, for the bundle's view."""
    vfc = rig_from_file(path)
    if manifest["warp"].get("view", "linear") != "ipm":
        return warp_tables_numpy(vfc, SPEC)
    ipm = manifest["warp"]["ipm"]
    spec = IpmSpec(SPEC.bev, ipm["feat_rows"], ipm["feat_cols"], ipm["stride"])
    return ipm_tables_numpy(vfc, model_intrinsics(json.loads(path.read_text()), manifest["normalization"]["preprocess"]),
                            spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", type=Path, default=ROOT / "target/debug/bevloc-host")
    ap.add_argument("--rigs", type=int, default=64)
    ap.add_argument("--seed", type=int, default=20261221)
    ap.add_argument("--model", type=Path, default=ROOT / "model/artifacts/edge/f32",
                    help="the bundle whose grids (and view) the tables are for")
    args = ap.parse_args()
    manifest = json.loads((args.model / "manifest.json").read_text())
    grid = manifest["bev_grid"]
    if (grid["rows"], grid["cols"], grid["cell_m"]) != (SPEC.bev.rows, SPEC.bev.cols, SPEC.bev.cell_m):
        print(f"the shipped model's grid {grid} is not the reference spec's {SPEC.bev}")
        return 1
    rng = np.random.default_rng(args.seed)
    covered = 0
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.rigs):
            path = Path(tmp) / f"random_{k}.json"
            path.write_text(json.dumps(random_rig(rng, k)))
            got = rust_tables(args.host, args.model, path, Path(tmp) / "tables.safetensors")
            want = reference(manifest, path)
            for name in ("index", "weight", "coverage"):
                a, b = got[name], getattr(want, name)
                if a.dtype != b.dtype or a.shape != b.shape or a.tobytes() != b.tobytes():
                    keep = ROOT / "out" / path.name
                    keep.parent.mkdir(exist_ok=True)
                    keep.write_text(path.read_text())
                    diff = int(np.count_nonzero(a != b)) if a.shape == b.shape else "shape"
                    print(f"rig {k} ({keep}): {name} differs ({a.dtype}{list(a.shape)} vs "
                          f"{b.dtype}{list(b.shape)}, {diff} entries)")
                    return 1
            covered += int((want.weight.sum(axis=1) > 0).sum())
    cells = args.rigs * len(want.coverage) * want.index.shape[0]
    print(f"{args.rigs} random rigs (seed {args.seed}, {manifest['warp'].get('view', 'linear')} view): "
          f"index, weight and coverage equal bit for bit; "
          f"{covered / cells:.1%} of camera-cells covered")
    return 0


if __name__ == "__main__":
    sys.exit(main())
