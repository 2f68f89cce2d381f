"""Sparse maps for training: an encoder that leaves out part of a sample's map elements.

Why: on Tokyo the error is where the map is sparse. Of the 846 mapped test pairs, the 71 with
fewer than 8 boundaries and dividers in the tensor have 0.23-0.38 m lateral MAE against
0.056-0.079 m for the rest, and carry 29 % of all lateral error (model/doc/experiments.md,
"Where Tokyo's error is"). Where a town's map is sparse, so is what its cameras see (towns-val's
pairs with 1-3 lines: 0.071 m); Tokyo's emptiest pairs see asphalt edges their map does not
hold, a pairing the towns never show.

`ElementDropout` wraps the map encoder (`shard_reader.Encoder`): with probability
``probability`` a pair keeps only a random share (uniform in ``keep``) of its margin map's
elements, at least one; the images are untouched, so the network learns to match a few mapped
elements among more painted ones (which real maps also do: paint the map does not hold). The
draw is a function of the pair (its target, which the reader derives from the sample and the
deviation key) and ``seed``, so a pair is sparsified the same way on every pass and in every
worker.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from .map_encode import EncodedMap, reframe_and_encode


@dataclass(frozen=True)
class ElementDropout:
    """An `Encoder`: `reframe_and_encode` of a random subset of the elements (module docstring)."""

    probability: float
    keep: tuple[float, float] = (0.1, 0.6)
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"map dropout probability {self.probability} outside [0, 1]")
        lo, hi = self.keep
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(f"map dropout keep share {self.keep} is not 0 <= low <= high <= 1")

    def _rng(self, target: tuple[float, float, float]) -> np.random.Generator:
        digest = hashlib.blake2b(np.asarray(target, np.float64).tobytes(), digest_size=8).digest()
        return np.random.default_rng([self.seed, int.from_bytes(digest, "little")])

    def subset(self, n: int, target: tuple[float, float, float]) -> np.ndarray | None:
        """Indices of the ``n`` elements kept for this pair (ascending, so the encoder's order
        and tie-breaks are the full map's), or None when the pair keeps them all."""
        g = self._rng(target)
        if n <= 1 or g.random() >= self.probability:
            return None
        share = g.uniform(*self.keep)
        k = max(1, int(round(share * n)))
        return np.sort(g.choice(n, size=k, replace=False))

    def __call__(self, elements: np.ndarray, runs: np.ndarray, points: np.ndarray,
                 target: tuple[float, float, float]) -> EncodedMap:
        keep = self.subset(len(elements), target)
        if keep is not None:
            # An element row names its own runs (first_run, run_count): a subset of rows is a
            # valid local map over the same runs and points.
            elements = elements[keep]
        return reframe_and_encode(elements, runs, points, target)
