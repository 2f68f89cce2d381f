"""Warp tables: geometry, coverage, exact numpy == torch, and the effect of a yaw jitter."""

import math

import numpy as np
import torch

from bevloc_model.config import BevGridConfig, TopViewConfig
from bevloc_model.rig import default_rig
from bevloc_model.warp import WarpSpec, topview_coords_numpy, warp_tables_numpy, warp_tables_torch

from conftest import quat_mul, yaw_quat

FRONT = 1  # CAM_FRONT in rig order


def spec_of(cfg) -> WarpSpec:
    return WarpSpec.from_model(cfg)


def test_cell_straight_ahead_of_front_camera(edge_cfg) -> None:
    spec = spec_of(edge_cfg)
    rig = default_rig()
    tx, ty = rig[FRONT, 0], rig[FRONT, 1]
    r, c = 19, 29  # x = 30 - 0.5 * 19.5 = 20.25 m, y = 15 - 0.5 * 29.5 = 0.25 m
    x, y = 30 - 0.5 * (r + 0.5), 15 - 0.5 * (c + 0.5)
    # The front camera looks along +x (yaw 0, tilt only), so forward = x - tx, left = y - ty.
    f, l = x - tx, y - ty
    rho = (32.0 - f) / 0.5 - 0.5
    kap = (16.0 - l) / 0.5 - 0.5
    i0, j0 = math.floor(rho), math.floor(kap)
    t = warp_tables_numpy(rig, spec)
    n = r * 60 + c
    base = FRONT * 64 * 64
    assert list(t.index[FRONT, :, n]) == [base + i0 * 64 + j0, base + i0 * 64 + j0 + 1,
                                          base + (i0 + 1) * 64 + j0, base + (i0 + 1) * 64 + j0 + 1]
    a, b = rho - i0, kap - j0
    np.testing.assert_allclose(t.weight[FRONT, :, n], [(1 - a) * (1 - b), (1 - a) * b, a * (1 - b), a * b], atol=1e-6)
    # The cell is straight ahead: the back camera does not see it.
    assert np.all(t.weight[4, :, n] == 0)


def test_weights_sum_to_one_inside_coverage(edge_cfg) -> None:
    t = warp_tables_numpy(default_rig(), spec_of(edge_cfg))
    s = t.weight.sum(axis=1)  # [C, N]
    inside = s > 0
    np.testing.assert_allclose(s[inside], 1.0, atol=1e-6)
    assert np.all(t.weight >= 0)
    assert np.all(t.index[~np.repeat(inside[:, None], 4, axis=1)] == 0)
    np.testing.assert_array_equal(t.coverage, np.maximum(inside.sum(0), 1).astype(np.float32))
    # Indices of each camera stay in that camera's block.
    tv = 64 * 64
    for cam in range(6):
        ok = np.repeat(inside[cam][None], 4, axis=0)
        idx = t.index[cam][ok]
        assert idx.min() >= cam * tv and idx.max() < (cam + 1) * tv
    # Nearly every cell is seen by a camera; the ones that are not lie at the car.
    assert (inside.sum(0) > 0).mean() > 0.99


def test_numpy_equals_torch_exactly(edge_cfg, paper_cfg) -> None:
    g = np.random.default_rng(0)
    rigs = np.repeat(default_rig()[None], 4, axis=0)
    for b in range(4):
        for cam in range(6):
            rigs[b, cam, :3] += g.normal(0, 0.05, 3)
            rigs[b, cam, 3:] = quat_mul(yaw_quat(g.normal(0, 0.02)), rigs[b, cam, 3:])
    for cfg in (edge_cfg, paper_cfg):
        spec = spec_of(cfg)
        tn = warp_tables_numpy(rigs, spec)
        tt = warp_tables_torch(torch.from_numpy(rigs), spec)
        np.testing.assert_array_equal(tn.index, tt.index.numpy())
        assert tn.weight.dtype == np.float32 and tt.weight.dtype == torch.float32
        assert np.array_equal(tn.weight.view(np.uint32), tt.weight.numpy().view(np.uint32))  # bit for bit
        np.testing.assert_array_equal(tn.coverage, tt.coverage.numpy())
        # batch == per-rig
        one = warp_tables_numpy(rigs[2], spec)
        np.testing.assert_array_equal(one.index, tn.index[2])


def test_yaw_jitter_rotates_the_table(edge_cfg) -> None:
    """Turning the front camera by +d about the vehicle z axis turns every BEV point by -d in
    its top view: (f', l') = R(-d) (f, l), about the camera's ground point."""
    spec = spec_of(edge_cfg)
    rig = default_rig()
    d = math.radians(1.5)
    jit = rig.copy()
    jit[FRONT, 3:] = quat_mul(yaw_quat(d), rig[FRONT, 3:])
    rho0, kap0, in0 = topview_coords_numpy(rig, spec)
    rho1, kap1, in1 = topview_coords_numpy(jit, spec)
    # back to (forward, left) metres
    f0, l0 = 32.0 - (rho0[FRONT] + 0.5) * 0.5, 16.0 - (kap0[FRONT] + 0.5) * 0.5
    f1, l1 = 32.0 - (rho1[FRONT] + 0.5) * 0.5, 16.0 - (kap1[FRONT] + 0.5) * 0.5
    c, s = math.cos(-d), math.sin(-d)
    np.testing.assert_allclose(f1, c * f0 - s * l0, atol=1e-9)
    np.testing.assert_allclose(l1, s * f0 + c * l0, atol=1e-9)
    # the tables differ, and the other cameras' do not
    t0, t1 = warp_tables_numpy(rig, spec), warp_tables_numpy(jit, spec)
    assert not np.array_equal(t0.weight[FRONT], t1.weight[FRONT])
    np.testing.assert_array_equal(t0.weight[0], t1.weight[0])
    # a cell 20 m ahead moves left in the top view by about 20 m * d
    n = 19 * 60 + 29
    assert in0[FRONT, n] and in1[FRONT, n]
    assert abs((l1[n] - l0[n]) - (-f0[n] * d)) < 0.01


def test_small_custom_grid() -> None:
    spec = WarpSpec(BevGridConfig(x_min=-4, x_max=4, y_min=-2, y_max=2, cell_m=1.0),
                    TopViewConfig(depth_m=8, half_width_m=4, cell_m=1.0, wedge_slope=1.0))
    rig = np.array([[0, 0, 1.5, -0.5, 0.5, -0.5, 0.5]], dtype=np.float64)  # looking along +x
    t = warp_tables_numpy(rig, spec)
    assert t.index.shape == (1, 4, 32) and t.coverage.shape == (32,)
    # cells behind the camera (x < 0) are not covered
    s = t.weight.sum(axis=1)[0].reshape(8, 4)
    assert np.all(s[4:] == 0) and np.all(s[:3][:, 1:3] > 0)
