"""The matching head's geometry: a BEV that *is* the map seen from a known true pose must score
highest at that pose's hypothesis, and the readout must interpolate between cells."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from bevloc_model.config import ModelConfig, load_model_config
from bevloc_model.network.matching import Grid, MapSplat, MatchingHead, map_cue, soft_target, unfold_index

from conftest import CONFIGS


def _cfg() -> ModelConfig:
    cfg = load_model_config(CONFIGS / "edge.toml")
    return dataclasses.replace(cfg, pose_head="matching")


def _map_tensor(lines: list[tuple[float, float, float, float, int]], cfg: ModelConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Polylines (x0, y0, x1, y1, class) cut into <= 1 m vectors, one element per line."""
    m = torch.zeros(1, cfg.map_elements, cfg.map_vectors, cfg.map_attrs)
    vm = torch.zeros(1, cfg.map_elements, cfg.map_vectors)
    for e, (x0, y0, x1, y1, cls) in enumerate(lines):
        n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0)))
        for v in range(n):
            a, b = v / n, (v + 1) / n
            m[0, e, v] = torch.tensor([(x0 + a * (x1 - x0)) / 30, (y0 + a * (y1 - y0)) / 15,
                                       (x0 + b * (x1 - x0)) / 30, (y0 + b * (y1 - y0)) / 15,
                                       0.5, cls / 4, float(v == 0), float(v == n - 1)])
            vm[0, e, v] = 1
    return m, vm


def _scene() -> list[tuple[float, float, float, float, int]]:
    # Two dividers, a boundary, a stop line and a few short dashes: every axis is constrained.
    return [(-28, 1.7, 28, 1.7, 1), (-28, -1.8, 28, -1.8, 1), (-28, 5.3, 28, 5.3, 0),
            (8.0, -5.0, 8.0, 5.0, 2), (-12, -5.2, -9, -5.2, 1), (-3, -5.2, 0, -5.2, 1), (5, -5.2, 7, -5.2, 1)]


def _in_true_frame(lines: list[tuple[float, float, float, float, int]], t: tuple[float, float, float]):
    """The lines, given in the initial frame, expressed in the true frame: q = R(-yaw)(p - t)."""
    c, s = math.cos(t[2]), math.sin(t[2])

    def tr(x: float, y: float) -> tuple[float, float]:
        dx, dy = x - t[0], y - t[1]
        return c * dx + s * dy, -s * dx + c * dy

    return [(*tr(x0, y0), *tr(x1, y1), k) for x0, y0, x1, y1, k in lines]


def _identity_head(cfg: ModelConfig) -> tuple[MatchingHead, MapSplat]:
    head = MatchingHead(cfg, 5).eval()
    head.export_form = True
    return head, MapSplat(cfg)


def _bev_of(splat: MapSplat, cfg: ModelConfig, lines) -> torch.Tensor:
    """The true-frame raster cropped to the BEV grid: a perfect BEV feature map."""
    m, vm = _map_tensor(lines, cfg)
    g = Grid.of(cfg)
    r = splat(m, vm, torch.ones(1, cfg.map_elements))[:, :5]  # phase 0: the map at the cells
    return r[:, :, g.shift_rows : g.shift_rows + cfg.bev.rows, g.shift_cols : g.shift_cols + cfg.bev.cols]


def _with_phases(cfg: ModelConfig, phases: tuple[int, int]) -> ModelConfig:
    return dataclasses.replace(cfg, matching=dataclasses.replace(cfg.matching, shift_phases=phases))


@pytest.mark.parametrize("phases,truth", [
    ((1, 1), (1.0, -0.5, math.radians(1.0))), ((1, 1), (-1.5, 0.5, math.radians(-1.5))),
    ((1, 1), (0.0, 0.0, 0.0)), ((1, 1), (2.0, 1.0, math.radians(2.0))),
    # Sub-cell phases: the truth between two BEV cells is a hypothesis of its own.
    ((1, 2), (1.0, -0.25, math.radians(1.0))), ((1, 2), (-0.5, 0.75, 0.0)),
    ((2, 2), (0.25, 0.25, math.radians(-1.0))), ((2, 2), (-1.75, -0.75, 0.0))])
def test_correlation_peaks_at_the_true_pose(phases: tuple[int, int], truth: tuple[float, float, float]) -> None:
    cfg = _with_phases(_cfg(), phases)
    head, splat = _identity_head(cfg)
    bev = _bev_of(splat, cfg, _in_true_frame(_scene(), truth))
    m, vm = _map_tensor(_scene(), cfg)
    mapf = splat(m, vm, torch.ones(1, cfg.map_elements)).reshape(1, head.grid.phases, 5, -1)
    # The BEV branch without its convs: rotate the raw raster channels.
    n = cfg.bev.rows * cfg.bev.cols
    flat = torch.cat([bev.reshape(1, 5, n), torch.zeros(1, 5, 1)], 2)
    acc = sum(torch.index_select(flat, 2, head.rot_index[:, t].reshape(-1)).reshape(1, 5, -1, n) * head.rot_weight[:, t]
              for t in range(4))
    rotated = acc.permute(0, 2, 1, 3).reshape(1, head.grid.yaw_steps, -1)
    logits = head.scores(rotated, mapf)
    best = head.coords[int(torch.argmax(logits))]
    assert torch.allclose(best, torch.tensor(truth, dtype=torch.float32), atol=1e-4), (best, truth)


def test_unfold_moves_forward_up_the_rows() -> None:
    cfg = _cfg()
    g = Grid.of(cfg)
    idx = unfold_index(cfg).reshape(cfg.bev.rows * cfg.bev.cols, g.shifts)
    cols_ext = cfg.bev.cols + 2 * g.shift_cols
    centre = g.shifts // 2
    # BEV cell 0 at zero shift is widened cell (sr, sc); a +1 cell x shift is one row up.
    assert int(idx[0, centre]) == g.shift_rows * cols_ext + g.shift_cols
    assert int(idx[0, centre + (2 * g.shift_cols + 1)]) == (g.shift_rows - 1) * cols_ext + g.shift_cols
    assert int(idx[0, centre + 1]) == g.shift_rows * cols_ext + g.shift_cols - 1


def test_soft_target_is_a_distribution_at_the_truth() -> None:
    cfg = _cfg()
    g = Grid.of(cfg)
    t = torch.tensor([[0.3, -0.7, math.radians(0.8)], [5.0, 5.0, 1.0]])
    w = soft_target(g, t)
    assert torch.allclose(w.sum(1), torch.ones(2))
    mean = w @ g.coords()
    assert torch.allclose(mean[0], t[0], atol=1e-5)
    # Out of range: clamped onto the corner hypothesis.
    assert torch.allclose(mean[1], torch.tensor([2.0, 1.0, math.radians(2.0)]), atol=1e-5)


def test_a_phased_grid_is_a_finer_regular_grid_holding_zero() -> None:
    g = Grid.of(_with_phases(_cfg(), (1, 2)))
    c = g.coords()
    assert g.hypotheses == 2 * Grid.of(_cfg()).hypotheses and c.shape == (g.hypotheses, 3)
    ys = torch.unique(c[:, 1])
    assert torch.allclose(ys, torch.arange(-1.0, 1.26, 0.25))  # 0.25 m steps, -1 to +1.25 m
    assert torch.unique(c[:, 0]).numel() == 2 * g.shift_rows + 1  # x: whole cells only
    assert len({tuple(r) for r in c.tolist()}) == g.hypotheses  # every hypothesis once
    assert (c == 0).all(1).any()
    t = torch.tensor([[0.3, 0.6, math.radians(-0.2)], [-5.0, 5.0, 0.0]])
    w = soft_target(g, t)
    assert torch.allclose(w @ c, torch.tensor([[0.3, 0.6, math.radians(-0.2)], [-2.0, 1.25, 0.0]]), atol=1e-5)


def _symmetric(cfg: ModelConfig, on: bool = True) -> ModelConfig:
    return dataclasses.replace(cfg, matching=dataclasses.replace(cfg.matching, symmetric_shifts=on))


@pytest.mark.parametrize("phases", [(1, 1), (1, 2), (2, 2)])
def test_the_symmetric_grid_keeps_hypotheses_mirrored_about_zero(phases: tuple[int, int]) -> None:
    g = Grid.of(_symmetric(_with_phases(_cfg(), phases)))
    c, kept = g.coords(), g.kept()
    assert kept.dtype == torch.bool and kept.shape == (g.hypotheses,)
    k = c[kept]
    assert torch.allclose(k.mean(0), torch.zeros(3), atol=1e-6)
    assert torch.allclose(k.amin(0), -k.amax(0))
    # Left out: exactly the phases' extra steps on the + side (none without phases).
    assert int((~kept).sum()) == g.hypotheses - (2 * g.shift_rows * phases[0] + 1) * (
        2 * g.shift_cols * phases[1] + 1) * g.yaw_steps
    assert bool(Grid.of(_with_phases(_cfg(), phases)).kept().all())


def test_a_flat_posterior_reads_as_the_initial_pose_on_the_symmetric_grid() -> None:
    """Equal scores around the initial pose: the shipped (2, 2) grid's full mean is +0.125 m
    ahead and left of it, the symmetric one's zero. A target past the + edge puts no weight on
    a left-out hypothesis."""
    cfg = _with_phases(_cfg(), (2, 2))
    plain, sym = MatchingHead(cfg, 32).eval(), MatchingHead(_symmetric(cfg), 32).eval()
    g = Grid.of(_symmetric(cfg))
    assert plain.logit_mask is None and sym.logit_mask is not None
    # Flat but for a hair's peak at zero, so the window is centred on the initial pose: the
    # mass outside it reads the full mean, +0.125 m on x and y for the plain grid.
    flat = torch.zeros(1, g.hypotheses)
    flat[0, int(torch.nonzero((g.coords() == 0).all(1))[0])] = 1e-3
    p_delta = plain.readout(flat, torch.zeros(1)).delta[0]
    assert float(p_delta[0]) > 0.05 and float(p_delta[1]) > 0.05 and abs(float(p_delta[2])) < 1e-6
    assert torch.allclose(sym.readout(flat + sym.logit_mask, torch.zeros(1)).delta, torch.zeros(1, 3), atol=1e-6)
    # The head's own scores carry the mask: a left-out hypothesis gets no posterior weight.
    m, vm = _map_tensor(_scene(), cfg)
    with torch.no_grad():
        out = sym(torch.randn(1, 32, cfg.bev.rows, cfg.bev.cols), m, torch.ones(1, cfg.map_elements), vm)
    assert float(torch.softmax(out.logits, 1)[:, ~g.kept()].sum()) == 0.0
    w = soft_target(g, torch.tensor([[5.0, 5.0, 0.0], [0.3, -0.7, 0.01]]))
    assert float(w[:, ~g.kept()].abs().max()) == 0.0
    assert torch.allclose(w.sum(1), torch.ones(2))
    assert torch.allclose(w @ g.coords(), torch.tensor([[2.0, 1.0, 0.0], [0.3, -0.7, 0.01]]), atol=1e-5)


def test_readout_interpolates_and_flat_posterior_has_large_sigma() -> None:
    cfg = _cfg()
    head = MatchingHead(cfg, 32).eval()
    g = head.grid
    tgt = torch.tensor([[0.25, 0.1, math.radians(0.3)]])
    logits = torch.log(soft_target(g, tgt) + 1e-12)
    out = head.readout(logits, torch.ones(1))
    assert torch.allclose(out.delta, tgt, atol=1e-4)
    # Flat along x only: sigma_x near the uniform's 2 m / sqrt(3) spread, y and yaw small.
    flat = torch.log(soft_target(g, torch.tensor([[0.0, 0.1, 0.0]])) + 1e-12).reshape(g.yaw_steps, -1, 2 * g.shift_cols + 1)
    flat = torch.logsumexp(flat, dim=1, keepdim=True).expand_as(flat).reshape(1, -1)
    s = head.readout(flat, torch.ones(1)).sigma[0]
    assert float(s[0]) > 1.0 and float(s[1]) < 0.3 and float(s[2]) < math.radians(0.3)


def test_readout_blends_the_peak_window_with_the_full_mean_by_its_mass() -> None:
    """Two modes, 0.7 at the truth and 0.3 two metres ahead: the window around the peak reads
    the truth, and the 0.3 outside it pulls the pose by 0.3 of the full mean's offset."""
    cfg = _cfg()
    head = MatchingHead(cfg, 32).eval()
    g = head.grid
    near, far = torch.tensor([[0.0, 0.5, 0.0]]), torch.tensor([[2.0, 0.5, 0.0]])
    p = 0.7 * soft_target(g, near) + 0.3 * soft_target(g, far)
    out = head.readout(torch.log(p + 1e-12), torch.ones(1))
    assert torch.allclose(out.window_mean, near, atol=1e-4)
    full = 0.7 * near + 0.3 * far
    assert torch.allclose(out.delta, 0.7 * near + 0.3 * full, atol=1e-4)


def test_head_runs_and_backpropagates() -> None:
    cfg = _cfg()
    head = MatchingHead(cfg, 32).train()
    bev = torch.randn(2, 32, cfg.bev.rows, cfg.bev.cols)
    m, vm = _map_tensor(_scene(), cfg)
    out = head(bev, m.expand(2, -1, -1, -1), torch.ones(2, cfg.map_elements), vm.expand(2, -1, -1))
    assert out.delta.shape == (2, 3) and out.sigma.shape == (2, 3)
    assert np.isfinite(out.logits.detach().numpy()).all()
    out.logits.sum().backward()
    assert head.bev_net[0].weight.grad is not None and head.map_net[0].weight.grad is not None


@pytest.mark.parametrize("phases,symmetric", [((1, 1), False), ((1, 2), False), ((2, 2), False), ((2, 2), True)])
def test_training_and_export_forms_agree(phases: tuple[int, int], symmetric: bool) -> None:
    """grid_sample + FFT + compacted splat (training) == Gather taps + unfold MatMul + dense
    splat (the exported graph), with and without sub-cell phases and the symmetric grid."""
    cfg = _symmetric(_with_phases(_cfg(), phases), symmetric)
    torch.manual_seed(0)
    head = MatchingHead(cfg, 32).eval()
    bev = torch.randn(2, 32, cfg.bev.rows, cfg.bev.cols)
    m, vm = _map_tensor(_scene(), cfg)
    m, vm = m.expand(2, -1, -1, -1).clone(), vm.expand(2, -1, -1).clone()
    vm[1, 0] = 0  # the samples differ in their vector counts
    with torch.no_grad():
        em = torch.ones(2, cfg.map_elements)
        train = head(bev, m, em, vm)
        head.export_form = True
        export = head(bev, m, em, vm)
    scale = float(export.logits.abs().max())
    assert float((train.logits - export.logits).abs().max()) <= 1e-4 * max(scale, 1.0)
    assert torch.allclose(train.delta, export.delta, atol=1e-4)


def _with_splat_vectors(cfg: ModelConfig, n: int) -> ModelConfig:
    return dataclasses.replace(cfg, matching=dataclasses.replace(cfg.matching, splat_vectors=n))


def test_the_packed_splat_equals_the_dense_one() -> None:
    """The exported splat of the first ``splat_vectors`` written vectors (TopK over the mask)
    against the splat of all 4,096 slots, on a map whose vectors are spread over the slots
    (an empty element between written ones, vectors past the first slot of an element)."""
    cfg = _cfg()
    assert 0 < cfg.matching.splat_vectors < cfg.map_elements * cfg.map_vectors
    m, vm = _map_tensor(_scene(), cfg)
    m, vm = torch.cat([m[:, :2], torch.zeros_like(m[:, :1]), m[:, 2:-1]], 1), torch.cat(
        [vm[:, :2], torch.zeros_like(vm[:, :1]), vm[:, 2:-1]], 1)
    em = (vm.sum(-1) > 0).float()
    assert 0 < int(vm.sum()) < cfg.matching.splat_vectors
    packed = MapSplat(cfg)(m, vm, em)
    dense = MapSplat(_with_splat_vectors(cfg, 0))(m, vm, em)
    assert float(dense.abs().max()) > 0.5
    assert torch.allclose(packed, dense, atol=1e-5)


def test_past_its_capacity_the_packed_splat_keeps_the_encoders_first_vectors() -> None:
    """A map writing more vectors than the head splats: the first ones in slot order (the
    encoder's, cue elements first) are splatted, the rest left out (distinct TopK keys: torch, onnxruntime and tract agree)."""
    cfg = _cfg()
    m, vm = _map_tensor(_scene(), cfg)
    em = (vm.sum(-1) > 0).float()
    written = int(vm.sum())
    cap = written - 9
    small = MapSplat(_with_splat_vectors(cfg, cap))(m, vm, em)
    first = vm.reshape(-1).cumsum(0).reshape(vm.shape) <= cap
    want = MapSplat(_with_splat_vectors(cfg, 0))(m, vm * first, em)
    assert torch.allclose(small, want, atol=1e-5)
    assert not torch.allclose(small, MapSplat(_with_splat_vectors(cfg, 0))(m, vm, em), atol=1e-3)


def test_map_cue_reads_the_encoders_has_cue_off_the_rust_tensors() -> None:
    """The head's in-graph cue flag against ``LocalMap::has_longitudinal_cue`` on the tensors
    bevloc-map wrote (its golden cases, both maps, both kinds of frame)."""
    from test_map_encode import expected_tensor, golden_cases

    cases = golden_cases()
    maps, vmasks, emasks, want = [], [], [], []
    for case in cases:
        data, vmask = expected_tensor(case)
        maps.append(data)
        vmasks.append(vmask)
        emasks.append(case["element_mask"].astype(np.float32))
        want.append(bool(case["has_cue"]))
    got = map_cue(torch.from_numpy(np.stack(maps)), torch.from_numpy(np.stack(vmasks)),
                  torch.from_numpy(np.stack(emasks)))
    assert [bool(v > 0.5) for v in got] == want
    assert set(got.tolist()) <= {0.0, 1.0}
    # Every golden frame has a cue; the same maps without their cue elements and with their run
    # ends marked as cuts (encoded by the Python mirror of bevloc-map) have none, and one real
    # end of a divider brings the cue back.
    import bevloc_model.map_encode as me

    for case in cases[:4]:
        el, runs = case["elements"], case["runs"].copy()
        keep = el[:, 1] < 2
        runs[:, 2:4] = 0
        kept_runs = np.concatenate([np.arange(e[4], e[4] + e[5]) for e in el[keep]]) if keep.any() else []
        for real_end in (False, True):
            r = runs.copy()
            if real_end and len(kept_runs):
                r[kept_runs[0], 3] = 1
            local = me.LocalMapArrays(el[keep], r, case["points"])
            enc = me.encode(me.reframe_cs(local, tuple(case["init"]))[0])
            cue = map_cue(torch.from_numpy(enc.data[None]), torch.from_numpy(enc.vector_mask[None]),
                          torch.from_numpy(enc.element_mask[None]))
            assert bool(cue[0] > 0.5) == enc.has_cue
            if not real_end:
                assert not enc.has_cue


def test_sigma_scale_rows_follow_the_map_cue_and_old_checkpoints_load() -> None:
    cfg = _cfg()
    head = MatchingHead(cfg, 32).eval()
    g = head.grid
    logits = torch.log(soft_target(g, torch.tensor([[0.3, 0.1, 0.0]] * 2)) + 1e-12) * 0.2  # a wide posterior
    head.sigma_scale.copy_(torch.tensor([[4.0, 2.0, 1.0], [1.0, 1.0, 1.0]]))
    out = head.readout(logits, torch.tensor([0.0, 1.0]))
    assert torch.allclose(out.sigma[0] / out.sigma[1], torch.tensor([4.0, 2.0, 1.0]), rtol=1e-4)
    # A checkpoint from before the per-cue rows: its one scale [3] applies to both rows.
    sd = head.state_dict()
    sd["sigma_scale"] = torch.tensor([1.5, 2.5, 3.5])
    fresh = MatchingHead(cfg, 32)
    fresh.load_state_dict(sd)
    assert torch.equal(fresh.sigma_scale, torch.tensor([[1.5, 2.5, 3.5]] * 2))
