"""Running the torch model over a dataset: shared by validation and evaluation."""

from __future__ import annotations

from contextlib import nullcontext
from typing import Any, Iterable, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from .data import BevlocDataset, collate
from .network import BevLocator, HeadOutput


def autocast(device: torch.device, enabled: bool) -> Any:
    """bf16 autocast on CPU (AMX/AVX512-BF16) or CUDA; a no-op when disabled."""
    if not enabled:
        return nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)


def to_device(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def forward_batch(model: BevLocator | torch.nn.Module, batch: dict[str, torch.Tensor], bf16: bool,
                  with_aux: bool = False) -> HeadOutput:
    """The model on a collated batch (already on the model's device)."""
    core: BevLocator = model.module if hasattr(model, "module") else model  # type: ignore[assignment]
    tables = core.tables(batch["vehicle_from_camera"], batch.get("intrinsics"))
    with autocast(batch["images"].device, bf16):
        return model(batch["images"], batch["vehicle_from_camera"], batch["map"], batch["element_mask"],
                     batch["vector_mask"], with_aux=with_aux, tables=tables)


class PairView(Dataset[dict[str, torch.Tensor]]):
    """A fixed list of (sample, perturbation) pairs of a dataset; with ``image_shift``, each
    item's images (and nothing else) come from the pair ``image_shift`` places further on:
    the image ablation, in which the cameras show another place."""

    def __init__(self, ds: BevlocDataset, pairs: Sequence[tuple[int, int]], image_shift: int = 0) -> None:
        self.ds, self.pairs, self.shift = ds, list(pairs), image_shift

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, p: int) -> dict[str, torch.Tensor]:
        item = self.ds[self.pairs[p]]
        if self.shift:
            other = self.pairs[(p + self.shift) % len(self.pairs)][0]
            item["images"] = torch.from_numpy(self.ds.read(other, ("images",))["images"])
        return item


def loader(view: Dataset[dict[str, torch.Tensor]], batch_size: int, workers: int) -> DataLoader:
    return DataLoader(view, batch_size=batch_size, shuffle=False, num_workers=workers, collate_fn=collate)


@torch.no_grad()
def predict(model: BevLocator | torch.nn.Module, batches: Iterable[dict[str, torch.Tensor]],
            device: torch.device, bf16: bool) -> dict[str, np.ndarray]:
    """delta [N, 3], target [N, 3], has_cue [N] and mapped [N] (the map tensor holds an element:
    the runtime localizes only such a frame) over the batches (model in eval mode)."""
    was = model.training
    model.eval()
    preds, targets, cues, mapped = [], [], [], []
    for batch in batches:
        batch = to_device(batch, device)
        out = forward_batch(model, batch, bf16)
        preds.append(out.delta.float().cpu().numpy())
        targets.append(batch["target"].cpu().numpy())
        cues.append(batch["has_cue"].reshape(-1).cpu().numpy())
        mapped.append((batch["element_mask"].reshape(len(batch["target"]), -1).sum(1) > 0).cpu().numpy())
    model.train(was)
    return {"delta": np.concatenate(preds), "target": np.concatenate(targets), "has_cue": np.concatenate(cues),
            "mapped": np.concatenate(mapped)}
