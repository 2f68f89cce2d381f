"""Training: overfitting 16 samples, exact resume, the SIGTERM checkpoint, the lr schedule."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from bevloc_model.checkpoint import load_checkpoint
from bevloc_model.config import LossConfig
from bevloc_model.data import BevlocDataset, collate
from bevloc_model.inference import forward_batch
from bevloc_model.loss import total_loss
from bevloc_model.network import build_model
from bevloc_model.train import lr_factor, main as train_main

from conftest import make_dataset

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def test_overfit_16_samples(tiny_cfg, tmp_path: Path) -> None:
    """The tiny model (at 64 x 160 images, to stay fast) fits 16 random samples."""
    torch.manual_seed(0)
    ds = BevlocDataset(make_dataset(tmp_path / "d", n=16, k=1, shard_size=16, seed=3, h=64, w=160))
    batch = collate([ds[(i, 0)] for i in range(16)])
    cfg64 = dataclasses.replace(tiny_cfg, input=dataclasses.replace(tiny_cfg.input, image_h=64, image_w=160))
    model = build_model(cfg64).train()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=0.0)
    cfg = LossConfig(aux_seg_weight=0.0)
    losses = []
    for _ in range(150):
        out = forward_batch(model, batch, bf16=False)
        loss = total_loss(out.delta, batch["target"], model.head.pose.scale, cfg).total
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        if losses[-1] < losses[0] / 20:
            break
    # Bounded by the step count, not by wall time: timing belongs in benchmarks.
    assert min(losses[-5:]) < losses[0] / 10, (losses[0], losses[-5:])


@pytest.fixture(scope="module")
def small_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("small"), n=8, k=2, shard_size=4, h=64, w=160)


def _tiny64(tmp: Path) -> Path:
    p = tmp / "tiny64.toml"
    if not p.exists():
        text = (CONFIGS / "tiny.toml").read_text().replace("image_h = 128", "image_h = 64").replace("image_w = 320", "image_w = 160")
        p.write_text(text)
    return p


def _train_toml(tmp: Path, data: Path, name: str, total: int = 64) -> Path:
    p = tmp / f"{name}.toml"
    p.write_text(f'''model_config = "{_tiny64(tmp)}"
[run]
name = "{name}"
out_dir = "{tmp / 'runs'}"
seed = 3
bf16 = false
log_every_steps = 2
checkpoint_every_steps = 0
checkpoint_every_minutes = 0.0
val_every_steps = 4
val_every_minutes = 0.0
progress_bar = false
[data]
train_dir = "{data}"
val_dir = "{data}"
num_workers = 0
val_max_pairs = 8
[optim]
batch_size = 4
total_samples = {total}
''')
    return p


def test_resume_is_exact(tmp_path: Path, small_data: Path) -> None:
    a = _train_toml(tmp_path, small_data, "straight")
    assert train_main(["--config", str(a)]) == 0  # 16 steps, 2 epochs + val + checkpoints
    b = _train_toml(tmp_path, small_data, "resumed")
    assert train_main(["--config", str(b), "--max-steps", "7"]) == 0
    assert train_main(["--config", str(b), "--resume"]) == 0
    ka = load_checkpoint(tmp_path / "runs" / "straight" / "last.pt")
    kb = load_checkpoint(tmp_path / "runs" / "resumed" / "last.pt")
    assert ka["step"] == kb["step"] == 16
    for (n, x), y in zip(ka["model"].items(), kb["model"].values()):
        assert torch.equal(x, y), n
    log = [json.loads(l) for l in (tmp_path / "runs" / "resumed" / "log.jsonl").read_text().splitlines()]
    assert any(r["event"] == "val" for r in log) and log[-1]["event"] == "end"


def test_refuses_to_overwrite_and_bad_resume(tmp_path: Path, small_data: Path) -> None:
    a = _train_toml(tmp_path, small_data, "r")
    assert train_main(["--config", str(a), "--max-steps", "1"]) == 0
    assert train_main(["--config", str(a), "--max-steps", "1"]) == 2  # exists, no --resume
    assert train_main(["--config", str(a), "--resume", str(tmp_path / "missing.pt")]) == 2
    bad = tmp_path / "runs" / "r" / "last.pt"
    bad.write_bytes(bad.read_bytes()[:1000])
    assert train_main(["--config", str(a), "--resume"]) == 2
    # a changed recipe cannot resume "exactly"
    assert train_main(["--config", str(a), "--resume", "--set", "optim.lr=1e-3"]) == 2


def test_sigterm_writes_a_checkpoint(tmp_path: Path, small_data: Path) -> None:
    cfg = _train_toml(tmp_path, small_data, "sig", total=100000)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "bevloc_model.train", "--config", str(cfg)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    assert p.stdout is not None
    for line in p.stdout:
        if "event=train" in line:
            break
    p.send_signal(signal.SIGTERM)
    rest = p.communicate(timeout=60)[0]
    assert p.returncode == 128 + signal.SIGTERM, rest
    ck = load_checkpoint(tmp_path / "runs" / "sig" / "last.pt")
    assert ck["step"] >= 2 and "continue with --resume" in rest


def test_lr_schedule() -> None:
    assert lr_factor(0, 100, 5, 0.0) == pytest.approx(0.2)
    assert lr_factor(4, 100, 5, 0.0) == pytest.approx(1.0)
    assert lr_factor(5, 100, 5, 0.0) == pytest.approx(1.0)
    assert lr_factor(99, 100, 5, 0.1) == pytest.approx(0.1, abs=1e-3)


def test_init_from_carries_fitting_weights_and_refuses_others(tmp_path: Path, small_data: Path) -> None:
    """--init-from: a config that drops a module (the encoder ablation) starts from the
    source's other weights; one that changes a tensor's shape is refused (exit 2 or 1)."""
    a = _train_toml(tmp_path, small_data, "src")
    assert train_main(["--config", str(a), "--max-steps", "1"]) == 0
    src = tmp_path / "runs" / "src" / "last.pt"
    b = _train_toml(tmp_path, small_data, "noenc")
    assert train_main(["--config", str(b), "--init-from", str(src), "--max-steps", "0",
                       "--model-set", "transformer.encoder=false"]) == 0
    c = _train_toml(tmp_path, small_data, "wider")
    assert train_main(["--config", str(c), "--init-from", str(src), "--max-steps", "0",
                       "--model-set", "transformer.ffn=24"]) != 0


def test_predict_says_which_pairs_hold_a_map_element(tiny_cfg, tmp_path: Path) -> None:
    """inference.predict reports, per pair, whether its map tensor holds an element (the
    runtime localizes only those): evaluate's "map element in range" rows read it."""
    from bevloc_model.inference import predict

    ds = BevlocDataset(make_dataset(tmp_path / "d", n=4, k=1, shard_size=4, seed=5, h=64, w=160))
    cfg64 = dataclasses.replace(tiny_cfg, input=dataclasses.replace(tiny_cfg.input, image_h=64, image_w=160))
    model = build_model(cfg64)
    batch = collate([ds[(i, 0)] for i in range(4)])
    assert bool((batch["element_mask"].sum(1) > 0).all()), "the synthetic maps hold elements"
    batch["element_mask"][1] = 0.0  # pair 1: no element in range
    out = predict(model, [batch], torch.device("cpu"), bf16=False)
    assert out["mapped"].tolist() == [True, False, True, True]
    assert out["delta"].shape == (4, 3)
