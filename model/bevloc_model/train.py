"""Training: one command from a config file, resumable exactly.

    python -m bevloc_model.train --config model/configs/train_edge.toml
    python -m bevloc_model.train --config model/configs/train_edge.toml --resume
    torchrun --nproc_per_node=4 -m bevloc_model.train --config ...     # DDP, unchanged code

Recipe (the prototype's, which got off the "predict zero" plateau): AdamW, peak lr 5e-4, 5%
linear warmup then cosine decay, batch 16, grad-norm clip 5, bf16 autocast (on this CPU it
roughly doubles throughput), a fresh perturbation drawn per use of a sample.

Everything goes to ``<run.out_dir>/<run.name>/``: ``log.jsonl`` (one JSON object per log or
validation event), ``last.pt`` (every ``checkpoint_every_minutes``/``_steps``, at the end and
on SIGTERM/SIGINT), ``best.pt`` (lowest validation pose loss), ``config.json``.

Exact resume: the sequence of (sample, perturbation) pairs is a function of (seed, epoch)
(:class:`bevloc_model.data.PairSampler`), and the checkpoint holds model, optimizer,
scheduler, step, the position in the epoch and every RNG state, so ``--resume`` continues
with the very batches and updates an uninterrupted run would have made.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import random
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader
from tqdm import tqdm

from .checkpoint import CheckpointError, load_checkpoint, load_model, model_payload, save_atomic
from .config import (ConfigError, ModelConfig, TrainConfig, load_train_config, model_config_from_dict,
                     parse_overrides, to_dict)
from .data import BevlocDataset, DatasetError, PairSampler, all_pairs, collate
from .inference import PairView, forward_batch, loader, predict, to_device
from .loss import total_loss
from .network.attn_target import attention_loss, attention_target
from .metrics import report
from .network import BevLocator, build_model
from .network.aux import resample_truth


class TrainError(RuntimeError):
    pass


@dataclasses.dataclass
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed() -> tuple[Dist, torch.device]:
    """DDP when launched by torchrun (WORLD_SIZE > 1): NCCL on CUDA, gloo on CPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    d = Dist(int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0")))
    if torch.cuda.is_available():
        device = torch.device("cuda", d.local_rank)
        torch.cuda.set_device(device)
    else:
        device = torch.device("cpu")
    if world > 1:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return d, device


def lr_factor(step: int, total: int, warmup: int, min_frac: float) -> float:
    """Linear warmup from 0 to 1 over ``warmup`` steps, then cosine from 1 to ``min_frac``."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    t = (step - warmup) / max(1, total - warmup)
    return min_frac + (1.0 - min_frac) * 0.5 * (1.0 + math.cos(math.pi * min(1.0, t)))


def param_groups(model: torch.nn.Module, wd: float) -> list[dict[str, Any]]:
    """Weight decay on matrices and conv kernels only (not on biases, norms, embeddings)."""
    decay: list[torch.nn.Parameter] = []
    no_decay: list[torch.nn.Parameter] = []
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        (decay if p.ndim >= 2 and not name.endswith("pos.pe") else no_decay).append(p)
    return [{"params": decay, "weight_decay": wd}, {"params": no_decay, "weight_decay": 0.0}]


def rng_state() -> dict[str, Any]:
    st: dict[str, Any] = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def set_rng_state(st: dict[str, Any]) -> None:
    torch.set_rng_state(st["torch"])
    np.random.set_state(st["numpy"])
    random.setstate(st["python"])
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])


def _same_config(saved: dict[str, Any], now: dict[str, Any], prefix: str, ignore: tuple[str, ...]) -> None:
    """Raises when ``now`` differs from ``saved`` anywhere but under ``ignore``."""
    for key in sorted(set(saved) | set(now)):
        path = f"{prefix}{key}"
        if path in ignore:
            continue
        a, b = saved.get(key), now.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            _same_config(a, b, path + ".", ignore)
        elif a != b:
            raise TrainError(f"--resume: config key '{path}' is {b!r} now but {a!r} in the checkpoint; "
                             "an exact resume needs the same config (start a new run.name instead)")


def _worker_init(_: int) -> None:
    """Loader workers ignore SIGTERM/SIGINT sent to the whole process group: the main process
    finishes its step, checkpoints, and then shuts them down."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class StopFlag:
    """Set by SIGTERM/SIGINT; the loop checkpoints at the next step boundary and exits."""

    def __init__(self) -> None:
        self.signum = 0
        for s in (signal.SIGTERM, signal.SIGINT):
            signal.signal(s, self._handler)

    def _handler(self, signum: int, frame: Any) -> None:
        self.signum = signum

    def __bool__(self) -> bool:
        return self.signum != 0


class Trainer:
    def __init__(self, tcfg: TrainConfig, mcfg: ModelConfig, d: Dist, device: torch.device,
                 resume: Path | None, init_from: Path | None, max_steps: int | None) -> None:
        self.tcfg, self.mcfg, self.d, self.device = tcfg, mcfg, d, device
        self.run_dir = Path(tcfg.run.out_dir) / tcfg.run.name
        self.max_steps = max_steps
        torch.manual_seed(tcfg.run.seed + d.rank)
        np.random.seed((tcfg.run.seed + d.rank) % 2**32)
        random.seed(tcfg.run.seed + d.rank)

        self.train_ds = BevlocDataset(tcfg.data.train_dir, seed=tcfg.run.seed, expect_cams=mcfg.input.n_cams,
                                      expect_image_hw=(mcfg.input.image_h, mcfg.input.image_w))
        self.val_ds = (BevlocDataset(tcfg.data.val_dir, expect_cams=mcfg.input.n_cams,
                                     expect_image_hw=(mcfg.input.image_h, mcfg.input.image_w))
                       if tcfg.data.val_dir else None)
        self.sampler = PairSampler(len(self.train_ds), self.train_ds.k, tcfg.run.seed, d.rank, d.world)
        self.batch = tcfg.optim.batch_size
        self.steps_per_epoch = self.sampler.per_rank() // self.batch
        if self.steps_per_epoch == 0:
            raise TrainError(f"{tcfg.data.train_dir}: {len(self.train_ds)} samples is less than one batch per rank")
        self.total_steps = tcfg.optim.total_samples // (self.batch * d.world)
        self.warmup = int(round(tcfg.optim.warmup_frac * self.total_steps))

        self.model: BevLocator = build_model(mcfg).to(device)
        if init_from is not None:
            src, _ = load_model(init_from, device)
            # Weights carry over whenever every tensor of this model exists in the source with
            # the same shape: a config change that adds no parameter (the positional code)
            # keeps the trained trunk, and one that drops a module (the encoder ablation)
            # leaves that module's weights behind.
            have, want = src.state_dict(), self.model.state_dict()
            bad = sorted(k for k in want if k not in have or have[k].shape != want[k].shape)
            if bad:
                raise TrainError(f"--init-from {init_from}: its weights do not fit {tcfg.model_config} "
                                 f"(first mismatch: {bad[0]})")
            self.model.load_state_dict({k: have[k] for k in want})
        self.ddp: torch.nn.Module = self.model
        if d.world > 1:
            unused = mcfg.aux.seg and tcfg.loss.aux_seg_weight <= 0  # seg head present but idle
            self.ddp = torch.nn.parallel.DistributedDataParallel(
                self.model, device_ids=[device.index] if device.type == "cuda" else None,
                find_unused_parameters=unused)
        o = tcfg.optim
        fused = device.type in ("cpu", "cuda")
        self.opt = torch.optim.AdamW(param_groups(self.model, o.weight_decay), lr=o.lr, betas=o.betas, fused=fused)
        self.sched = torch.optim.lr_scheduler.LambdaLR(
            self.opt, lambda s: lr_factor(s, self.total_steps, self.warmup, o.min_lr_frac))
        self.step = 0
        self.epoch = 0
        self.epoch_pos = 0  # batches of this epoch already consumed
        self.samples_seen = 0
        self.best_val = math.inf
        self.train_seconds = 0.0
        if resume is not None:
            self._resume(resume)
        self.scale = self.model.head.pose.scale

    # -- checkpoints ----------------------------------------------------------------------

    def _payload(self) -> dict[str, Any]:
        return {
            **model_payload(self.model),
            "optimizer": self.opt.state_dict(),
            "scheduler": self.sched.state_dict(),
            "step": self.step,
            "epoch": self.epoch,
            "epoch_pos": self.epoch_pos,
            "samples_seen": self.samples_seen,
            "best_val": self.best_val,
            "train_seconds": self.train_seconds,
            "rng": rng_state(),
            "train_config": to_dict(self.tcfg),
            "world_size": self.d.world,
            "kind": "train",
        }

    def save(self, name: str = "last.pt") -> Path:
        path = self.run_dir / name
        if self.d.main:
            save_atomic(self._payload(), path)
        return path

    def _resume(self, path: Path) -> None:
        ck = load_checkpoint(path, self.device)
        if ck.get("kind") != "train":
            raise CheckpointError(f"{path}: not a training checkpoint (no optimizer state); use --init-from")
        _same_config(ck["model_config"], to_dict(self.mcfg), "model.", ())
        _same_config(ck["train_config"], to_dict(self.tcfg), "", (
            "run.log_every_steps", "run.checkpoint_every_steps", "run.checkpoint_every_minutes",
            "run.val_every_steps", "run.val_every_minutes", "run.progress_bar", "run.threads",
            "data.num_workers", "data.train_dir", "data.val_dir"))
        if ck.get("world_size", 1) != self.d.world:
            raise TrainError(f"{path}: saved with world size {ck.get('world_size')}, now {self.d.world}")
        self.model.load_state_dict(ck["model"])
        self.opt.load_state_dict(ck["optimizer"])
        self.sched.load_state_dict(ck["scheduler"])
        self.step, self.epoch, self.epoch_pos = ck["step"], ck["epoch"], ck["epoch_pos"]
        self.samples_seen, self.best_val = ck["samples_seen"], ck["best_val"]
        self.train_seconds = ck.get("train_seconds", 0.0)
        set_rng_state(ck["rng"])

    # -- data -----------------------------------------------------------------------------

    def _epoch_loader(self) -> DataLoader:
        self.sampler.set_epoch(self.epoch, self.epoch_pos * self.batch)
        nw = self.tcfg.data.num_workers
        return DataLoader(self.train_ds, batch_size=self.batch, sampler=self.sampler, num_workers=nw,
                          collate_fn=collate, drop_last=True, persistent_workers=False,
                          prefetch_factor=4 if nw > 0 else None, worker_init_fn=_worker_init if nw > 0 else None)

    # -- logging --------------------------------------------------------------------------

    def log(self, record: dict[str, Any], bar: tqdm | None = None) -> None:
        if not self.d.main:
            return
        record = {"time": time.time(), **record}
        with open(self.run_dir / "log.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")
        line = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in record.items()
                        if k != "time" and not isinstance(v, dict))
        (bar.write if bar is not None else print)(line, file=sys.stdout)
        sys.stdout.flush()

    # -- validation -----------------------------------------------------------------------

    def validate(self) -> dict[str, Any] | None:
        if self.val_ds is None or not self.d.main:
            return None
        pairs = all_pairs(len(self.val_ds), self.val_ds.k, self.tcfg.data.val_max_pairs)
        view = PairView(self.val_ds, pairs)
        out = predict(self.model, loader(view, self.batch, self.tcfg.data.num_workers), self.device,
                      self.tcfg.run.bf16)
        delta = torch.from_numpy(out["delta"])
        parts = total_loss(delta, torch.from_numpy(out["target"]), self.scale.cpu(), self.tcfg.loss)
        rep = report(out["delta"], out["target"], out["has_cue"])
        rec = {"event": "val", "step": self.step, "samples": self.samples_seen, "val_pose_loss": float(parts.pose),
               **{f"val_{k}": v for k, v in rep["refined"].items() if k != "n"},
               "val_init_lat_mae": rep["initial"]["lat_mae"], "val_init_lon_mae": rep["initial"]["lon_mae"],
               "val_init_yaw_mae": rep["initial"]["yaw_mae"], "val_pairs": len(pairs)}
        if float(parts.pose) < self.best_val:
            self.best_val = float(parts.pose)
            self.save("best.pt")
            rec["best"] = True
        return rec

    # -- loop -----------------------------------------------------------------------------

    def _should_stop(self, stop: StopFlag) -> bool:
        """The stop flag, agreed by all ranks (so no rank waits in an all-reduce alone)."""
        if self.d.world == 1:
            return bool(stop)
        t = torch.tensor([1.0 if stop else 0.0], device=self.device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        if t.item() > 0 and not stop:
            stop.signum = signal.SIGTERM
        return t.item() > 0

    def fit(self, stop: StopFlag) -> int:
        r = self.tcfg.run
        if self.d.main:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            (self.run_dir / "config.json").write_text(json.dumps(
                {"train_config": to_dict(self.tcfg), "model_config": to_dict(self.mcfg)}, indent=2))
        self.log({"event": "start", "step": self.step, "total_steps": self.total_steps, "world": self.d.world,
                  "device": str(self.device), "train_pairs": self.train_ds.pairs,
                  "params": sum(p.numel() for p in self.model.parameters())})
        bar = tqdm(total=self.total_steps, initial=self.step, disable=not (self.d.main and r.progress_bar),
                   dynamic_ncols=True, mininterval=2.0 if sys.stderr.isatty() else 30.0, unit="step")
        t_ck = t_val = time.monotonic()
        window_t, window_n = time.monotonic(), 0
        acc: dict[str, float] = {}
        end_step = self.total_steps if self.max_steps is None else min(self.total_steps, self.step + self.max_steps)
        self.ddp.train()
        it = iter(self._epoch_loader()) if self.step < end_step else None
        exit_code = 0
        while self.step < end_step:
            if self._should_stop(stop):
                break
            try:
                batch = next(it)  # type: ignore[arg-type]
            except StopIteration:
                self.epoch, self.epoch_pos = self.epoch + 1, 0
                it = iter(self._epoch_loader())
                continue
            except Exception:
                if stop:  # the loader's workers were killed with us
                    break
                raise
            t0 = time.monotonic()
            batch = to_device(batch, self.device)
            lc = self.tcfg.loss
            with_seg = self.mcfg.aux.seg and lc.aux_seg_weight > 0
            with_aux = with_seg or lc.aux_attn_weight > 0
            out = forward_batch(self.ddp, batch, r.bf16, with_aux=with_aux)
            truth = resample_truth(batch["bev_truth"], self.mcfg.bev) if with_seg else None
            attn = None
            if lc.aux_attn_weight > 0 and out.cross_attn:
                head = self.model.head
                tgt, valid = attention_target(batch["map"], batch["vector_mask"], batch["element_mask"],
                                              batch["target"], self.mcfg.bev, head.token_hw, head.token_stride)
                attn = attention_loss(out.cross_attn, tgt, valid)
            parts = total_loss(out.delta, batch["target"], self.scale, lc, out.seg_logits if with_seg else None,
                               truth, attn)
            self.opt.zero_grad(set_to_none=True)
            parts.total.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.tcfg.optim.grad_clip)
            self.opt.step()
            self.sched.step()
            self.step += 1
            self.epoch_pos += 1
            self.samples_seen += self.batch * self.d.world
            self.train_seconds += time.monotonic() - t0
            window_n += self.batch * self.d.world
            for k, v in (("loss", parts.total), ("pose", parts.pose), ("x", parts.x), ("y", parts.y),
                         ("yaw", parts.yaw), ("seg", parts.seg), ("attn", parts.attn),
                         ("gnorm", gnorm)):
                acc[k] = acc.get(k, 0.0) + float(v.detach())
            acc["n"] = acc.get("n", 0.0) + 1
            bar.update(1)
            if not math.isfinite(float(parts.total.detach())):
                self.log({"event": "error", "step": self.step, "msg": "non-finite loss"}, bar)
                exit_code = 3
                break
            if self.step % r.log_every_steps == 0 or self.step == end_step:
                now = time.monotonic()
                n = acc.pop("n")
                rec = {"event": "train", "step": self.step, "epoch": self.epoch, "samples": self.samples_seen,
                       "lr": self.sched.get_last_lr()[0], **{k: v / n for k, v in acc.items()},
                       "samples_per_hour": window_n / max(1e-9, now - window_t) * 3600}
                self.log(rec, bar)
                bar.set_postfix(loss=f"{rec['loss']:.4f}", sph=f"{rec['samples_per_hour']:.0f}")
                acc, window_t, window_n = {}, now, 0
            now = time.monotonic()
            if (r.val_every_steps and self.step % r.val_every_steps == 0) or \
                    (r.val_every_minutes and now - t_val >= 60 * r.val_every_minutes):
                val = self.validate()
                if val:
                    self.log(val, bar)
                t_val = time.monotonic()
                window_t, window_n = time.monotonic(), 0
            if (r.checkpoint_every_steps and self.step % r.checkpoint_every_steps == 0) or \
                    (r.checkpoint_every_minutes and now - t_ck >= 60 * r.checkpoint_every_minutes):
                self.save()
                t_ck = time.monotonic()
        bar.close()
        it = None
        if stop:
            self.save()
            self.log({"event": "stopped", "step": self.step, "signal": stop.signum,
                      "msg": f"checkpoint saved to {self.run_dir / 'last.pt'}; continue with --resume"})
            return 128 + stop.signum
        if self.step >= self.total_steps:
            val = self.validate()
            if val:
                self.log(val)
        self.save()
        self.log({"event": "end" if self.step >= self.total_steps else "pause", "step": self.step,
                  "samples": self.samples_seen, "train_seconds": self.train_seconds})
        return exit_code


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Train BEV-Locator from a train config")
    ap.add_argument("--config", required=True, help="train config TOML (names its model config)")
    ap.add_argument("--resume", nargs="?", const="", default=None,
                    help="continue from runs/<name>/last.pt (or the given checkpoint) exactly")
    ap.add_argument("--init-from", default=None, help="start from these weights (e.g. a pruned checkpoint)")
    ap.add_argument("--set", action="append", default=[], help="train config override, e.g. optim.lr=3e-4")
    ap.add_argument("--model-set", action="append", default=[], help="model config override, "
                    "e.g. transformer.pe_in_value=false")
    ap.add_argument("--max-steps", type=int, default=None, help="stop (with a checkpoint) after N steps of this call")
    args = ap.parse_args(argv)
    try:
        tcfg, mcfg = load_train_config(args.config, parse_overrides(args.set), parse_overrides(args.model_set))
        torch.set_num_threads(tcfg.run.threads)
        d, device = setup_distributed()
        run_dir = Path(tcfg.run.out_dir) / tcfg.run.name
        resume: Path | None = None
        if args.resume is not None:
            resume = Path(args.resume) if args.resume else run_dir / "last.pt"
            if not resume.is_file():
                raise CheckpointError(f"{resume}: checkpoint not found (start without --resume)")
        elif (run_dir / "last.pt").exists():
            raise TrainError(f"{run_dir} already holds a checkpoint: pass --resume to continue it, "
                             "or choose another run.name")
        stop = StopFlag()
        trainer = Trainer(tcfg, mcfg, d, device, resume, Path(args.init_from) if args.init_from else None,
                          args.max_steps)
        code = trainer.fit(stop)
    except (ConfigError, DatasetError, CheckpointError, TrainError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        if dist.is_available() and dist.is_initialized():
            dist.destroy_process_group()
    return code


if __name__ == "__main__":
    sys.exit(main())
