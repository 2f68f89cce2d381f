"""The importer inverts export: the shipped bundle's trunk and View Relation weights, imported
into torch, reproduce the bundle's outputs through onnxruntime, and re-exporting them gives the
shipped graphs' numbers again."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bevloc_model.import_onnx import ImportError_, import_bundle, import_trunk, parity
from bevloc_model.network import build_model

BUNDLE = Path(__file__).resolve().parents[1] / "artifacts" / "edge" / "f32"


@pytest.mark.skipif(not (BUNDLE / "manifest.json").exists(), reason="no shipped f32 bundle")
def test_imported_front_end_matches_the_bundle() -> None:
    cfg, sd = import_bundle(BUNDLE, "matching")
    assert cfg.pose_head == "matching"
    t_err, v_err = parity(BUNDLE, cfg, sd, seed=3)
    assert t_err < 1e-5 and v_err < 1e-5, (t_err, v_err)
    # Every imported tensor lands on a model tensor of the same shape.
    model_sd = build_model(cfg).state_dict()
    for k, v in sd.items():
        assert k in model_sd and tuple(model_sd[k].shape) == tuple(v.shape), k


@pytest.mark.skipif(not (BUNDLE / "manifest.json").exists(), reason="no shipped f32 bundle")
def test_a_trunk_of_other_widths_is_refused() -> None:
    import dataclasses

    cfg, _ = import_bundle(BUNDLE)
    wider = dataclasses.replace(cfg, trunk=dataclasses.replace(cfg.trunk, channels=tuple(c + 4 for c in cfg.trunk.channels)))
    with pytest.raises(ImportError_, match="weight"):
        import_trunk(BUNDLE / "trunk.onnx", wider, build_model(wider))
