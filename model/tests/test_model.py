"""Shapes of both configs, the ablation switches, and the masks."""

import dataclasses

import pytest
import torch

from bevloc_model.macs import example_head_inputs, random_map
from bevloc_model.network import build_model
from bevloc_model.rig import default_rig


def _batch_inputs(model, b: int, seed: int = 0):
    cfg = model.cfg
    g = torch.Generator().manual_seed(seed)
    imgs = torch.randint(0, 256, (b, cfg.input.n_cams, cfg.input.image_h, cfg.input.image_w, 3), dtype=torch.uint8,
                         generator=g)
    vfc = torch.from_numpy(default_rig()).expand(b, -1, -1).contiguous()
    m, em, vm = random_map(b, cfg, g)
    return imgs, vfc, m, em, vm


def test_edge_shapes(edge_cfg) -> None:
    model = build_model(edge_cfg)
    assert model.feat_hw == (8, 20) and model.head.token_hw == (30, 15)
    out = model(*_batch_inputs(model, 2), with_aux=True)
    assert out.delta.shape == (2, 3) and out.raw.shape == (2, 3)
    assert out.seg_logits.shape == (2, 7, 120, 60)
    model.eval()
    with torch.no_grad():
        f = model.trunk(torch.zeros(1, 128, 320, 3, dtype=torch.uint8))
        assert f.shape == (1, 32, 8, 20)
        assert model.head(*example_head_inputs(model)).shape == (1, 3)


def test_paper_shapes(paper_cfg) -> None:
    """The paper config at its own size (270 x 480) on random tensors."""
    torch.manual_seed(0)
    model = build_model(paper_cfg).eval()
    assert model.feat_hw == (17, 30)
    assert model.head.token_hw == (13, 7)  # 400 x 200 at /32
    with torch.no_grad():
        f = model.trunk(torch.randint(0, 256, (1, 270, 480, 3), dtype=torch.uint8))
        assert f.shape == (1, 64, 17, 30)
        ins = example_head_inputs(model)
        assert ins[6].shape == (1, 6, 4, 80000)
        out = model.head.run(list(ins[:6]), *ins[6:], with_aux=True)
        assert out.delta.shape == (1, 3) and out.seg_logits.shape == (1, 7, 400, 200)


@pytest.mark.parametrize("override", [
    {"transformer": {"pe_in_value": False}},
    {"transformer": {"encoder": False}},
    {"transformer": {"pos_embedding": "learned"}},
    {"transformer": {"norm_first": True}},
    {"bev": {"cell_m": 2.0}, "topview": {"cell_m": 2.0}},
    {"aux": {"seg": False}},
    {"input": {"layout": "f32_nchw"}},
])
def test_switches_build_and_run(tiny_cfg, override) -> None:
    cfg = tiny_cfg
    for section, kv in override.items():
        cfg = dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section), **kv)})
    model = build_model(cfg)
    imgs, vfc, m, em, vm = _batch_inputs(model, 2)
    if cfg.input.layout == "f32_nchw":
        imgs = torch.randn(2, 6, 3, 128, 320)
    out = model(imgs, vfc, m, em, vm, with_aux=True)
    assert out.delta.shape == (2, 3)
    assert (out.seg_logits is None) == (not cfg.aux.seg)
    if not cfg.transformer.encoder:
        assert len(model.head.transformer.encoder) == 0


def test_padding_does_not_change_the_output(tiny_cfg) -> None:
    """Garbage in every masked slot (padded vectors, padded elements) leaves delta identical."""
    torch.manual_seed(0)
    model = build_model(tiny_cfg).eval()
    imgs, vfc, m, em, vm = _batch_inputs(model, 2)
    g = torch.Generator().manual_seed(1)
    garbage = torch.randn(m.shape, generator=g) * 50
    m2 = torch.where(vm[..., None] > 0, m, garbage)
    assert not torch.equal(m, m2)
    with torch.no_grad():
        a = model(imgs, vfc, m, em, vm).delta
        b = model(imgs, vfc, m2, em, vm).delta
        # a masked element whose vector mask is still set must not count either
        vm3 = vm.clone()
        vm3[:, 25:, :10] = 1
        m3 = m.clone()
        m3[:, 25:, :10] = torch.randn(2, 7, 10, 8, generator=g) * 50
        c = model(imgs, vfc, m3, em, vm3).delta
    assert torch.equal(a, b)
    torch.testing.assert_close(a, c, rtol=0, atol=1e-6)


def test_element_order_does_not_matter(tiny_cfg) -> None:
    torch.manual_seed(0)
    model = build_model(tiny_cfg).eval()
    imgs, vfc, m, em, vm = _batch_inputs(model, 1)
    perm = torch.randperm(32)
    with torch.no_grad():
        a = model(imgs, vfc, m, em, vm).delta
        b = model(imgs, vfc, m[:, perm], em[:, perm], vm[:, perm]).delta
    torch.testing.assert_close(a, b, rtol=0, atol=1e-5)


def test_train_and_eval_fusion_agree(tiny_cfg) -> None:
    """The training gather (one gather + sum) and the exported one (Gather/Mul/Add per tap)."""
    model = build_model(tiny_cfg)
    vfm = model.head.vfm
    feats = [torch.randn(2, 16, 32 * 32) for _ in range(6)]
    t = model.tables(torch.from_numpy(default_rig()).expand(2, -1, -1).contiguous())
    vfm.train()
    a = vfm(feats, t.index, t.weight, t.coverage)
    vfm.eval()
    b = vfm(feats, t.index, t.weight, t.coverage)
    torch.testing.assert_close(a, b, rtol=0, atol=1e-5)
