"""The exported pair (trunk.onnx, head.onnx) run through onnxruntime, as the runtime runs it:
six batch-1 trunk calls, then one head call with the warp tables computed in numpy.

Used by export (parity), quantize (calibration inputs) and evaluate (metrics), so that the
ONNX path is one piece of code. Needs only numpy and onnxruntime (no torch), so it can also
serve CI checks of committed artifacts.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

TRUNK_INPUT = "image"
TRUNK_OUTPUT = "features"
HEAD_TABLE_INPUTS = ("warp_index", "warp_weight", "coverage")
HEAD_MAP_INPUTS = ("map", "element_mask", "vector_mask")
HEAD_OUTPUT = "delta"


def feature_name(cam: int) -> str:
    return f"feat_{cam}"


def session(path: str | Path, threads: int = 2) -> ort.InferenceSession:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


@dataclass
class OnnxPair:
    """trunk + head sessions of one exported variant folder (with its manifest)."""

    trunk: ort.InferenceSession
    head: ort.InferenceSession
    n_cams: int
    layout: str
    manifest: dict[str, Any]

    @staticmethod
    def open(folder: str | Path, threads: int = 2) -> "OnnxPair":
        folder = Path(folder)
        manifest = json.loads((folder / "manifest.json").read_text())
        return OnnxPair(session(folder / manifest["files"]["trunk"]["file"], threads),
                        session(folder / manifest["files"]["head"]["file"], threads),
                        int(manifest["n_cams"]), manifest["normalization"]["layout"], manifest)

    def trunk_input(self, image_hwc_u8: np.ndarray) -> np.ndarray:
        """One camera's u8 [H, W, 3] image in the trunk's input layout."""
        if self.layout == "u8_nhwc":
            return image_hwc_u8[None]
        norm = self.manifest["normalization"]
        x = image_hwc_u8.astype(np.float32).transpose(2, 0, 1)[None]
        mean = np.array(norm["mean"], dtype=np.float32).reshape(1, 3, 1, 1)
        std = np.array(norm["std"], dtype=np.float32).reshape(1, 3, 1, 1)
        return ((x - mean) / std).astype(np.float32)

    def features(self, images: np.ndarray) -> list[np.ndarray]:
        """images u8 [C, H, W, 3] -> C feature maps [1, ch, h, w]."""
        return [self.trunk.run([TRUNK_OUTPUT], {TRUNK_INPUT: self.trunk_input(images[c])})[0]
                for c in range(self.n_cams)]

    def head_feeds(self, feats: list[np.ndarray], tables: Any, m: np.ndarray, em: np.ndarray,
                   vm: np.ndarray) -> dict[str, np.ndarray]:
        feeds = {feature_name(c): f for c, f in enumerate(feats)}
        feeds.update({"warp_index": tables.index[None], "warp_weight": tables.weight[None],
                      "coverage": tables.coverage[None], "map": m[None], "element_mask": em[None],
                      "vector_mask": vm[None]})
        return feeds

    def delta(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
        return self.head.run([HEAD_OUTPUT], feeds)[0][0]
