"""Matching-volume pose head: score every (yaw, x, y) hypothesis, read the pose off the peak.

Why not regression: a regression head trained on ambiguous inputs predicts the mean of the
deviations, which is zero for a symmetric deviation (the paper head's "predict zero" plateau,
model/README.md). A likelihood over hypotheses keeps pointing at the right cell when several
look alike, and its spread is the network's own uncertainty (OrienterNet, EgoVM;
``shared/docs/localization-anchors.md``).

The pieces, in the exported graph all static-shape ops that tract runs (MatMul, Gather, Exp,
ArgMax; no GridSample, no FFT, no conv with a computed kernel). Training computes the same
scores with faster forms (``export_form = False``: a compacted splat, ``grid_sample`` for the
rotations, FFT for the correlation); ``model/tests/test_matching.py`` checks the two agree.

- :class:`MapSplat` (no parameters): the map tensor, in the initial frame, splatted with a
  separable Gaussian onto the BEV grid widened by the shift range (one MatMul per group of
  channels). Channels: boundary, divider, stop line + crossing, pole, and the real ends of
  lines (dash ends, stop-line ends): the cues that fix the longitudinal axis get their own
  channels.
- ``map_net`` / ``bev_net``: small conv stacks to ``feat_dim`` features on each side.
- :class:`Rotations` (constant bilinear taps): the BEV features resampled for each yaw
  hypothesis, ``F_psi(p) = F(R(-psi) p)``.
- the correlation ``score(psi, t) = sum_p F_psi(p) . M(p + t)``: a constant Gather unfolds
  the map features into every whole-cell shift and one MatMul scores all hypotheses. With
  sub-cell phases (``matching.shift_phases``, :class:`Grid`) the map is splatted and encoded
  once per phase d, ``M_d(p) = M(p + d)``, and each phase's correlation scores ``t + d``: the
  shipped (1, 2) scores lateral shifts every 0.25 m on 0.5 m cells.
- the readout: softmax over all hypotheses (with ``matching.symmetric_shifts``, over those
  symmetric about the initial pose: :meth:`Grid.kept`); the pose is the posterior mean within
  +-``window`` cells of the peak (sub-cell precision, no pull towards the centre from far
  modes), blended with the full posterior mean by the mass outside the window; sigma is the
  full posterior's standard deviation per axis, times a per-axis scale
  fitted on held-out towns (``sigma_scale``, ``sigma_floor``), so a frame whose posterior is
  flat along the road reports that it does not know. The scale has one row for frames whose
  map holds no longitudinal cue in range and one for those that do (:func:`map_cue`, read
  from the map tensor in the graph): without a cue the posterior is overconfident along the
  road under one scale for all (model/doc/experiments.md, "The sigma with and without a cue
  in the map"), and the map, which the runtime has, says which case a frame is.

Conventions: BEV row ``r`` is x = ``x_max - (r + 0.5) * cell`` (row 0 ahead), column ``c`` is
y = ``y_max - (c + 0.5) * cell`` (column 0 left). The target (x, y, yaw) is the true pose in
the initial frame: a point ``q`` of the true frame (where the BEV features are) lies at
``R(yaw) q + t`` in the initial frame (where the map is).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

from ..config import MAP_CUT, ModelConfig

RASTER_CHANNELS = 5  # boundary, divider, stop line + crossing, pole, real line ends
# Map tensor attributes (runtime/map-core/src/encode.rs): 0..3 start/end x, y normalised to the
# BEV box, 4 shape / 2, 5 class / 4, 6 start is real, 7 end is real.
CLASS_SCALE = 4.0


class Grid(NamedTuple):
    """The hypothesis grid of a config: sub-cell phases x yaws x whole-cell shifts.

    A phase is a sub-cell offset ``(a / phase_rows, b / phase_cols)`` cells (a, b = 0 .. phases
    - 1) at which the map is splatted (exactly: the splat is analytic), so the whole-cell
    correlation of each phase's map features scores shifts on a grid ``phase_rows`` (x) and
    ``phase_cols`` (y) times finer than the BEV cell. The grid runs from ``-shift_rows`` cells to
    ``shift_rows + (phase_rows - 1) / phase_rows`` (zero is always a hypothesis); with
    ``symmetric`` the hypotheses past ``+shift_rows`` (``+shift_cols``) are not kept
    (:meth:`kept`), so the kept set is symmetric about zero."""

    shift_rows: int  # +- whole cells along x
    shift_cols: int  # +- whole cells along y
    yaw_steps: int
    yaw_step_rad: float
    cell_m: float
    phase_rows: int = 1  # sub-cell steps per cell along x
    phase_cols: int = 1  # sub-cell steps per cell along y
    symmetric: bool = False  # matching.symmetric_shifts

    @staticmethod
    def of(cfg: ModelConfig) -> "Grid":
        cell = cfg.bev.cell_m
        steps = cfg.matching.yaw_steps
        half_yaw = math.radians(cfg.target_range[2])
        pr, pc = cfg.matching.shift_phases
        return Grid(int(round(cfg.target_range[0] / cell)), int(round(cfg.target_range[1] / cell)), steps,
                    2.0 * half_yaw / (steps - 1), cell, int(pr), int(pc), bool(cfg.matching.symmetric_shifts))

    @property
    def shifts(self) -> int:
        """Whole-cell shifts (what one correlation scores)."""
        return (2 * self.shift_rows + 1) * (2 * self.shift_cols + 1)

    @property
    def phases(self) -> int:
        return self.phase_rows * self.phase_cols

    @property
    def hypotheses(self) -> int:
        return self.phases * self.yaw_steps * self.shifts

    def steps(self) -> tuple[float, float, float]:
        """One grid step per axis (m, m, rad)."""
        return (self.cell_m / self.phase_rows, self.cell_m / self.phase_cols, self.yaw_step_rad)

    def window_steps(self, cells: int) -> tuple[int, int, int]:
        """+-``cells`` whole cells (and yaw steps) in grid steps per axis: the readout's window
        covers the same metres whatever the phases."""
        return (cells * self.phase_rows, cells * self.phase_cols, cells)

    def phase_offsets(self) -> list[tuple[float, float]]:
        """(x m, y m) of each phase, x-major: the map of phase d is splatted at ``p + d``."""
        sx, sy, _ = self.steps()
        return [(a * sx, b * sy) for a in range(self.phase_rows) for b in range(self.phase_cols)]

    def coords(self) -> torch.Tensor:
        """[hypotheses, 3] (x m, y m, yaw rad) in hypothesis order (phase, then yaw, then
        whole-cell x, then y: the order the scores come out in)."""
        k = torch.arange(self.yaw_steps, dtype=torch.float64) - (self.yaw_steps - 1) / 2
        i = torch.arange(2 * self.shift_rows + 1, dtype=torch.float64) - self.shift_rows
        j = torch.arange(2 * self.shift_cols + 1, dtype=torch.float64) - self.shift_cols
        kk, ii, jj = torch.meshgrid(k, i, j, indexing="ij")
        out = [torch.stack([ii * self.cell_m + px, jj * self.cell_m + py, kk * self.yaw_step_rad], -1).reshape(-1, 3)
               for px, py in self.phase_offsets()]
        return torch.cat(out).float()

    def units(self) -> torch.Tensor:
        """[hypotheses, 3] the same in grid steps (integers: x steps, y steps, yaw steps)."""
        return torch.round(self.coords().double() / torch.tensor(self.steps(), dtype=torch.float64)).float()

    def kept(self, units: torch.Tensor | None = None) -> torch.Tensor:
        """bool [hypotheses]: the hypotheses the softmax reads. All of them, or with
        ``symmetric`` those within +-shift cells on both axes: a phased grid otherwise reaches
        (phases - 1) steps further on the + side than on the - side. ``units``: this grid's
        :meth:`units` when the caller has them already (the loss, every training step)."""
        u = self.units() if units is None else units
        if not self.symmetric:
            return torch.ones(len(u), dtype=torch.bool)
        return (u[:, 0] <= self.shift_rows * self.phase_rows) & (u[:, 1] <= self.shift_cols * self.phase_cols)


class MapSplat(nn.Module):
    """map [B, E, V, 8], vector_mask [B, E, V] -> raster [B, phases * 5, rows + 2 sr, cols +
    2 sc]: each phase's five channels in turn, phase d's cell p holding the map at ``p + d``."""

    xs: torch.Tensor
    ys: torch.Tensor

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        b, g = cfg.bev, Grid.of(cfg)
        self.rows, self.cols = b.rows + 2 * g.shift_rows, b.cols + 2 * g.shift_cols
        x_top = b.x_max + g.shift_rows * b.cell_m
        y_left = b.y_max + g.shift_cols * b.cell_m
        self.register_buffer("xs", (x_top - (torch.arange(self.rows) + 0.5) * b.cell_m).float(), persistent=False)
        self.register_buffer("ys", (y_left - (torch.arange(self.cols) + 0.5) * b.cell_m).float(), persistent=False)
        self.offsets = g.phase_offsets()
        self.cx, self.hx = (b.x_max + b.x_min) / 2, (b.x_max - b.x_min) / 2
        self.cy, self.hy = (b.y_max + b.y_min) / 2, (b.y_max - b.y_min) / 2
        sigma = cfg.matching.splat_sigma_m
        self.inv_two_var = 1.0 / (2.0 * sigma * sigma)
        self.capacity = cfg.matching.splat_vectors
        # A line's points carry length / 2 each; this gain makes a straight line peak at ~1.
        self.line_gain = 1.0 / (2.0 * sigma * math.sqrt(2.0 * math.pi))

    def _kernel(self, p: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
        # The exponent is capped at 30 (e^-30 ~ 1e-13): no denormals, which are slow on x86
        # and in every int8/f32 kernel after.
        return torch.exp(-torch.clamp((p.unsqueeze(-1) - centres) ** 2 * self.inv_two_var, max=30.0))

    def _splat(self, px: torch.Tensor, py: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """points [B, P], weights [B, P, ch] -> [B, phases * ch, rows, cols] (separable
        Gaussian; a phase's kernels are those of its offset grid, shared between phases that
        share an offset along an axis)."""
        bsz, ch = px.shape[0], w.shape[-1]
        ka: dict[float, torch.Tensor] = {}
        kb: dict[float, torch.Tensor] = {}
        out = []
        for ox, oy in self.offsets:
            if ox not in ka:
                ka[ox] = self._kernel(px, self.xs + ox)  # [B, P, rows]
            if oy not in kb:
                kb[oy] = self._kernel(py, self.ys + oy)  # [B, P, cols]
            wb = (w.unsqueeze(-1) * kb[oy].unsqueeze(-2)).reshape(bsz, px.shape[1], ch * self.cols)
            r = torch.matmul(ka[ox].transpose(1, 2), wb)  # [B, rows, ch * cols]
            out.append(r.reshape(bsz, self.rows, ch, self.cols).permute(0, 2, 1, 3))
        return out[0] if len(out) == 1 else torch.cat(out, 1)

    def forward(self, m: torch.Tensor, vector_mask: torch.Tensor, element_mask: torch.Tensor,
                compact: bool = False) -> torch.Tensor:
        """``compact`` (training): only the batch's real vectors are splatted (exact: an empty
        slot has weight 0), a twentieth of the 4096 slots on a typical map. Otherwise (the
        exported form) the first ``capacity`` written vectors, found by a TopK over the mask
        (static shapes; exact while a map writes at most ``capacity``, and past it the
        encoder's order decides, cue elements first)."""
        bsz = m.shape[0]
        v = m.reshape(bsz, -1, m.shape[-1])
        mask = (vector_mask * element_mask.unsqueeze(-1)).reshape(bsz, -1)
        order = None
        if compact:
            keep = max(int(mask.sum(1).max()), 1)
            order = torch.argsort(mask, dim=1, descending=True, stable=True)[:, :keep]
        elif 0 < self.capacity < mask.shape[1]:
            # Distinct keys, so torch, onnxruntime and tract pick the same vectors past the
            # capacity: a written slot i scores 2 - i / N (lower slots first), an empty one 0.
            n = mask.shape[1]
            key = mask * (2.0 - torch.arange(n, dtype=mask.dtype, device=mask.device) / n)
            order = torch.topk(key, self.capacity, dim=1, sorted=False).indices
        if order is not None:
            v = torch.gather(v, 1, order.unsqueeze(-1).expand(-1, -1, v.shape[-1]))
            mask = torch.gather(mask, 1, order)
        sx, sy = v[..., 0] * self.hx + self.cx, v[..., 1] * self.hy + self.cy
        ex, ey = v[..., 2] * self.hx + self.cx, v[..., 3] * self.hy + self.cy
        cls = v[..., 5] * CLASS_SCALE
        # One-hot of the integer class code, exact for integers: relu(1 - |cls - k|).
        hot = [torch.relu(1.0 - torch.abs(cls - k)) for k in range(5)]
        length = torch.sqrt((ex - sx) ** 2 + (ey - sy) ** 2)
        wline = length * self.line_gain * mask
        wpole = 0.5 * mask  # two coincident points of a point element
        w = torch.stack([hot[0] * wline, hot[1] * wline, (hot[2] + hot[3]) * wline, hot[4] * wpole], -1)
        dx, dy = ex - sx, ey - sy
        px = torch.cat([sx + 0.25 * dx, sx + 0.75 * dx], 1)
        py = torch.cat([sy + 0.25 * dy, sy + 0.75 * dy], 1)
        lines = self._splat(px, py, torch.cat([w, w], 1))
        # Real ends (not a cut at the box edge): the longitudinal cues of dashes and stop lines.
        # Points carry no ends of their own (a pole is already its own channel).
        not_point = 1.0 - hot[4]
        ends_w = torch.cat([v[..., 6] * mask * not_point, v[..., 7] * mask * not_point], 1).unsqueeze(-1)
        ends = self._splat(torch.cat([sx, ex], 1), torch.cat([sy, ey], 1), ends_w)
        # Phase-major channels: each phase's four line channels, then its ends channel.
        p = len(self.offsets)
        lines = lines.reshape(bsz, p, 4, self.rows, self.cols)
        ends = ends.reshape(bsz, p, 1, self.rows, self.cols)
        return torch.cat([lines, ends], 2).reshape(bsz, p * RASTER_CHANNELS, self.rows, self.cols)


def map_cue(m: torch.Tensor, vector_mask: torch.Tensor, element_mask: torch.Tensor) -> torch.Tensor:
    """map [B, E, V, 8] -> [B] 1.0 where the map tensor holds a longitudinal cue, else 0.0:
    a written vector of a stop line, crossing or pole, or a real run end (dash end, stop-line
    end); ``LocalMap::has_longitudinal_cue`` as the tensor encodes it (the encoder writes
    cue elements first, so only a map beyond the tensor's capacity can differ). Static-shape
    ops only (Mul, Clip, ReduceMax): the exported head computes it from its own input."""
    bsz = m.shape[0]
    v = m.reshape(bsz, -1, m.shape[-1])
    mask = (vector_mask * element_mask.unsqueeze(-1)).reshape(bsz, -1)
    # Class codes are k / 4 (k = 0..4); 2, 3, 4 are stop line, crossing, pole.
    by_class = torch.clamp((v[..., 5] * CLASS_SCALE - 1.5) * 2.0, 0.0, 1.0)
    any_cue = torch.clamp(by_class + v[..., 6] + v[..., 7], 0.0, 1.0) * mask
    return torch.amax(any_cue, dim=1)


def rotation_taps(cfg: ModelConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Bilinear taps of ``F_psi(p) = F(R(-psi) p)`` on the BEV grid for every yaw hypothesis:
    index i32 [K, 4, N] (int32: the exported Gather constants are half the size of int64's)
    into the flat grid with one zero row appended (index N), weight f32
    [K, 4, N]. Taps outside the grid point at the zero row with weight 0."""
    b, g = cfg.bev, Grid.of(cfg)
    n = b.rows * b.cols
    r = torch.arange(b.rows, dtype=torch.float64).repeat_interleave(b.cols)
    c = torch.arange(b.cols, dtype=torch.float64).repeat(b.rows)
    x = b.x_max - (r + 0.5) * b.cell_m
    y = b.y_max - (c + 0.5) * b.cell_m
    idx, wts = [], []
    for k in range(g.yaw_steps):
        psi = (k - (g.yaw_steps - 1) / 2) * g.yaw_step_rad
        cs, sn = math.cos(psi), math.sin(psi)
        qx, qy = cs * x + sn * y, -sn * x + cs * y  # R(-psi) p
        fr = (b.x_max - qx) / b.cell_m - 0.5
        fc = (b.y_max - qy) / b.cell_m - 0.5
        r0, c0 = torch.floor(fr), torch.floor(fc)
        ar, ac = fr - r0, fc - c0
        k_idx, k_w = [], []
        for dr, dc, w in ((0, 0, (1 - ar) * (1 - ac)), (0, 1, (1 - ar) * ac), (1, 0, ar * (1 - ac)), (1, 1, ar * ac)):
            rr, cc = r0 + dr, c0 + dc
            ok = (rr >= 0) & (rr < b.rows) & (cc >= 0) & (cc < b.cols)
            k_idx.append(torch.where(ok, rr * b.cols + cc, torch.full_like(rr, n)).int())
            k_w.append(torch.where(ok, w, torch.zeros_like(w)).float())
        idx.append(torch.stack(k_idx))
        wts.append(torch.stack(k_w))
    return torch.stack(idx), torch.stack(wts)


def sample_grid(cfg: ModelConfig) -> torch.Tensor:
    """:func:`rotation_taps`' source positions as ``grid_sample`` coordinates, [K, rows,
    cols, 2] (x = column, y = row, normalised, align_corners=False)."""
    b, g = cfg.bev, Grid.of(cfg)
    r = torch.arange(b.rows, dtype=torch.float64).view(-1, 1).expand(b.rows, b.cols)
    c = torch.arange(b.cols, dtype=torch.float64).view(1, -1).expand(b.rows, b.cols)
    x = b.x_max - (r + 0.5) * b.cell_m
    y = b.y_max - (c + 0.5) * b.cell_m
    out = []
    for k in range(g.yaw_steps):
        psi = (k - (g.yaw_steps - 1) / 2) * g.yaw_step_rad
        cs, sn = math.cos(psi), math.sin(psi)
        qx, qy = cs * x + sn * y, -sn * x + cs * y
        fr = (b.x_max - qx) / b.cell_m - 0.5
        fc = (b.y_max - qy) / b.cell_m - 0.5
        out.append(torch.stack([(fc + 0.5) / b.cols * 2 - 1, (fr + 0.5) / b.rows * 2 - 1], -1))
    return torch.stack(out).float()


def unfold_index(cfg: ModelConfig) -> torch.Tensor:
    """i32 [N * S] (half the bundle bytes of int64): for BEV cell n (row-major) and shift s
    (x-major, then y), the flat index of
    cell ``p_n + t_s`` in the widened map grid, laid out n-major so that the gathered map
    features reshape to [B, D * N, S] without a transpose."""
    b, g = cfg.bev, Grid.of(cfg)
    cols_ext = b.cols + 2 * g.shift_cols
    r = torch.arange(b.rows).repeat_interleave(b.cols)
    c = torch.arange(b.cols).repeat(b.rows)
    i = torch.arange(-g.shift_rows, g.shift_rows + 1).repeat_interleave(2 * g.shift_cols + 1)
    j = torch.arange(-g.shift_cols, g.shift_cols + 1).repeat(2 * g.shift_rows + 1)
    # x + t_x is x_max_ext - (r + sr - i + 0.5) cell: a shift forward moves up the rows.
    rows = r.unsqueeze(1) + g.shift_rows - i.unsqueeze(0)
    cols = c.unsqueeze(1) + g.shift_cols - j.unsqueeze(0)
    return (rows * cols_ext + cols).reshape(-1).int()


# The exported correlation unfolds the map features into every shift ([B, phases, D * N, S]:
# 20.7 MB for two phases) and MatMul packs that operand again: done in this many chunks of
# BEV cells, each chunk's unfold is freed before the next (tract drops a value after its last
# use), so the step's peak memory holds one chunk, not the whole unfold. The runtime reads
# this pattern (Gather indices included) and computes the same scores in Rust without the
# unfold (runtime/infer/src/correlation_graph.rs): keep its form, or the bundle falls back to
# tract's decoder, 44 MB of kept packs and twice the time.
SCORE_CHUNKS = 8


class MapCut(nn.Module):
    """The map features, flattened for the unfold: [B * phases, D, rows, cols] -> [B, phases,
    D, rows * cols]. A module of its own so that its ONNX nodes are named ``/matching/map_cut/``:
    the head split starts the decoder there, and the map branch's output is its input."""

    def __init__(self, phases: int) -> None:
        super().__init__()
        self.phases = phases

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return f.reshape(f.shape[0] // self.phases, self.phases, f.shape[1], -1)


def _conv_stack(cin: int, widths: tuple[int, ...], cout: int, norm: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for w in widths:
        layers.append(nn.Conv2d(cin, w, 3, padding=1, bias=not norm))
        if norm:
            layers.append(nn.BatchNorm2d(w))
        layers.append(nn.ReLU())
        cin = w
    layers.append(nn.Conv2d(cin, cout, 1))  # signed features: no activation
    return nn.Sequential(*layers)


def _chunks(n: int, parts: int) -> list[tuple[int, int]]:
    """[0, n) cut into ``parts`` contiguous ranges of nearly equal length."""
    edges = [round(i * n / parts) for i in range(parts + 1)]
    return [(a, b) for a, b in zip(edges, edges[1:]) if b > a]


class MatchingOutput(NamedTuple):
    delta: torch.Tensor  # [B, 3] m, m, rad: the blend of the window mean and the full mean
    sigma: torch.Tensor  # [B, 3] m, m, rad: calibrated posterior standard deviation
    logits: torch.Tensor  # [B, hypotheses]
    window_mean: torch.Tensor  # [B, 3] the posterior mean around the peak (the loss's L1)
    cue: torch.Tensor  # [B] 1.0 where the map holds a longitudinal cue (:func:`map_cue`)


class MatchingHead(nn.Module):
    """BEV [B, C, rows, cols] + map tensor -> pose, sigma and the hypothesis logits."""

    rot_index: torch.Tensor
    rot_weight: torch.Tensor
    unfold: torch.Tensor
    coords: torch.Tensor
    units: torch.Tensor
    sigma_scale: torch.Tensor
    sigma_floor: torch.Tensor
    logit_mask: torch.Tensor | None

    def __init__(self, cfg: ModelConfig, bev_channels: int) -> None:
        super().__init__()
        mc, self.grid = cfg.matching, Grid.of(cfg)
        self.n = cfg.bev.rows * cfg.bev.cols
        self.register_buffer("window_steps", torch.tensor(self.grid.window_steps(mc.window), dtype=torch.float32),
                             persistent=False)
        self.splat = MapSplat(cfg)
        self.map_net = _conv_stack(RASTER_CHANNELS, mc.map_channels, mc.feat_dim, norm=False)
        setattr(self, MAP_CUT, MapCut(self.grid.phases))
        self.bev_net = _conv_stack(bev_channels, mc.bev_channels, mc.feat_dim, norm=True)
        idx, w = rotation_taps(cfg)
        self.register_buffer("rot_index", idx, persistent=False)
        self.register_buffer("rot_weight", w, persistent=False)
        self.register_buffer("unfold", unfold_index(cfg), persistent=False)
        self.register_buffer("sample_grid", sample_grid(cfg), persistent=False)
        # False: the training forms (grid_sample, FFT, compacted splat); the exporter sets True
        # for the static-shape forms that tract runs. Both compute the same scores.
        self.export_form = False
        self.register_buffer("coords", self.grid.coords(), persistent=False)
        self.register_buffer("units", self.grid.units(), persistent=False)
        # Added to the scores: 0 where a hypothesis is kept, -1e4 where not (its softmax weight
        # underflows to exactly 0, no inf - inf). None keeps the graph of the shipped bundles.
        kept = self.grid.kept()
        mask = None if bool(kept.all()) else torch.where(kept, 0.0, -1e4).float()
        self.register_buffer("logit_mask", mask, persistent=False)
        # Score scale: correlations sum over N cells and D channels.
        self.log_temperature = nn.Parameter(torch.tensor(0.0))
        self.norm = 1.0 / math.sqrt(self.n * mc.feat_dim)
        # Calibration (fitted on held-out towns after training; persistent, exported as constants):
        # sigma_scale row 0 for frames without a longitudinal cue in the map, row 1 with one.
        self.register_buffer("sigma_scale", torch.ones(2, 3))
        self.register_buffer("sigma_floor", torch.zeros(3))

    def _load_from_state_dict(self, state_dict: dict[str, torch.Tensor], prefix: str, *args: object,
                              **kwargs: object) -> None:
        # A checkpoint from before the per-cue rows holds one scale [3]: it applies to both.
        key = prefix + "sigma_scale"
        old = state_dict.get(key)
        if old is not None and old.dim() == 1:
            state_dict[key] = old.unsqueeze(0).expand(2, -1).clone()
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)  # type: ignore[arg-type]

    def map_features(self, m: torch.Tensor, vector_mask: torch.Tensor, element_mask: torch.Tensor) -> torch.Tensor:
        """The map branch, one map per sub-cell phase: [B, phases, D, rows_ext * cols_ext]
        (export form) or [B, phases, D, rows_ext, cols_ext] (training form)."""
        r = self.splat(m, vector_mask, element_mask, compact=not self.export_form)
        bsz, p = r.shape[0], self.grid.phases
        f = self.map_net(r.reshape(bsz * p, RASTER_CHANNELS, r.shape[2], r.shape[3]))
        if self.export_form:
            return getattr(self, MAP_CUT)(f)
        return f.reshape(bsz, p, f.shape[1], f.shape[2], f.shape[3])

    def bev_features(self, bev: torch.Tensor) -> torch.Tensor:
        """The BEV branch: the features rotated for every yaw hypothesis, [B, K, D * N]
        (export form: constant bilinear taps, Gather and Mul) or [B, K, D, rows, cols]
        (training form: ``grid_sample`` with the same taps, one kernel with a fast backward)."""
        f = self.bev_net(bev)
        bsz, d = f.shape[0], f.shape[1]
        k = self.grid.yaw_steps
        if not self.export_form:
            src = f.unsqueeze(1).expand(-1, k, -1, -1, -1).reshape(bsz * k, d, f.shape[2], f.shape[3])
            g = self.sample_grid.unsqueeze(0).expand(bsz, -1, -1, -1, -1).reshape(bsz * k, f.shape[2], f.shape[3], 2)
            out = nn.functional.grid_sample(src, g.to(f.dtype), mode="bilinear", padding_mode="zeros", align_corners=False)
            return out.reshape(bsz, k, d, f.shape[2], f.shape[3])
        flat = torch.cat([f.reshape(bsz, d, self.n), torch.zeros(bsz, d, 1, dtype=f.dtype, device=f.device)], 2)
        acc = torch.zeros((), dtype=f.dtype, device=f.device)
        for t in range(4):  # four taps, summed explicitly (no reduction over a small axis)
            g = torch.index_select(flat, 2, self.rot_index[:, t].reshape(-1)).reshape(bsz, d, k, self.n)
            acc = acc + g * self.rot_weight[:, t].to(f.dtype)
        return acc.permute(0, 2, 1, 3).reshape(bsz, k, d * self.n)

    def scores(self, rotated: torch.Tensor, mapf: torch.Tensor) -> torch.Tensor:
        """Rotated BEV features x map features -> logits [B, K * S] (either form)."""
        if not self.export_form:
            return self._scores_fft(rotated, mapf)
        bsz, p, d = mapf.shape[0], mapf.shape[1], mapf.shape[2]
        s, k = self.grid.shifts, rotated.shape[1]
        rot = rotated.reshape(bsz, 1, k, d, self.n)
        sc = torch.zeros((), dtype=rotated.dtype, device=rotated.device)
        for n0, n1 in _chunks(self.n, SCORE_CHUNKS):
            # The unfold index is n-major: cells n0..n1 are its entries n0 * S .. n1 * S.
            unf = torch.index_select(mapf, 3, self.unfold[n0 * s : n1 * s]).reshape(bsz, p, d * (n1 - n0), s)
            a = rot[..., n0:n1].reshape(bsz, 1, k, d * (n1 - n0))
            sc = sc + torch.matmul(a, unf)  # [B, phases, K, S]
        return sc.reshape(bsz, -1) * (torch.exp(self.log_temperature) * self.norm)

    def _scores_fft(self, rotated: torch.Tensor, mapf: torch.Tensor) -> torch.Tensor:
        """The training form of :meth:`scores`: ``C[u, v] = sum F(r, c) M(r + u, c + v)`` by
        FFT (the BEV grid zero-padded to the widened map grid; no wrap-around for u <= 2 sr,
        v <= 2 sc), and the hypothesis (i, j) is ``C[sr - i, sc - j]``."""
        g = self.grid
        bsz, k, d, h, w = rotated.shape
        hm, wm = mapf.shape[-2], mapf.shape[-1]
        fb = torch.fft.rfft2(rotated.float(), s=(hm, wm)).unsqueeze(1)  # [B, 1, K, D, hm, wm/2+1]
        fm = torch.fft.rfft2(mapf.float()).unsqueeze(2)  # [B, phases, 1, D, hm, wm/2+1]
        corr = torch.fft.irfft2((torch.conj(fb) * fm).sum(3), s=(hm, wm))  # [B, phases, K, hm, wm]
        c = corr[..., : 2 * g.shift_rows + 1, : 2 * g.shift_cols + 1].flip(-2, -1)
        return c.reshape(bsz, -1) * (torch.exp(self.log_temperature) * self.norm)

    def readout(self, logits: torch.Tensor, cue: torch.Tensor) -> MatchingOutput:
        """logits [B, hypotheses], cue [B] (:func:`map_cue`) -> pose, sigma."""
        p = torch.softmax(logits.float(), dim=1)
        mean = p @ self.coords
        var = torch.clamp(p @ (self.coords * self.coords) - mean * mean, min=0.0)
        peak = torch.argmax(logits, dim=1)
        at = self.units[peak]  # [B, 3]
        near = (torch.abs(self.units.unsqueeze(0) - at.unsqueeze(1)) <= self.window_steps + 0.5).all(-1)
        pw = p * near.to(p.dtype)
        mass = pw.sum(1, keepdim=True)
        window_mean = (pw @ self.coords) / mass
        # The blend: the window's mean weighted by the posterior mass inside it, the full mean
        # by the rest. A sharp peak reads as the window (no pull from far modes); a flat
        # posterior (no cue along the road) falls back towards the full mean instead of one
        # arbitrary peak. Better on every axis than either alone on the held-out towns
        # (model/scripts/readout_study.py, model/doc/experiments.md, "Heads").
        delta = mass * window_mean + (1.0 - mass) * mean
        c = cue.to(p.dtype).unsqueeze(1)
        scale = self.sigma_scale[0] + c * (self.sigma_scale[1] - self.sigma_scale[0])  # [B, 3]
        sigma = torch.sqrt(var * scale**2 + self.sigma_floor**2)
        return MatchingOutput(delta, sigma, logits, window_mean, cue)

    def forward(self, bev: torch.Tensor, m: torch.Tensor, element_mask: torch.Tensor,
                vector_mask: torch.Tensor) -> MatchingOutput:
        logits = self.scores(self.bev_features(bev), self.map_features(m, vector_mask, element_mask))
        if self.logit_mask is not None:
            logits = logits + self.logit_mask
        return self.readout(logits, map_cue(m, vector_mask, element_mask))


def soft_target(grid: Grid, target: torch.Tensor) -> torch.Tensor:
    """The true pose [B, 3] (x m, y m, yaw rad) as trilinear weights over the hypotheses
    [B, hypotheses] (clamped into the grid: a deviation's inverse can reach a few cm past it)."""
    step = torch.tensor(grid.steps(), device=target.device, dtype=torch.float32)
    units = grid.units().to(target.device)  # [H, 3]
    kept = units[grid.kept(units)]
    # The kept grid's corners (a phased grid is not symmetric unless ``grid.symmetric``): a
    # target clamped inside them puts no weight on a hypothesis the softmax does not read.
    lo, hi = kept.amin(0), kept.amax(0)
    u = torch.clamp(target.float() / step, lo, hi)  # [B, 3] in grid steps
    w = torch.relu(1.0 - torch.abs(units.unsqueeze(0) - u.unsqueeze(1)))  # [B, H, 3]
    return w.prod(-1)


def matching_loss(out: MatchingOutput, target: torch.Tensor, grid: Grid,
                  scale: tuple[float, float, float], mean_weight: float) -> tuple[torch.Tensor, dict[str, float]]:
    """Cross-entropy with the trilinear soft target plus ``mean_weight`` x Smooth-L1 of the
    window mean in target-range units (sub-cell precision)."""
    tgt = soft_target(grid, target)
    nll = -(tgt * torch.log_softmax(out.logits.float(), dim=1)).sum(1).mean()
    sc = torch.tensor(scale, device=target.device)
    l1 = nn.functional.smooth_l1_loss(out.window_mean / sc, target.float() / sc, beta=0.05)
    loss = nll + mean_weight * l1
    return loss, {"nll": float(nll.detach()), "l1": float(l1.detach())}
