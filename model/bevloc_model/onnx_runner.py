"""The exported graphs (trunk.onnx, view.onnx, head.onnx) run through onnxruntime, as the
runtime runs them: six batch-1 trunk calls, one view call (the six View Relation maps), the
view fusion (bilinear taps of the warp tables, camera mean) in numpy as the runtime does it in
Rust, then one head call from the BEV grid to the pose.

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

from .view_tables import ViewSpec, view_tables

TRUNK_INPUT = "image"
TRUNK_OUTPUT = "features"
VIEW_OUTPUT = "topviews"
# The view fusion's tables (rig-dependent, computed at start); not graph inputs since manifest
# version 2, but the golden sample's names.
HEAD_TABLE_INPUTS = ("warp_index", "warp_weight", "coverage")
HEAD_BEV_INPUT = "bev"
HEAD_MAP_INPUTS = ("map", "element_mask", "vector_mask")
HEAD_OUTPUT = "delta"
HEAD_SIGMA_OUTPUT = "sigma"  # matching heads only: per-axis one-sigma of delta (m, m, rad)


def feature_name(cam: int) -> str:
    return f"feat_{cam}"


def session(graph: str | Path | bytes, threads: int = 2) -> ort.InferenceSession:
    """An onnxruntime CPU session of a graph file (or a serialized graph)."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    src = graph if isinstance(graph, bytes) else str(graph)
    return ort.InferenceSession(src, opts, providers=["CPUExecutionProvider"])


def fuse_views(stacked: np.ndarray, tables: Any, bev_hw: tuple[int, int]) -> np.ndarray:
    """The view fusion: stacked top views [1, cams*T, C] and the warp tables (index, weight
    [cams, 4, N], coverage [N]) -> BEV [1, C, rows, cols]. The same sum order as the model's
    exported form and the runtime: camera by camera, tap by tap."""
    src = stacked[0]
    n = tables.index.shape[-1]
    acc = np.zeros((n, src.shape[1]), dtype=np.float32)
    for cam in range(tables.index.shape[0]):
        for k in range(tables.index.shape[1]):
            acc += src[tables.index[cam, k]] * tables.weight[cam, k][:, None]
    bev = acc / tables.coverage.reshape(n, 1)
    return np.ascontiguousarray(bev.T.reshape(1, src.shape[1], *bev_hw), dtype=np.float32)


@dataclass
class OnnxPair:
    """trunk + view + head sessions of one exported variant folder (with its manifest)."""

    trunk: ort.InferenceSession
    view: ort.InferenceSession
    head: ort.InferenceSession
    n_cams: int
    layout: str
    manifest: dict[str, Any]

    @staticmethod
    def open(folder: str | Path, threads: int = 2) -> "OnnxPair":
        folder = Path(folder)
        manifest = json.loads((folder / "manifest.json").read_text())
        return OnnxPair.from_files(folder, manifest, threads)

    @staticmethod
    def from_files(folder: Path, manifest: dict[str, Any], threads: int = 2) -> "OnnxPair":
        files = manifest["files"]
        return OnnxPair(session(folder / files["trunk"]["file"], threads),
                        session(folder / files["view"]["file"], threads),
                        session(folder / files["head"]["file"], threads),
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

    def view_feeds(self, feats: list[np.ndarray]) -> dict[str, np.ndarray]:
        return {feature_name(c): f for c, f in enumerate(feats)}

    def topviews(self, feats: list[np.ndarray]) -> np.ndarray:
        """C feature maps -> stacked top views [1, cams*T, ch]."""
        return self.view.run([VIEW_OUTPUT], self.view_feeds(feats))[0]

    def bev(self, feats: list[np.ndarray], tables: Any) -> np.ndarray:
        g = self.manifest["bev_grid"]
        return fuse_views(self.topviews(feats), tables, (int(g["rows"]), int(g["cols"])))

    def head_feeds(self, feats: list[np.ndarray], tables: Any, m: np.ndarray, em: np.ndarray,
                   vm: np.ndarray) -> dict[str, np.ndarray]:
        """The head graph's inputs: the BEV grid fused from ``feats`` and the map tensors."""
        return {HEAD_BEV_INPUT: self.bev(feats, tables), "map": m[None], "element_mask": em[None],
                "vector_mask": vm[None]}

    def item_feeds(self, item: dict[str, np.ndarray], spec: ViewSpec) -> tuple[dict[str, np.ndarray], Any]:
        """One dataset item (numpy arrays) -> the head graph's inputs and the rig's view tables
        (the tables are part of the golden sample, so callers that write one keep them)."""
        t = view_tables(spec, item["vehicle_from_camera"], item["intrinsics"])
        return self.head_feeds(self.features(item["images"]), t, item["map"], item["element_mask"],
                               item["vector_mask"]), t

    def delta(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
        return self.head.run([HEAD_OUTPUT], feeds)[0][0]

    def has_sigma(self) -> bool:
        return any(o.name == HEAD_SIGMA_OUTPUT for o in self.head.get_outputs())

    def sigma(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
        """The head's per-axis sigma (m, m, rad); only for heads that have it."""
        return self.head.run([HEAD_SIGMA_OUTPUT], feeds)[0][0]
