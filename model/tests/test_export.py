"""Export parity (< 1e-4 on delta), the refusal on failed parity, pruning, int8, paper export."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from safetensors.numpy import load_file

from bevloc_model.checkpoint import load_model, model_payload, save_atomic
from bevloc_model.export import main as export_main
from bevloc_model.network import build_model
from bevloc_model.onnx_runner import OnnxPair
from bevloc_model.prune import main as prune_main
from bevloc_model import quantize
from bevloc_model.quantize import main as quantize_main
from bevloc_model.warp import warp_tables_numpy

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
_spec = importlib.util.spec_from_file_location(
    "check_artifacts", Path(__file__).resolve().parent.parent / "scripts" / "check_artifacts.py")
assert _spec is not None and _spec.loader is not None
check_artifacts = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check_artifacts)  # CI's artifact check: its head-split replay is tested here


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory: pytest.TempPathFactory, tiny_cfg) -> Path:
    torch.manual_seed(0)
    model = build_model(tiny_cfg)
    # non-trivial BN statistics, so that folding BN into the convs is exercised
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
    p = tmp_path_factory.mktemp("ck") / "tiny.pt"
    save_atomic({**model_payload(model), "kind": "model"}, p)
    return p


def test_export_parity_and_manifest(tmp_path: Path, tiny_ckpt: Path, synth_data: Path) -> None:
    out = tmp_path / "exp"
    assert export_main(["--checkpoint", str(tiny_ckpt), "--data", str(synth_data), "--out", str(out),
                        "--parity-samples", "4"]) == 0
    man = json.loads((out / "f32" / "manifest.json").read_text())
    assert man["parity"]["passed"] and man["parity"]["max_abs_delta_diff"] < 1e-4
    assert all(man["files"][r]["opset"] == 17 for r in ("trunk", "view", "head"))
    assert man["version"] == 2
    for role in ("view", "head"):
        assert "GridSample" not in man["files"][role]["ops"]
    # The view fusion is the runtime's loop, not a graph: no Gather of warp taps in the head.
    assert [i["name"] for i in man["files"]["view"]["inputs"]] == [f"feat_{c}" for c in range(6)]
    assert [o["name"] for o in man["files"]["view"]["outputs"]] == ["topviews"]
    names = [i["name"] for i in man["files"]["head"]["inputs"]]
    assert names == ["bev", "map", "element_mask", "vector_mask"]
    assert man["files"]["trunk"]["inputs"] == [{"name": "image", "dtype": "uint8", "shape": [1, 128, 320, 3]}]
    # The runtime cuts the head at head_split: the three parts give the whole head's delta.
    assert set(man["head_split"]) == {"bev_outputs", "map_outputs", "decoder_inputs"}
    split_errs, _ = check_artifacts.check_split(out / "f32", man, OnnxPair.open(out / "f32"))
    assert split_errs == []
    # static shapes everywhere
    for role in ("trunk", "view", "head"):
        g = onnx.load(str(out / "f32" / f"{role}.onnx"))
        for v in [*g.graph.input, *g.graph.output]:
            assert all(d.HasField("dim_value") for d in v.type.tensor_type.shape.dim)
    # the golden vectors replay through onnxruntime, and their tables are the numpy reference
    gold = load_file(str(out / "f32" / "golden.safetensors"))
    pair = OnnxPair.open(out / "f32")
    model, _ = load_model(tiny_ckpt)
    for s in range(gold["images"].shape[0]):
        t = warp_tables_numpy(gold["vehicle_from_camera"][s], model.warp_spec)
        np.testing.assert_array_equal(t.index, gold["warp_index"][s])
        feats = pair.features(gold["images"][s])
        d = pair.delta(pair.head_feeds(feats, t, gold["map"][s], gold["element_mask"][s], gold["vector_mask"][s]))
        np.testing.assert_allclose(d, gold["delta"][s], atol=1e-6)
        np.testing.assert_allclose(pair.bev(feats, t)[0], gold["bev"][s], atol=1e-6)
        np.testing.assert_allclose(gold["delta_torch"][s], gold["delta"][s], atol=1e-4)


def test_export_refuses_on_failed_parity(tmp_path: Path, tiny_ckpt: Path) -> None:
    out = tmp_path / "exp"
    assert export_main(["--checkpoint", str(tiny_ckpt), "--out", str(out), "--parity-samples", "1",
                        "--tol", "-1"]) == 1
    assert not (out / "f32").exists()


def test_prune_then_export_and_int8(tmp_path: Path, tiny_ckpt: Path, synth_data: Path) -> None:
    pr = tmp_path / "pruned"
    assert prune_main(["--checkpoint", str(tiny_ckpt), "--ratio", "0.5", "--out", str(pr)]) == 0
    model, _ = load_model(pr / "pruned.pt")
    assert model.cfg.trunk.channels == (4, 8, 8, 8) and len(model.cfg.reduction.mids) == 2
    assert "channels = [" in (pr / "model.toml").read_text()
    out = tmp_path / "exp"
    assert export_main(["--checkpoint", str(pr / "pruned.pt"), "--data", str(synth_data), "--out", str(out),
                        "--parity-samples", "2"]) == 0
    assert quantize_main(["--export", str(out), "--data", str(synth_data), "--calib-samples", "4",
                          "--check-samples", "2"]) == 0
    for variant in ("int8-qdq", "int8-qop"):
        man = json.loads((out / variant / "manifest.json").read_text())
        ops = set(man["files"]["trunk"]["ops"])
        assert ("QuantizeLinear" in ops) if variant == "int8-qdq" else ("QLinearConv" in ops)
        assert man["parity"]["max_abs_delta_diff"] < 0.5
        split_errs, _ = check_artifacts.check_split(out / variant, man, OnnxPair.open(out / variant))
        assert split_errs == [], split_errs


def _activation_scales(path: Path) -> dict[str, float]:
    """The scalar scales of a QOperator graph by name (weights are per channel, so vectors)."""
    g = onnx.load(str(path)).graph
    out = {}
    for init in g.initializer:
        v = onnx.numpy_helper.to_array(init)
        if init.name.endswith("_scale") and v.size == 1:
            out[init.name] = float(v)
    return out


def test_int8_percentile_calibration_narrows_activation_ranges(tmp_path: Path, tiny_ckpt: Path,
                                                               synth_data: Path) -> None:
    """--calib-method percentile cuts the tails: no activation range wider than MinMax's on the
    same calibration inputs, some narrower, and the manifest says which method made it."""
    scales = {}
    for method in ("minmax", "percentile"):
        out = tmp_path / method
        assert export_main(["--checkpoint", str(tiny_ckpt), "--data", str(synth_data), "--out", str(out),
                            "--parity-samples", "1"]) == 0
        assert quantize_main(["--export", str(out), "--data", str(synth_data), "--calib-samples", "4",
                              "--check-samples", "1", "--formats", "qop", "--calib-method", method,
                              "--calib-percentile", "99.0"]) == 0
        man = json.loads((out / "int8-qop" / "manifest.json").read_text())
        assert man["quantization"]["calibration"]["method"]["name"] == method
        scales[method] = _activation_scales(out / "int8-qop" / "trunk.onnx")
    mm, pc = scales["minmax"], scales["percentile"]
    assert mm.keys() == pc.keys() and mm
    assert all(pc[k] <= mm[k] * (1 + 1e-6) for k in mm)
    assert any(pc[k] < mm[k] * 0.99 for k in mm)


def test_int8_keep_float_and_calibration_cache(tmp_path: Path, tiny_ckpt: Path, synth_data: Path) -> None:
    """--keep-float leaves the named node a float Conv (and the manifest says so), 'none'
    quantizes every node, the default leaves sensitive_nodes float, a name that is no Conv or
    MatMul is refused, and --calib-cache gives the same graphs from its ranges."""
    out = tmp_path / "exp"
    assert export_main(["--checkpoint", str(tiny_ckpt), "--data", str(synth_data), "--out", str(out),
                        "--parity-samples", "1"]) == 0
    first = next(n.name for n in onnx.load(str(out / "f32" / "trunk.onnx")).graph.node if n.op_type == "Conv")
    base = ["--export", str(out), "--data", str(synth_data), "--calib-samples", "4", "--check-samples", "1",
            "--formats", "qop", "--calib-cache", str(tmp_path / "cache")]
    assert quantize_main([*base, "--keep-float", first]) == 0
    g = onnx.load(str(out / "int8-qop" / "trunk.onnx")).graph
    assert first in {n.name for n in g.node if n.op_type == "Conv"}
    assert any(n.op_type == "QLinearConv" for n in g.node)
    man = json.loads((out / "int8-qop" / "manifest.json").read_text())
    assert man["quantization"]["float_nodes"] == [first]
    assert (tmp_path / "cache" / "trunk.json").is_file()
    kept = (out / "int8-qop" / "head.onnx").read_bytes()
    assert quantize_main([*base, "--keep-float", "none"]) == 0  # ranges from the cache this time
    assert (out / "int8-qop" / "head.onnx").read_bytes() == kept
    assert first not in {n.name for n in onnx.load(str(out / "int8-qop" / "trunk.onnx")).graph.node
                         if n.op_type == "Conv"}
    # Without the flag: the nodes chosen on towns-val, the image's first Conv among them.
    assert quantize_main(base) == 0
    man = json.loads((out / "int8-qop" / "manifest.json").read_text())
    assert man["quantization"]["float_nodes"] == quantize.sensitive_nodes(out / "f32")
    assert man["quantization"]["float_nodes"][0] == first
    assert quantize_main([*base, "--keep-float", "/no/such/Conv"]) == 2


def test_calibration_reader_chunks() -> None:
    """The reader onnxruntime collects chunk by chunk: its length, a range, and a chunk size
    that divides the input count (the strided collection refuses a remainder)."""
    r = quantize._Reader(list(range(10)), lambda i: {"x": np.full(1, i, np.float32)})
    assert len(r) == 10
    r.set_range(start_index=4, end_index=7)
    got = []
    while (f := r.get_next()) is not None:
        got.append(int(f["x"][0]))
    assert got == [4, 5, 6]
    assert quantize.chunk_size(1536) == 64 and quantize.chunk_size(96) == 48
    assert quantize.chunk_size(7) == 7 and quantize.chunk_size(67) == 1


def test_paper_config_exports(tmp_path: Path) -> None:
    """The paper config builds and exports (untrained, random inputs) with parity."""
    out = tmp_path / "paper"
    assert export_main(["--config", str(CONFIGS / "paper.toml"), "--out", str(out), "--parity-samples", "1",
                        "--golden-samples", "1"]) == 0
    man = json.loads((out / "f32" / "manifest.json").read_text())
    assert man["files"]["trunk"]["inputs"][0]["shape"] == [1, 270, 480, 3]
    assert man["feature_map"]["shape"] == [1, 64, 17, 30]


@pytest.mark.parametrize("phases,symmetric", [((1, 1), False), ((1, 2), False), ((2, 2), True)])
def test_an_ipm_model_exports_with_parity(tmp_path: Path, edge_cfg, synth_data: Path, phases: tuple[int, int],
                                          symmetric: bool) -> None:
    """The IPM view (bevloc_model/ipm.py) through the same export: the view graph returns the
    feature maps stacked cell-major, the manifest names the view and the feature grid, and the
    golden tables are the IPM reference of each sample's rig and intrinsics. With sub-cell
    phases too (one map branch per phase, a broadcast MatMul of the scores), and with the
    symmetric hypothesis set (a constant added to the scores)."""
    import dataclasses

    from bevloc_model.ipm import IpmSpec, ipm_tables_numpy

    torch.manual_seed(0)
    cfg = dataclasses.replace(edge_cfg, view="ipm", pose_head="matching",
                              matching=dataclasses.replace(edge_cfg.matching, shift_phases=phases,
                                                           symmetric_shifts=symmetric))
    ck = tmp_path / "ipm.pt"
    save_atomic({**model_payload(build_model(cfg)), "kind": "model"}, ck)
    out = tmp_path / "exp"
    assert export_main(["--checkpoint", str(ck), "--data", str(synth_data), "--out", str(out),
                        "--parity-samples", "2", "--golden-samples", "2"]) == 0
    man = json.loads((out / "f32" / "manifest.json").read_text())
    assert man["parity"]["passed"]
    assert man["warp"]["view"] == "ipm"
    assert man["warp"]["ipm"] == {"feat_rows": 16, "feat_cols": 40, "stride": 8, "min_depth_m": 0.5}
    assert (man["warp"]["topview_rows"], man["warp"]["topview_cols"]) == (16, 40)
    assert man["feature_map"]["shape"] == [1, 48 + 32, 16, 40]
    assert man["files"]["view"]["outputs"][0]["shape"] == [1, 6 * 16 * 40, 80]
    # The map branch ends at the map features (the map cut), so the runtime holds them, not the
    # correlation's unfold of them into every shift (45x larger), as the branch's output.
    assert "/matching/map_net/map_net.2/Conv_output_0" in man["head_split"]["map_outputs"]
    assert not any("map_cut" in t for t in man["head_split"]["decoder_inputs"])
    gold = load_file(str(out / "f32" / "golden.safetensors"))
    for s in range(gold["images"].shape[0]):
        t = ipm_tables_numpy(gold["vehicle_from_camera"][s], gold["intrinsics"][s], IpmSpec.from_model(cfg))
        np.testing.assert_array_equal(t.index, gold["warp_index"][s])
        np.testing.assert_array_equal(t.weight, gold["warp_weight"][s])
