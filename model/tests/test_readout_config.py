"""model/scripts/readout_config.py: a readout key changes, the weights do not; a key that would
change them is refused and nothing is written."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import torch

from bevloc_model.checkpoint import load_model, model_payload, save_atomic
from bevloc_model.network import build_model

_spec = importlib.util.spec_from_file_location(
    "readout_config", Path(__file__).resolve().parents[1] / "scripts" / "readout_config.py")
assert _spec is not None and _spec.loader is not None
rc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rc)


def test_the_copy_has_the_new_readout_and_the_same_weights(tmp_path: Path, edge_cfg) -> None:
    cfg = dataclasses.replace(edge_cfg, view="ipm", pose_head="matching",
                              matching=dataclasses.replace(edge_cfg.matching, shift_phases=(2, 2)))
    torch.manual_seed(0)
    src = tmp_path / "a.pt"
    save_atomic({**model_payload(build_model(cfg)), "kind": "model"}, src)
    out = tmp_path / "b.pt"
    assert rc.main([str(src), str(out), "--set", "matching.symmetric_shifts=true"]) == 0
    before, _ = load_model(src)
    after, ck = load_model(out)
    assert not before.cfg.matching.symmetric_shifts and after.cfg.matching.symmetric_shifts
    assert ck["train_config"]["readout_of"]["set"] == ["matching.symmetric_shifts=true"]
    for (k, v), (k2, v2) in zip(before.state_dict().items(), after.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    assert after.head.matching.logit_mask is not None

    bad = tmp_path / "c.pt"
    assert rc.main([str(src), str(bad), "--set", "matching.feat_dim=4"]) == 1
    assert not bad.exists()
