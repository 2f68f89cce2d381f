"""What the map tensor holds per pair, by element class: the towns' maps against Tokyo's
(model/doc/experiments.md, "The towns' maps against Tokyo's").

    python model/scripts/map_class_counts.py data/tokyo-test data/towns-val --pairs 300

An element counts as the class most of its written vectors carry (attribute 5 is class / 4,
docs/formats/map-tensor.md); a pair with no written element is the runtime's unconstrained
frame.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from bevloc_model.data import BevlocDataset

CLASSES = ("boundary", "divider", "stop line", "crossing", "pole")
CLASS_ATTR = 5


def class_counts(m: np.ndarray, element_mask: np.ndarray, vector_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One pair's map tensor ``m`` [E, V, A] with its masks [E] and [E, V] -> (elements per
    class, written vectors per class), each [len(CLASSES)]."""
    elements = np.zeros(len(CLASSES))
    vectors = np.zeros(len(CLASSES))
    cls = np.rint(m[:, :, CLASS_ATTR] * (len(CLASSES) - 1)).astype(int)
    for e in np.flatnonzero(element_mask > 0.5):
        written = cls[e][vector_mask[e] > 0.5]
        if len(written) == 0:
            continue
        c = int(np.bincount(written, minlength=len(CLASSES)).argmax())
        elements[c] += 1
        vectors[c] += len(written)
    return elements, vectors


def dataset_counts(root: str, pairs: int) -> tuple[np.ndarray, np.ndarray]:
    """[pairs, classes] element and vector counts of ``pairs`` samples spread evenly over the
    set (the first stored deviation of each)."""
    ds = BevlocDataset(root)
    picks = np.linspace(0, len(ds) - 1, min(pairs, len(ds))).astype(int)
    rows = []
    for i in picks:
        it = ds[(int(i), 0)]
        rows.append(class_counts(np.asarray(it["map"]), np.asarray(it["element_mask"]), np.asarray(it["vector_mask"])))
    return np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="map elements and vectors per pair, by class")
    ap.add_argument("datasets", nargs="+")
    ap.add_argument("--pairs", type=int, default=300)
    args = ap.parse_args(argv)
    print("| dataset | " + " | ".join(CLASSES) + " | pairs with no element |")
    print("|---|" + "---|" * (len(CLASSES) + 1))
    for root in args.datasets:
        el, vec = dataset_counts(root, args.pairs)
        empty = (el.sum(1) == 0).mean()
        mapped = el[el.sum(1) > 0]
        print(f"| {root}, elements | " + " | ".join(f"{v:.2f}" for v in el.mean(0)) + f" | {empty:.0%} |")
        print(f"| {root}, elements per mapped pair | " + " | ".join(f"{v:.2f}" for v in mapped.mean(0)) + " | |")
        print(f"| {root}, vectors | " + " | ".join(f"{v:.1f}" for v in vec.mean(0)) + " | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
