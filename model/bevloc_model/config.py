"""Typed configuration: TOML files loaded strictly into dataclasses.

Why strict: a misspelt key in a config (``pe_in_vlaue = false``) would otherwise silently train
the wrong ablation for hours. Every unknown key is an error that names the key and the file;
every value is checked against the field's type.

Two kinds of file:

* a **model config** (``configs/edge.toml``, ``configs/paper.toml``): the network and its input
  and grid geometry, :class:`ModelConfig`;
* a **train config** (``configs/train_edge.toml``): run name, seed, data, optimiser, loss and
  schedule, plus ``model_config``, the path of the model config relative to the train config's
  folder, :class:`TrainConfig`.

Both accept dotted overrides (``--set transformer.pe_in_value=false``), applied before
validation, so the ablations of the paper are one flag each.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, get_type_hints


class ConfigError(ValueError):
    """A config file that cannot be used; the message names the file and the key."""


# --------------------------------------------------------------------------------------------
# Model config
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InputConfig:
    """The camera images as the runtime feeds them to the trunk.

    ``layout = "u8_nhwc"``: the trunk takes the dataset's bytes, ``[1, H, W, 3]`` uint8 RGB, and
    casts, transposes and normalises inside the graph (so the runtime does no arithmetic).
    ``layout = "f32_nchw"``: the trunk takes ``[1, 3, H, W]`` float32 already normalised as
    ``(pixel - mean) / std`` with pixel in [0, 255].
    """

    n_cams: int = 6
    image_h: int = 128
    image_w: int = 320
    layout: str = "u8_nhwc"
    mean: tuple[float, float, float] = (123.675, 116.28, 103.53)
    std: tuple[float, float, float] = (58.395, 57.12, 57.375)


@dataclass(frozen=True)
class TrunkConfig:
    """Image backbone phi_I, shared by the cameras, run per camera (batch 1) at inference.

    ``kind = "plain"``: conv3x3-BN-ReLU layers, ``channels[i]`` outputs with ``strides[i]``;
    dense 3x3 convs and ReLU are what tract runs fastest. ``kind = "efficientnet_b0"``: the
    torchvision EfficientNet-B0 feature stages ``[0, efficientnet_stages)`` (no pretrained
    weights can be fetched here). Both end in a 1x1 conv-BN-ReLU to ``out_channels``, the
    channels that the View Relation Module maps and the BEV grid carries.
    """

    kind: str = "plain"
    channels: tuple[int, ...] = (16, 24, 24, 48, 48, 96, 96)
    strides: tuple[int, ...] = (2, 2, 1, 2, 1, 2, 1)
    efficientnet_stages: int = 6
    out_channels: int = 32


@dataclass(frozen=True)
class BevGridConfig:
    """The ego BEV grid in the vehicle frame (ISO 8855), laid out like ``bev_truth``.

    Row ``r`` is x = ``x_max - (r + 0.5) * cell_m`` (row 0 ahead), column ``c`` is
    y = ``y_max - (c + 0.5) * cell_m`` (column 0 left).
    """

    x_min: float = -30.0
    x_max: float = 30.0
    y_min: float = -15.0
    y_max: float = 15.0
    cell_m: float = 0.5

    @property
    def rows(self) -> int:
        return _cells(self.x_max - self.x_min, self.cell_m, "bev.x range")

    @property
    def cols(self) -> int:
        return _cells(self.y_max - self.y_min, self.cell_m, "bev.y range")


@dataclass(frozen=True)
class TopViewConfig:
    """Each camera's own top-view grid, the output of its View Relation Module.

    The grid lies in the camera's ground frame: origin the camera centre dropped onto the
    ground, forward the optical axis projected onto the ground, left 90 degrees
    counter-clockwise of it. Row ``i`` is forward = ``depth_m - (i + 0.5) * cell_m`` (row 0
    far), column ``j`` is left = ``half_width_m - (j + 0.5) * cell_m`` (column 0 left). A BEV cell
    is covered by a camera only inside the wedge ``|left| <= wedge_slope * forward`` (the
    slope is tan of the half field of view, written as a number so that every implementation
    parses the same double) and where all four bilinear taps fall inside the grid.
    """

    depth_m: float = 32.0
    half_width_m: float = 16.0
    cell_m: float = 0.5
    wedge_slope: float = 0.8391

    @property
    def rows(self) -> int:
        return _cells(self.depth_m, self.cell_m, "topview.depth_m")

    @property
    def cols(self) -> int:
        return _cells(2.0 * self.half_width_m, self.cell_m, "topview.half_width_m")


@dataclass(frozen=True)
class ReductionConfig:
    """BEV reduction CNN phi_R (ResNet-style): a stride-2 conv stem, then stages of basic blocks.

    Stage ``s`` has ``channels[s]`` channels, its first block strides by ``strides[s]``, and it
    has ``blocks[s]`` blocks. A final 1x1 conv maps to the transformer width d. The overall
    reduction is ``2 * prod(strides)``. ``mids`` (empty = unpruned) sets the inner width of
    each block in order; structured pruning writes it.
    """

    stem_channels: int = 48
    channels: tuple[int, ...] = (48, 96, 128)
    strides: tuple[int, ...] = (1, 2, 2)
    blocks: tuple[int, ...] = (1, 1, 1)
    mids: tuple[int, ...] = ()


@dataclass(frozen=True)
class TransformerConfig:
    """Cross-modal transformer. ``pe_in_value`` and ``encoder`` are the paper's ablations.

    ``norm_first = false`` is the paper's (and DETR's) post-norm: each sub-layer is followed by
    residual add and LayerNorm.
    """

    d_model: int = 128
    heads: int = 4
    ffn: int = 256
    encoder: bool = True
    encoder_layers: int = 2
    decoder_layers: int = 2
    pe_in_value: bool = True
    pos_embedding: str = "sine"
    # Add each map element's position, in the BEV tokens' Fourier code, to its query
    # (network/posenc.py, MapQueryPosition); needs pos_embedding = "fourier".
    query_pos: bool = False
    norm_first: bool = False
    dropout: float = 0.0


@dataclass(frozen=True)
class MapEncoderConfig:
    """Semantic map encoder: ``len(channels)`` rounds of shared MLP + masked max-pool."""

    channels: tuple[int, ...] = (32, 64, 128)


@dataclass(frozen=True)
class PoseDecoderConfig:
    """Pose decoder: shared MLP (``hidden``) over the queries, masked max-pool, MLP to 3."""

    hidden: int = 128


@dataclass(frozen=True)
class AuxConfig:
    """Auxiliary BEV segmentation head (training only, never exported)."""

    seg: bool = True
    seg_classes: int = 7


# The scope name of the matching head's map-branch end (its map features, the exported
# node ``/matching/map_cut/...``): the manifest's head split (bevloc_model.manifest.head_split)
# ends the map branch there, so that the correlation's unfold runs in the decoder, chunk by
# chunk, instead of being held whole as the branch's output.
MAP_CUT = "map_cut"


@dataclass(frozen=True)
class MatchingConfig:
    """The matching-volume pose head (:mod:`bevloc_model.network.matching`).

    Hypotheses: ``yaw_steps`` yaws over +-``target_range[2]`` and every whole BEV-cell shift
    within +-``target_range[0]`` (x) and +-``target_range[1]`` (y), each refined by
    ``shift_phases`` sub-cell steps per cell along x and y. The map is splatted with a
    Gaussian of ``splat_sigma_m`` into ``raster channels`` (boundary, divider, stop line and
    crossing, pole, dash and line ends) on the BEV grid widened by the shift range; both sides
    become ``feat_dim``-channel features through the ``bev_channels`` / ``map_channels``
    conv3x3 stacks; the pose is the posterior mean within +-``window`` cells of the peak.
    """

    # D = 8 and one 16-wide layer per side: the widest that trains at ~10 samples/s on the two
    # CPU cores (fwd + bwd of a batch of 16 scale with B x yaws x D x cells).
    feat_dim: int = 8
    bev_channels: tuple[int, ...] = (16,)
    map_channels: tuple[int, ...] = (16,)
    yaw_steps: int = 9
    splat_sigma_m: float = 0.3
    window: int = 1
    # The exported head splats at most this many map vectors: a TopK over the vector masks
    # gathers the written ones (encoder order: past the cap, cue elements first) out of the 4,096
    # slots, where a typical map writes 300 and the busiest seen 660 (model/doc/experiments.md,
    # "The packed splat"). A quarter of the dense splat's MACs; 0 splats every slot.
    splat_vectors: int = 1024
    # Sub-cell steps of the shift hypotheses per BEV cell along (x, y): the map is splatted
    # and encoded again at each sub-cell offset (Grid.phase_offsets), so (1, 2), the shipped
    # head's, scores lateral shifts every 0.25 m on 0.5 m cells for a second map branch (splat
    # and map_net) and twice the score MatMul and unfold (model/doc/experiments.md, "Sub-cell
    # shift phases"). (1, 1): whole cells only.
    shift_phases: tuple[int, int] = (1, 1)
    # True: the phases' extra row and column past +shift (x = +2.25 m, y = +1.25 m with (2, 2)
    # phases) are left out of the softmax, so the hypotheses are symmetric about the initial
    # pose and a flat posterior reads as the initial pose, not +0.125 m ahead and left of it
    # (model/doc/experiments.md, "A symmetric hypothesis set"). False: every hypothesis, the
    # readout of the bundles shipped before it (their checkpoints' configs lack the key).
    symmetric_shifts: bool = False


@dataclass(frozen=True)
class ModelConfig:
    """The whole network. ``target_range`` = (dx m, dy m, dyaw deg): the network's raw output
    is in units of these ranges, and ``delta = raw * range`` (yaw converted to radians), so the
    exported head returns metres and radians."""

    name: str = "edge"
    input: InputConfig = field(default_factory=InputConfig)
    trunk: TrunkConfig = field(default_factory=TrunkConfig)
    bev: BevGridConfig = field(default_factory=BevGridConfig)
    topview: TopViewConfig = field(default_factory=TopViewConfig)
    reduction: ReductionConfig = field(default_factory=ReductionConfig)
    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    map_encoder: MapEncoderConfig = field(default_factory=MapEncoderConfig)
    pose_decoder: PoseDecoderConfig = field(default_factory=PoseDecoderConfig)
    aux: AuxConfig = field(default_factory=AuxConfig)
    # "regression": the paper's transformer and pose decoder; "matching": a matching volume
    # over (yaw, x, y) hypotheses (MatchingConfig), trained on the likelihood of the true cell.
    pose_head: str = "regression"
    matching: MatchingConfig = field(default_factory=MatchingConfig)
    # "linear": the View Relation Module, one Linear per camera from the trunk's 1/16 cells to a
    # top view (the paper's, network/view.py); "ipm": each BEV cell's ground point projected
    # into each camera and the trunk's 1/8 features read there (bevloc_model/ipm.py).
    view: str = "linear"
    map_elements: int = 32
    map_vectors: int = 128
    map_attrs: int = 8
    target_range: tuple[float, float, float] = (2.0, 1.0, 2.0)

    def target_scale(self) -> tuple[float, float, float]:
        """``target_range`` in (m, m, rad)."""
        dx, dy, dyaw_deg = self.target_range
        return (dx, dy, math.radians(dyaw_deg))


# --------------------------------------------------------------------------------------------
# Train config
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunConfig:
    """Where a run writes, its seed, and how often it logs, validates and checkpoints.

    A trigger fires when either its step or its minute interval is reached (0 turns a trigger
    off), so a long CPU run checkpoints by wall time and a test by steps.
    """

    name: str = "edge"
    out_dir: str = "runs"
    seed: int = 0
    threads: int = 2
    bf16: bool = True
    log_every_steps: int = 20
    checkpoint_every_steps: int = 0
    checkpoint_every_minutes: float = 10.0
    val_every_steps: int = 0
    val_every_minutes: float = 20.0
    progress_bar: bool = True


@dataclass(frozen=True)
class DataConfig:
    """Dataset folders (relative paths are relative to the working directory)."""

    train_dir: str = "data/karlsruhe-train"
    val_dir: str = ""
    num_workers: int = 1
    val_max_pairs: int = 512


@dataclass(frozen=True)
class OptimConfig:
    """AdamW with linear warmup and cosine decay (the prototype's recipe)."""

    lr: float = 5e-4
    min_lr_frac: float = 0.0
    weight_decay: float = 0.01
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_frac: float = 0.05
    batch_size: int = 16
    grad_clip: float = 5.0
    total_samples: int = 400_000


@dataclass(frozen=True)
class LossConfig:
    """Pose loss (see :mod:`bevloc_model.loss`) plus the optional auxiliary losses.

    ``kind = "normalized"`` (default): Smooth-L1 with ``beta`` on targets divided by the model's
    ``target_range``; ``translation_weight`` scales the x and y terms. ``kind = "paper"``:
    ``alpha * (S1(dx) + S1(dy)) + S1(dyaw)`` in metres and radians.
    """

    kind: str = "normalized"
    beta: float = 0.1
    translation_weight: float = 1.0
    alpha: float = 0.04
    paper_beta: float = 1.0
    aux_seg_weight: float = 0.2
    # Cross-attention supervision (network/attn_target.py); 0 turns it off.
    aux_attn_weight: float = 0.0


@dataclass(frozen=True)
class TrainConfig:
    """A training run: ``model_config`` is the model config's path relative to this file."""

    model_config: str = "edge.toml"
    run: RunConfig = field(default_factory=RunConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    loss: LossConfig = field(default_factory=LossConfig)


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------

T = TypeVar("T")


def _cells(extent: float, cell: float, what: str) -> int:
    n = extent / cell
    if cell <= 0 or abs(n - round(n)) > 1e-9 or round(n) <= 0:
        raise ConfigError(f"{what}: extent {extent} m is not a positive whole number of {cell} m cells")
    return int(round(n))


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Checks ``value`` against the annotation ``tp`` and converts lists to tuples."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        return _build(typing.cast(type, tp), value, where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected an array, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin in (typing.Union, types.UnionType):
        raise ConfigError(f"{where}: union types are not supported in configs")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported field type {tp}")


def _build(cls: type[T], data: dict[str, Any], where: str) -> T:
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for key in data:
        if key not in names:
            raise ConfigError(f"{where}: unknown key '{key}' (known: {', '.join(sorted(names))})")
    kwargs = {k: _convert(v, hints[k], f"{where}.{k}" if where else k) for k, v in data.items()}
    return cls(**kwargs)


def _set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = data
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {dotted}: '{p}' is not a table")
    node[parts[-1]] = value


def parse_overrides(items: list[str] | None) -> list[tuple[str, Any]]:
    """``["a.b=1", "c=true"]`` -> [("a.b", 1), ("c", True)]; values parse as TOML (bare words
    as strings)."""
    out: list[tuple[str, Any]] = []
    for item in items or []:
        if "=" not in item:
            raise ConfigError(f"override '{item}': expected KEY=VALUE")
        key, raw = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        out.append((key.strip(), value))
    return out


def apply_overrides(data: dict[str, Any], overrides: list[tuple[str, Any]]) -> None:
    """Sets each dotted key of :func:`parse_overrides`' output in a config dict, in place."""
    for key, value in overrides:
        _set_dotted(data, key, value)


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML ({e})") from None


def model_config_from_dict(data: dict[str, Any], source: str = "<dict>",
                           overrides: list[tuple[str, Any]] | None = None) -> ModelConfig:
    """Builds and validates a :class:`ModelConfig` from a plain dict (e.g. from a checkpoint),
    with :func:`parse_overrides`' ``overrides`` set on a copy of it (``data`` is not changed)."""
    if overrides:
        data = copy.deepcopy(data)
        apply_overrides(data, overrides)
    try:
        cfg = _build(ModelConfig, data, "")
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None
    validate_model_config(cfg, source)
    return cfg


def load_model_config(path: str | Path, overrides: list[tuple[str, Any]] | None = None) -> ModelConfig:
    """Reads a model config TOML; unknown keys and wrong types are :class:`ConfigError`."""
    path = Path(path)
    return model_config_from_dict(_read_toml(path), str(path), overrides)


def load_train_config(
    path: str | Path,
    overrides: list[tuple[str, Any]] | None = None,
    model_overrides: list[tuple[str, Any]] | None = None,
) -> tuple[TrainConfig, ModelConfig]:
    """Reads a train config and the model config it names (relative to its folder)."""
    path = Path(path)
    data = _read_toml(path)
    for key, value in overrides or []:
        _set_dotted(data, key, value)
    try:
        train = _build(TrainConfig, data, "")
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    validate_train_config(train, str(path))
    model = load_model_config(path.parent / train.model_config, model_overrides)
    return train, model


def to_dict(cfg: Any) -> dict[str, Any]:
    """A dataclass config as plain TOML/JSON-serialisable data (tuples become lists)."""

    def plain(v: Any) -> Any:
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(dataclasses.asdict(cfg))


def validate_model_config(cfg: ModelConfig, source: str) -> None:
    """Cross-field checks that the types alone cannot express."""

    def fail(msg: str) -> None:
        raise ConfigError(f"{source}: {msg}")

    if cfg.input.layout not in ("u8_nhwc", "f32_nchw"):
        fail(f"input.layout: '{cfg.input.layout}' is not one of u8_nhwc, f32_nchw")
    if cfg.trunk.kind not in ("plain", "efficientnet_b0"):
        fail(f"trunk.kind: '{cfg.trunk.kind}' is not one of plain, efficientnet_b0")
    if cfg.trunk.kind == "plain" and len(cfg.trunk.channels) != len(cfg.trunk.strides):
        fail("trunk.channels and trunk.strides differ in length")
    if any(s not in (1, 2) for s in cfg.trunk.strides):
        fail("trunk.strides: each stride must be 1 or 2")
    r = cfg.reduction
    if not (len(r.channels) == len(r.strides) == len(r.blocks)) or not r.channels:
        fail("reduction.channels, strides and blocks must be non-empty and of equal length")
    if r.mids and len(r.mids) != sum(r.blocks):
        fail(f"reduction.mids has {len(r.mids)} values, expected one per block ({sum(r.blocks)})")
    t = cfg.transformer
    if t.d_model % t.heads:
        fail(f"transformer.d_model {t.d_model} is not a multiple of transformer.heads {t.heads}")
    if t.pos_embedding not in ("sine", "fourier", "learned"):
        fail(f"transformer.pos_embedding: '{t.pos_embedding}' is not one of sine, fourier, learned")
    if t.pos_embedding in ("sine", "fourier") and t.d_model % 4:
        fail(f"transformer.d_model must be a multiple of 4 for the 2-D {t.pos_embedding} embedding")
    if t.query_pos and t.pos_embedding != "fourier":
        fail("transformer.query_pos needs transformer.pos_embedding = \"fourier\" (one code for both)")
    if not cfg.map_encoder.channels:
        fail("map_encoder.channels must not be empty")
    if cfg.topview.wedge_slope <= 0:
        fail("topview.wedge_slope must be positive")
    _ = (cfg.bev.rows, cfg.bev.cols, cfg.topview.rows, cfg.topview.cols)
    if any(v <= 0 for v in cfg.target_range):
        fail("target_range values must be positive")
    if cfg.view not in ("linear", "ipm"):
        fail(f"view: '{cfg.view}' is not one of linear, ipm")
    if cfg.view == "ipm" and (cfg.trunk.kind != "plain" or cfg.pose_head != "matching"):
        fail("view = \"ipm\" needs trunk.kind = \"plain\" (its 1/8 stage) and pose_head = \"matching\"")
    if cfg.pose_head not in ("regression", "matching"):
        fail(f"pose_head: '{cfg.pose_head}' is not one of regression, matching")
    mc = cfg.matching
    if cfg.pose_head == "matching":
        for axis, half in (("x", cfg.target_range[0]), ("y", cfg.target_range[1])):
            n = half / cfg.bev.cell_m
            if abs(n - round(n)) > 1e-9:
                fail(f"matching: target_range {axis} {half} m is not a whole number of {cfg.bev.cell_m} m BEV cells")
        if mc.yaw_steps < 2 or mc.yaw_steps % 2 == 0:
            fail("matching.yaw_steps must be odd and >= 3 (a hypothesis at zero yaw)")
        if mc.feat_dim <= 0 or mc.splat_sigma_m <= 0 or mc.window < 0:
            fail("matching.feat_dim and splat_sigma_m must be positive, window >= 0")
        if mc.splat_vectors < 0:
            fail("matching.splat_vectors must be >= 0 (0: splat every slot)")
        if len(mc.shift_phases) != 2 or any(int(p) != p or not 1 <= p <= 4 for p in mc.shift_phases):
            fail(f"matching.shift_phases must be two whole numbers 1 to 4 (x, y), not {list(mc.shift_phases)}")


def validate_train_config(cfg: TrainConfig, source: str) -> None:
    def fail(msg: str) -> None:
        raise ConfigError(f"{source}: {msg}")

    if cfg.loss.kind not in ("normalized", "paper"):
        fail(f"loss.kind: '{cfg.loss.kind}' is not one of normalized, paper")
    if cfg.optim.batch_size <= 0 or cfg.optim.total_samples < cfg.optim.batch_size:
        fail("optim.batch_size must be positive and at most optim.total_samples")
    if not 0 <= cfg.optim.warmup_frac < 1:
        fail("optim.warmup_frac must be in [0, 1)")
    if not cfg.data.train_dir:
        fail("data.train_dir is empty")
