"""How many map vectors each pair of a dataset writes into the map tensor: the figure the
matching head's ``splat_vectors`` capacity is sized by (docs/formats/map-tensor.md).

    python model/scripts/map_vector_counts.py data/tokyo-test data/towns-val --pairs 400
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from bevloc_model.data import BevlocDataset


def written_vectors(root: str, pairs: int) -> np.ndarray:
    """``(vector_mask * element_mask).sum()`` of ``pairs`` samples spread evenly over the set
    (the first stored deviation of each)."""
    ds = BevlocDataset(root)
    picks = np.linspace(0, len(ds) - 1, min(pairs, len(ds))).astype(int)
    out = []
    for i in picks:
        it = ds[(int(i), 0)]
        out.append(float((it["vector_mask"] * it["element_mask"][:, None]).sum()))
    return np.asarray(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="map vectors written per pair")
    ap.add_argument("datasets", nargs="+")
    ap.add_argument("--pairs", type=int, default=400)
    args = ap.parse_args(argv)
    for root in args.datasets:
        c = written_vectors(root, args.pairs)
        # An empty map tensor: the runtime passes such a frame through as unconstrained.
        print(f"{root}: {len(c)} pairs, median {np.median(c):.0f}, p99 {np.percentile(c, 99):.0f}, max {c.max():.0f}, "
              f"no vector written {(c == 0).mean():.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
