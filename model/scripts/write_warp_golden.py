"""Writes calib/tests/data/warp_golden.json: the reference warp tables for the Rust parity test.

Also the IPM's tables (bevloc_model/ipm.py, ``ipm_rigs``): the same two rigs with the default
rig's model-input intrinsics (the jittered one with its intrinsics moved a little too), on the
edge trunk's 16 x 40 feature map at stride 8.

For the default rig (calib/rigs/nuscenes_like.json) and a fixed jittered copy of it, it stores
the exact vehicle_from_camera rows, the SHA-256 of each table's raw little-endian C-order
bytes (index i64 [C, 4, N], weight f32 [C, 4, N], coverage f32 [N]) and a few hundred sampled
entries. Run from the repository root: python model/scripts/write_warp_golden.py
"""

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "model"))
from bevloc_model.config import BevGridConfig, TopViewConfig  # noqa: E402
from bevloc_model.ipm import IpmSpec, ipm_tables_numpy  # noqa: E402
from bevloc_model.rig import default_intrinsics, rig_from_file  # noqa: E402
from bevloc_model.warp_np import WarpSpec, warp_tables_numpy  # noqa: E402

SPEC = WarpSpec(BevGridConfig(), TopViewConfig())  # the edge.toml values (checked in the Rust test)
IPM = IpmSpec(BevGridConfig(), feat_rows=16, feat_cols=40, stride=8)  # edge.toml's 1/8 stage
SAMPLES = 200


def quat_mul(a, b):
    """Hamilton product of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def jitter(vfc):
    """A fixed small extrinsic jitter per camera (a few cm, about 1 degree)."""
    out = vfc.copy()
    for k in range(len(out)):
        s = 1.0 if k % 2 == 0 else -1.0
        out[k, :3] += np.array([0.03 * s, -0.02 * s, 0.01]) * (1 + k % 3)
        d = np.array([0.004 * s, 0.006, -0.005 * s, 1.0])
        q = quat_mul(d / np.linalg.norm(d), out[k, 3:])
        out[k, 3:] = q / np.linalg.norm(q)
    return out


def entry(name, vfc, rng, intrinsics=None):
    t = warp_tables_numpy(vfc, SPEC) if intrinsics is None else ipm_tables_numpy(vfc, intrinsics, IPM)
    c, corners, n = t.index.shape
    picks = []
    inside = np.flatnonzero(t.weight.sum(axis=1).ravel() > 0)
    flat = np.concatenate([rng.choice(inside, SAMPLES // 2, replace=False), rng.integers(0, c * n, SAMPLES // 2)])
    for f in flat:
        k, cell = divmod(int(f), n)
        for q in range(corners):
            picks.append([k, q, cell, int(t.index[k, q, cell]), float(t.weight[k, q, cell])])
    cov = [[int(i), float(t.coverage[i])] for i in rng.integers(0, n, SAMPLES // 4)]
    h = lambda a: hashlib.sha256(np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<")).tobytes()).hexdigest()
    extra = {} if intrinsics is None else {"intrinsics": intrinsics.tolist()}
    return {"name": name, "vehicle_from_camera": vfc.tolist(), **extra, "shape": [c, corners, n],
            "sha256": {"index": h(t.index), "weight": h(t.weight), "coverage": h(t.coverage)},
            "inside_count": int((t.weight.sum(axis=1) > 0).sum()), "samples": picks, "coverage_samples": cov}


def main():
    rng = np.random.default_rng(20261214)
    base = rig_from_file(ROOT / "calib/rigs/nuscenes_like.json")
    out = {"spec": {"bev": vars(SPEC.bev), "topview": vars(SPEC.topview)},
           "sample_layout": ["camera", "corner", "cell", "index", "weight"],
           "rigs": [entry("nuscenes_like", base, rng), entry("nuscenes_like_jittered", jitter(base), rng)]}
    k = default_intrinsics()
    k_jit = k * np.array([1.004, 0.997, 1.0, 1.0]) + np.array([0.0, 0.0, 0.7, -0.4])
    out["ipm"] = {"feat_rows": IPM.feat_rows, "feat_cols": IPM.feat_cols, "stride": IPM.stride}
    out["ipm_rigs"] = [entry("nuscenes_like", base, rng, k), entry("nuscenes_like_jittered", jitter(base), rng, k_jit)]
    path = ROOT / "calib/tests/data/warp_golden.json"
    path.write_text(json.dumps(out, separators=(",", ":")) + "\n")
    print(f"wrote {path} ({path.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
