"""Evaluation on a dataset folder: the paper's metrics beside the baselines, as JSON, a
markdown table and an error-CDF plot.

    python -m bevloc_model.evaluate --checkpoint runs/edge/best.pt --data data/tokyo-test \
        --out runs/edge/eval-tokyo
    python -m bevloc_model.evaluate --onnx runs/edge/export/int8-qop --data data/tokyo-test \
        --out runs/edge/eval-tokyo-qop --update-manifest

Rows:

* ``refined``: the model's prediction (MAE and p90 of longitudinal = vehicle x, lateral =
  vehicle y, yaw in degrees; errors in the true vehicle frame, see :mod:`metrics`);
* ``initial``: the unrefined initial pose (the perturbation itself);
* ``image_ablation``: the same model with every pair's images taken from another sample
  (half the list away), map and rig unchanged. If accuracy came from a prior in the map,
  this row would stay as good as ``refined``; it must fall back towards ``initial``;
* ``map_prior``: a map-only baseline without any network, the lane-centring prior: the
  vehicle is assumed on the centre line of its lane (midway between the nearest mapped line
  on its left and on its right at x = 0), heading along those lines, with no longitudinal
  correction, clipped to the perturbation range. The true poses are drawn within +-0.3 m of lane centres, so this is the
  accuracy the map alone gives; the model must beat it.

Longitudinal error is also split by ``has_cue`` (a stop line, crossing, pole or dash end in
range). Torch checkpoints and ONNX folders go through the same metrics code.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from .checkpoint import CheckpointError, load_model
from .data import DatasetError, all_pairs, dataset_for
from .inference import PairView, loader, predict
from .manifest import command_line, write_json
from .metrics import pose_errors, report, summarize
from .onnx_runner import OnnxPair
from .view_tables import ViewSpec, view_spec

# map attribute layout (model/README.md): x/y normalised by 30 m / 15 m; class code index/4.
X_HALF, Y_HALF = 30.0, 15.0
LINE_CLASSES = (0.0, 0.25)  # boundary, divider


def lane_centre_prior(m: np.ndarray, vm: np.ndarray) -> np.ndarray:
    """Map-only estimate of init_from_true for one map tensor [E, V, 8] + vector mask [E, V]."""
    v = m[vm > 0]
    if len(v) == 0:
        return np.zeros(3)
    cls = v[:, 5]
    line = np.isin(np.round(cls * 4) / 4, LINE_CLASSES) & (np.abs(v[:, 4] - 0.5) < 1e-3)
    v = v[line]
    x0, y0, x1, y1 = v[:, 0] * X_HALF, v[:, 1] * Y_HALF, v[:, 2] * X_HALF, v[:, 3] * Y_HALF
    cross = (np.sign(x0) != np.sign(x1)) | (x0 == 0)
    x0, y0, x1, y1 = x0[cross], y0[cross], x1[cross], y1[cross]
    if len(x0) == 0:
        return np.zeros(3)
    dx = x1 - x0
    t = np.where(np.abs(dx) > 1e-9, -x0 / np.where(np.abs(dx) > 1e-9, dx, 1.0), 0.0)
    yc = y0 + t * (y1 - y0)
    ang = np.arctan2(y1 - y0, dx)
    ang = np.where(ang > math.pi / 2, ang - math.pi, np.where(ang < -math.pi / 2, ang + math.pi, ang))
    left, right = yc > 0, yc <= 0
    if not left.any() or not right.any():
        return np.zeros(3)
    il = np.argmin(np.where(left, yc, np.inf))
    ir = np.argmax(np.where(right, yc, -np.inf))
    if yc[il] - yc[ir] > 6.0:  # no lane this wide: no prior
        return np.zeros(3)
    # clipped to the perturbation's range, which the prior may know too
    return np.array([0.0, float(np.clip(0.5 * (yc[il] + yc[ir]), -1.07, 1.07)),
                     float(np.clip(0.5 * (ang[il] + ang[ir]), -math.radians(2.0), math.radians(2.0)))])


def onnx_predict(pair: OnnxPair, view: PairView, spec: ViewSpec, progress: Callable[[int], None]) -> dict[str, np.ndarray]:
    preds, sigmas, targets, cues, mapped = [], [], [], [], []
    with_sigma = pair.has_sigma()
    for j in range(len(view)):
        it = {k: v.numpy() for k, v in view[j].items()}
        feeds, _ = pair.item_feeds(it, spec)
        if with_sigma:
            d, sg = pair.head.run(["delta", "sigma"], feeds)
            preds.append(d[0])
            sigmas.append(sg[0])
        else:
            preds.append(pair.delta(feeds))
        targets.append(it["target"])
        cues.append(np.asarray(it["has_cue"]).reshape(-1))
        mapped.append(bool(np.asarray(it["element_mask"]).sum() > 0))
        progress(j)
    out = {"delta": np.stack(preds), "target": np.stack(targets), "has_cue": np.concatenate(cues),
           "mapped": np.asarray(mapped, bool)}
    if with_sigma:
        out["sigma"] = np.stack(sigmas)
    return out


def sigma_coverage(delta: np.ndarray, sigma: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """Per axis, the fraction of pairs whose |error| is within the network's one sigma (0.683
    when calibrated), and the median sigma (x m, y m, yaw deg). Errors as the network's output
    axes (initial frame; within 2 deg of the true frame's)."""
    err = np.abs(delta - target)
    out: dict[str, float] = {}
    for j, a in enumerate(("lon", "lat", "yaw")):
        out[f"{a}_within_1sigma"] = float((err[:, j] <= sigma[:, j]).mean())
        out[f"{a}_median_sigma"] = float(np.median(sigma[:, j]) * (180 / math.pi if a == "yaw" else 1.0))
    return out


def markdown(res: dict[str, Any]) -> str:
    rows = [("refined (model)", res["refined"]), ("initial (unrefined)", res["initial"])]
    if "image_ablation" in res:
        rows.append(("image ablation (images of another sample)", res["image_ablation"]))
    rows.append(("map-only lane-centring prior", res["map_prior"]))
    if "refined_mapped" in res:
        n = int(res["refined_mapped"]["n"])
        rows += [(f"refined, the {n} pairs with a map element in range", res["refined_mapped"]),
                 (f"initial, the same {n} pairs", res["initial_mapped"])]
    out = ["| | lateral MAE (m) | lateral p90 (m) | longitudinal MAE (m) | longitudinal p90 (m) | yaw MAE (deg) | yaw p90 (deg) |",
           "|---|---|---|---|---|---|---|"]
    for name, s in rows:
        out.append(f"| {name} | {s['lat_mae']:.3f} | {s['lat_p90']:.3f} | {s['lon_mae']:.3f} | {s['lon_p90']:.3f} | "
                   f"{s['yaw_mae']:.3f} | {s['yaw_p90']:.3f} |")
    out.append("")
    out.append("| longitudinal, by cue | pairs | refined MAE (m) | refined p90 (m) | initial MAE (m) |")
    out.append("|---|---|---|---|---|")
    for key, name in (("cue", "longitudinal cue in range"), ("no_cue", "no cue in range")):
        r, i = res[f"refined_{key}"], res[f"initial_{key}"]
        out.append(f"| {name} | {int(r['n'])} | {r['lon_mae']:.3f} | {r['lon_p90']:.3f} | {i['lon_mae']:.3f} |")
    if "sigma" in res:
        out += ["", "| network sigma | pairs | lon within 1 sigma | lat within 1 sigma | yaw within 1 sigma | "
                "median sigma lon (m) | lat (m) | yaw (deg) |", "|---|---|---|---|---|---|---|---|"]
        for key, name in (("sigma", "all"), ("sigma_cue", "longitudinal cue in range"), ("sigma_no_cue", "no cue in range")):
            if key in res:
                s = res[key]
                n = res["pairs"] if key == "sigma" else int(res["refined_" + key[6:]]["n"])
                out.append(f"| {name} | {n} | {s['lon_within_1sigma']:.2f} | {s['lat_within_1sigma']:.2f} | "
                           f"{s['yaw_within_1sigma']:.2f} | {s['lon_median_sigma']:.3f} | {s['lat_median_sigma']:.3f} | "
                           f"{s['yaw_median_sigma']:.3f} |")
    return "\n".join(out) + "\n"


def cdf_plot(errs: dict[str, np.ndarray], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    units = (("longitudinal |error| (m)", 1.0, 0), ("lateral |error| (m)", 1.0, 1), ("yaw |error| (deg)", 180 / math.pi, 2))
    for ax, (label, scale, j) in zip(axes, units):
        for (name, e), style in zip(errs.items(), ("-", ":", "--", "-.")):
            v = np.sort(np.abs(e[:, j]) * scale)
            ax.plot(v, np.arange(1, len(v) + 1) / max(1, len(v)), style, label=name)
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of pairs")
        ax.grid(True, alpha=0.3)
        ax.set_xlim(left=0)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Evaluate a checkpoint or an ONNX export on a dataset")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="torch checkpoint")
    src.add_argument("--onnx", type=Path, help="an export variant folder (f32, int8-qdq, int8-qop)")
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--max-pairs", type=int, default=None, help="evenly spread subset of the pairs")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--no-ablation", action="store_true", help="skip the image ablation (halves the time)")
    ap.add_argument("--bf16", action="store_true", help="torch: bf16 autocast (default f32)")
    ap.add_argument("--update-manifest", action="store_true", help="ONNX: record the metrics in its manifest")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    try:
        if args.checkpoint:
            model, ck = load_model(args.checkpoint)
            cfg = model.cfg
            spec = view_spec(model.cfg)
        else:
            pair = OnnxPair.open(args.onnx)
            from .config import model_config_from_dict

            cfg = model_config_from_dict(pair.manifest["model_config"], str(args.onnx / "manifest.json"))
            spec = view_spec(cfg)
        ds = dataset_for(cfg, args.data)
    except (CheckpointError, DatasetError, OSError, json.JSONDecodeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    pairs = all_pairs(len(ds), ds.k, args.max_pairs)
    shift = max(1, len(pairs) // 2)
    if len({i for i, _ in pairs}) < 2:
        shift = 0
    from tqdm import tqdm

    def run(view: PairView, label: str) -> dict[str, np.ndarray]:
        if args.checkpoint:
            bar = tqdm(total=len(view), desc=label, unit="pair", mininterval=10)
            batches = loader(view, args.batch, args.workers)

            def counted():  # type: ignore[no-untyped-def]
                for b in batches:
                    bar.update(len(b["target"]))
                    yield b
            out = predict(model, counted(), torch.device("cpu"), args.bf16)
            bar.close()
            return out
        bar = tqdm(total=len(view), desc=label, unit="pair", mininterval=10)
        out = onnx_predict(pair, view, spec, lambda j: bar.update(1))
        bar.close()
        return out

    main_out = run(PairView(ds, pairs), "refined")
    res: dict[str, Any] = {"data": str(args.data), "pairs": len(pairs),
                           "source": args.checkpoint or str(args.onnx), "command": command_line()}
    res.update(report(main_out["delta"], main_out["target"], main_out["has_cue"]))
    if "sigma" in main_out:
        res["sigma"] = sigma_coverage(main_out["delta"], main_out["sigma"], main_out["target"])
        cue = main_out["has_cue"].astype(bool)
        for key, sel in (("sigma_cue", cue), ("sigma_no_cue", ~cue)):
            if sel.any():
                res[key] = sigma_coverage(main_out["delta"][sel], main_out["sigma"][sel], main_out["target"][sel])
    errs = {"refined": pose_errors(main_out["delta"], main_out["target"]),
            "initial": pose_errors(np.zeros_like(main_out["target"], dtype=np.float64), main_out["target"])}
    # The pairs whose map tensor holds an element: with none in range the runtime reports the
    # frame unconstrained and passes the initial pose through (15 % of tokyo-test's pairs).
    mapped = main_out["mapped"]
    if mapped.any() and not mapped.all():
        res["refined_mapped"] = summarize(errs["refined"][mapped])
        res["initial_mapped"] = summarize(errs["initial"][mapped])
    if not args.no_ablation and shift:
        abl = run(PairView(ds, pairs, image_shift=shift), "image ablation")
        e = pose_errors(abl["delta"], abl["target"])
        res["image_ablation"] = summarize(e)
        errs["image ablation"] = e
    prior = []
    for i, k in pairs:
        r = ds.read(i, ("map", "vector_mask"))
        prior.append(lane_centre_prior(r["map"][k], r["vector_mask"][k]))
    e = pose_errors(np.stack(prior), main_out["target"])
    res["map_prior"] = summarize(e)
    errs["map-only prior"] = e
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(res, args.out / "metrics.json")
    md = markdown(res)
    (args.out / "metrics.md").write_text(f"Evaluation of `{res['source']}` on `{args.data}` ({len(pairs)} pairs)\n\n"
                                         f"Command: `{res['command']}`\n\n" + md)
    cdf_plot(errs, args.out / "error_cdf.png", f"{Path(res['source']).name} on {args.data.name}")
    print(md)
    if args.onnx and args.update_manifest:
        mpath = args.onnx / "manifest.json"
        man = json.loads(mpath.read_text())
        man.setdefault("metrics", {})[args.data.name] = {
            k: res[k] for k in ("refined", "initial", "image_ablation", "map_prior", "refined_cue", "refined_no_cue",
                                "refined_mapped", "initial_mapped")
            if k in res} | {"pairs": len(pairs), "command": res["command"]}
        write_json(man, mpath)
        print(f"metrics recorded in {mpath}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
