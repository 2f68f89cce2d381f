"""The uniform average of two matching checkpoints' weights (a "model soup"), for a fresh sigma
fit by `python -m bevloc_model.calibrate` (model/doc/experiments.md, "Sparse maps in training").

    python model/scripts/soup.py A.pt B.pt OUT.pt

Both must have the same model config (the same architecture and head settings); integer
buffers (batch-norm step counters) are B's. OUT carries B's provenance and training state
without its optimizer, so `--resume OUT` continues with a fresh optimizer.
"""

from __future__ import annotations

import sys

from bevloc_model.checkpoint import load_checkpoint, save_atomic


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    a_path, b_path, out = argv
    a, b = load_checkpoint(a_path), load_checkpoint(b_path)
    if a["model_config"] != b["model_config"]:
        print(f"error: {a_path} and {b_path} have different model configs", file=sys.stderr)
        return 2
    weights = {}
    for name, w_b in b["model"].items():
        w_a = a["model"][name]
        weights[name] = ((w_a.float() + w_b.float()) / 2).to(w_b.dtype) if w_b.is_floating_point() else w_b
    kept = {k: v for k, v in b.items() if k not in ("format", "version", "model", "optimizer")}
    save_atomic({**kept, "model": weights}, out)
    print(f"wrote {out}: the mean of {a_path} and {b_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
