"""The IPM view: ground points land on the right feature cells, taps are valid bilinear
weights, the exact 2x upsampling, and the model built with ``view = "ipm"``."""

import dataclasses

import numpy as np
import pytest
import torch

from bevloc_model.config import BevGridConfig, ConfigError, model_config_from_dict, to_dict
from bevloc_model.ipm import IpmSpec, fine_stage, fine_stride, ipm_coords_numpy, ipm_tables_numpy
from bevloc_model.network import build_model
from bevloc_model.network.model import bev_channels
from bevloc_model.network.trunk import upsample2_matrix
from bevloc_model.rig import default_rig

# A camera at (1.7, 0, 1.5) looking straight along vehicle x: camera z = x, camera x = -y,
# camera y = -z (OpenCV), i.e. the quaternion (x, y, z, w) = (-0.5, 0.5, -0.5, 0.5).
FORWARD = np.array([[1.7, 0.0, 1.5, -0.5, 0.5, -0.5, 0.5]])
K = np.array([[100.0, 100.0, 160.0, 64.0]])  # fx, fy, cx, cy of a 128 x 320 image
SPEC = IpmSpec(BevGridConfig(), feat_rows=16, feat_cols=40, stride=8)


def cell(x: float, y: float) -> int:
    b = BevGridConfig()
    r, c = int((b.x_max - x) / b.cell_m), int((b.y_max - y) / b.cell_m)
    return r * b.cols + c


def test_a_ground_point_ahead_lands_where_the_pinhole_says() -> None:
    rho, kap, inside = ipm_coords_numpy(FORWARD, K, SPEC)
    n = cell(10.25, 0.25)  # centre (10.25, 0.25): 8.55 m ahead, 0.25 m left, 1.5 m below
    u = 160.0 + 100.0 * (-0.25) / 8.55
    v = 64.0 + 100.0 * 1.5 / 8.55
    assert inside[0, n]
    np.testing.assert_allclose([rho[0, n], kap[0, n]], [v / 8, u / 8], rtol=0, atol=1e-12)


def test_behind_the_camera_and_outside_the_image_are_not_covered() -> None:
    _, _, inside = ipm_coords_numpy(FORWARD, K, SPEC)
    assert not inside[0, cell(-5.25, 0.25)]  # behind
    assert not inside[0, cell(2.25, 0.25)]  # 0.55 m ahead: below the image's bottom row
    assert not inside[0, cell(4.25, 14.75)]  # far to the left of the field of view


def test_taps_are_bilinear_weights_into_each_cameras_block(edge_cfg) -> None:
    rig = default_rig()
    intr = np.tile([[160.0, 160.0, 159.5, 40.0]], (6, 1))
    spec = IpmSpec.from_model(edge_cfg)
    t = ipm_tables_numpy(rig, intr, spec)
    s = t.weight.sum(axis=1)  # [C, N]
    covered = s > 0
    np.testing.assert_allclose(s[covered], 1.0, atol=1e-6)
    for cam in range(6):
        idx = t.index[cam][:, covered[cam]]
        assert idx.min() >= cam * spec.feat_cells and idx.max() < (cam + 1) * spec.feat_cells
    np.testing.assert_array_equal(t.coverage, np.maximum(covered.sum(0), 1).astype(np.float32))
    assert covered.any(axis=0).mean() > 0.3  # the six cameras see a good part of the box


def test_the_edge_trunk_is_read_at_one_eighth(edge_cfg) -> None:
    assert fine_stride(edge_cfg) == 8
    assert fine_stage(edge_cfg) == (4, 3)  # layer 4 (48 channels), after three halvings
    spec = IpmSpec.from_model(edge_cfg)
    assert (spec.feat_rows, spec.feat_cols) == (16, 40)


def test_upsampling_reads_the_coarse_map_at_half_the_fine_index() -> None:
    u = upsample2_matrix(16, 8)
    coarse = torch.arange(8, dtype=torch.float32)  # value = coarse index
    fine = u @ coarse
    np.testing.assert_allclose(fine[:15].numpy(), np.arange(15) / 2)  # j / 2
    assert float(fine[15]) == 7.0  # the last cell is clamped
    np.testing.assert_allclose(u.sum(1).numpy(), 1.0)


def test_the_ipm_model_has_no_view_relation_and_reads_both_stages(edge_cfg) -> None:
    cfg = dataclasses.replace(edge_cfg, view="ipm", pose_head="matching")
    model = build_model(cfg).eval()
    assert model.head.vrm is None
    assert bev_channels(cfg) == 48 + 32
    images = torch.randint(0, 255, (1, 6, 128, 320, 3), dtype=torch.uint8)
    feats = model.features(images)
    assert feats[0].shape == (1, 80, 16, 40)
    stacked = model.head.stacked_topviews(feats)
    assert stacked.shape == (1, 6 * 16 * 40, 80)
    # The first 48 channels are the 1/8 stage itself.
    with torch.no_grad():
        x = model.trunk.norm(images[0, :1])
        fine = model.trunk.backbone.body[:5](x)
    torch.testing.assert_close(feats[0][:, :48], fine)


def test_the_view_is_a_checked_config_key(edge_cfg) -> None:
    d = to_dict(edge_cfg)
    d["view"] = "voxels"
    with pytest.raises(ConfigError, match="view"):
        model_config_from_dict(d)
    d["view"] = "ipm"  # the edge config's head is the regression one
    with pytest.raises(ConfigError, match="matching"):
        model_config_from_dict(d)


def test_default_intrinsics_are_the_rig_file_cropped_and_resized() -> None:
    import json
    from pathlib import Path

    from bevloc_model.rig import CAMERA_NAMES, default_intrinsics

    rig = json.loads((Path(__file__).parents[2] / "calib/rigs/nuscenes_like.json").read_text())
    assert [c["name"] for c in rig["cameras"]] == list(CAMERA_NAMES)
    # Rows 260..900 of the 1600 x 900 image, resized by 5 (calib's Camera::cropped_resized).
    want = [[c["fx"] / 5, c["fy"] / 5, (c["cx"] + 0.5) / 5 - 0.5, (c["cy"] - 260 + 0.5) / 5 - 0.5] for c in rig["cameras"]]
    np.testing.assert_allclose(default_intrinsics(), want, rtol=0, atol=1e-9)
