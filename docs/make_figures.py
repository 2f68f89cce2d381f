#!/usr/bin/env python3
"""Writes docs/figures.md, the one place bevloc's figures live, from the JSON the tools wrote.

    python3 docs/make_figures.py            # rewrite docs/figures.md
    python3 docs/make_figures.py --check    # exit 1 if docs/figures.md is not what the records give

Sources, each written by the command it records (which the page prints beside the figure),
with the CPU it ran on:
- docs/figures/eval-tokyo.json (+ .cdf.png): `bevloc-host eval --json`, accuracy through the runtime;
- docs/figures/demo.json: `bevloc-host demo`'s out/demo/summary.json;
- docs/figures/ort-ratio-<variant>.json: `benches/ort_ratio.py --json`;
- docs/figures/scaling.json: `benches/scaling_table.py` (the scaling bench's medians);
- docs/figures/aarch64-insns.json: `board/cross/aarch64-insn-count.sh --json` (guest
  instructions per step of the aarch64 ECU build under qemu, f32 against int8);
- model/artifacts/edge/<variant>/manifest.json: the shipped model's onnxruntime evaluation on
  Tokyo (written by ship.sh), MACs and files;
- benches/step_ir_baseline.json: the instruction gate's baseline;
- docs/figures/measured.json: figures no tool writes as JSON, each row with its command and
  machine.
A record may carry a `note` (added by whoever took it): what else ran on the machine, or
anything else a reader needs to weigh the figure; the page prints it beside the figure.
Plain Python (no numpy), so CI checks the page against the records.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RECORDS = ROOT / "docs" / "figures"
PAGE = ROOT / "docs" / "figures.md"
VARIANTS = ("f32", "int8-qop")


def load(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"make_figures: {path.relative_to(ROOT)}: {e}") from e


def need(record: dict[str, Any], key: str, path: Path) -> Any:
    if key not in record:
        raise SystemExit(f"make_figures: {path.relative_to(ROOT)}: no field '{key}'")
    return record[key]


def f3(v: Any) -> str:
    return f"{v:.3f}" if isinstance(v, (int, float)) else "-"


def source_line(command: str, cpu: str, extra: str = "", note: str | None = None) -> str:
    """The sentence under a section's heading; `note` (a record's optional field) says what
    else was running, or anything else a reader must know to trust the figure."""
    line = f"Command: `{command}`. Machine: {cpu}.{(' ' + extra) if extra else ''}"
    return f"{line} Note: {note}" if note else line


def eval_section() -> list[str]:
    path = RECORDS / "eval-tokyo.json"
    r = load(path)
    out = ["## Localization through the runtime (Tokyo, never trained on)", ""]
    out.append(source_line(need(r, "command", path), need(r, "cpu", path),
                           f"{r['frames']} simulated frames at native 1600x900, seed {r['seed']}, "
                           "the runtime's own preprocessing, every shipped bundle on the same frames.", r.get("note")))
    out += ["", "| | lateral MAE (m) | lateral p90 (m) | longitudinal MAE (m) | longitudinal p90 (m) "
            "| yaw MAE (deg) | yaw p90 (deg) | one-sigma coverage lon / lat / yaw |", "|---|---|---|---|---|---|---|---|"]

    def row(name: str, m: dict[str, float], p: dict[str, float], cov: dict[str, Any] | None) -> str:
        c = f"{cov['longitudinal']:.2f} / {cov['lateral']:.2f} / {cov['yaw']:.2f}" if cov else ""
        return (f"| {name} | {f3(m['lateral_m'])} | {f3(p['lateral_m'])} | {f3(m['longitudinal_m'])} "
                f"| {f3(p['longitudinal_m'])} | {f3(m['yaw_deg'])} | {f3(p['yaw_deg'])} | {c} |")

    out.append(row("initial (unrefined)", r["initial_mae"], r["initial_p90"], None))
    for m in need(r, "models", path):
        out.append(row(m["variant"], m["mae"], m["p90"], m.get("sigma_coverage")))
    con = [m for m in r["models"] if m.get("constrained")]
    if con:
        # Records since the constrained rows: the frames a map element was in range of.
        c0 = con[0]["constrained"]
        out += ["", f"The {c0['frames']} of {r['frames']} frames the map constrained (the others had no map element "
                "in range: the runtime reports them unconstrained and passes the initial pose through, "
                "so the rows above carry their initial error):", "",
                "| | lateral MAE (m) | lateral p90 (m) | longitudinal MAE (m) | longitudinal p90 (m) "
                "| yaw MAE (deg) | yaw p90 (deg) | |", "|---|---|---|---|---|---|---|---|",
                row("initial (unrefined)", c0["initial_mae"], c0["initial_p90"], None)]
        for m in con:
            out.append(row(m["variant"], m["constrained"]["mae"], m["constrained"]["p90"], None))
    out += ["", "One-sigma coverage: the fraction of frames whose error is within the network's sigma "
            "on that axis (0.683 when calibrated). The step latencies `eval` prints are unpinned and "
            "interleaved with rendering; the bench below is the one to quote."]
    png = path.with_suffix(".cdf.png")
    if png.exists():
        out += ["", f"![Error CDFs per axis, initial and each bundle]({png.relative_to(PAGE.parent)})"]
    return out


def model_section() -> list[str]:
    out = ["## The shipped model (onnxruntime, the Tokyo test pairs)", ""]
    rows = []
    command, macs, size = "", None, 0
    for v in VARIANTS:
        path = ROOT / "model" / "artifacts" / "edge" / v / "manifest.json"
        m = load(path)
        t = need(need(m, "metrics", path), "tokyo-test", path)
        command = t.get("command", command)
        macs = m.get("macs", {}).get("frame_total", macs)
        size += sum(f.stat().st_size for f in path.parent.iterdir() if f.is_file())
        for key, name in (("initial", "initial"), ("refined", "refined"), ("refined_cue", "refined, a longitudinal cue in view"),
                          ("refined_no_cue", "refined, no cue in view"),
                          ("refined_mapped", "refined, a map element in range"), ("initial_mapped", "initial, a map element in range"),
                          ("image_ablation", "image ablation (images of another sample)"),
                          ("map_prior", "map-only prior")):
            if key not in t or (v != VARIANTS[0] and key in ("initial",)):
                continue
            s = t[key]
            rows.append(f"| {v} | {name} | {int(s['n'])} | {f3(s['lat_mae'])} | {f3(s['lat_p90'])} | {f3(s['lon_mae'])} "
                        f"| {f3(s['lon_p90'])} | {f3(s['yaw_mae'])} | {f3(s['yaw_p90'])} |")
    out.append(f"Command (per variant, by `model/scripts/ship.sh`): `{command}`. Deterministic: the same "
               "pairs and model give the same figures on any machine.")
    out += ["", "| bundle | | pairs | lateral MAE (m) | lateral p90 (m) | longitudinal MAE (m) "
            "| longitudinal p90 (m) | yaw MAE (deg) | yaw p90 (deg) |", "|---|---|---|---|---|---|---|---|---|", *rows]
    if macs is not None:
        out += ["", f"Compute: {macs / 1e9:.3f} GMAC per frame (manifest `macs`). Both bundles' files: "
                f"{size / 1e6:.2f} MB (the sum of the files in `model/artifacts/edge/*/`)."]
    return out


def demo_section() -> list[str]:
    path = RECORDS / "demo.json"
    r = load(path)
    mae = need(r, "mae", path)
    out = ["## The demo", "", source_line(need(r, "command", path), need(r, "cpu", path),
                                         f"{r['frames']} frames ({r['constrained_frames']} with map elements in range), "
                                         f"seed {r['seed']}, {r['threads']} threads, unpinned.", r.get("note")), ""]
    out += ["| | longitudinal MAE (m) | lateral MAE (m) | yaw MAE (deg) |", "|---|---|---|---|"]
    for key in ("initial", "refined"):
        m = mae[key]
        out.append(f"| {key} | {f3(m['longitudinal_m'])} | {f3(m['lateral_m'])} | {f3(m['yaw_deg'])} |")
    lat = r["latency_ms"]
    out += ["", f"Step latency p50 {lat['p50']:.1f} ms, p99 {lat['p99']:.1f} ms; peak RSS "
            f"{r['peak_rss_mib']:.1f} MiB (whole process, renderer included); first frame printed "
            f"{r['first_frame_s']:.1f} s and summary {r['total_s']:.1f} s after the process started "
            "(the build before it is not counted)."]
    return out


def ratio_section() -> list[str]:
    out = ["## The step against onnxruntime (the same graphs, two pinned cores)", ""]
    rows = []
    for v in VARIANTS:
        path = RECORDS / f"ort-ratio-{v}.json"
        if not path.exists():
            continue
        r = load(path)
        ms = need(r, "bevloc_step_ms", path)
        rows.append(f"| {v} | {ms['2']:.1f} | {ms['1']:.1f} | {r['onnxruntime_2t_ms']:.1f} | **{r['ratio_2t']:.2f}x** "
                    f"| {r['cpu']}{('; ' + r['note']) if r.get('note') else ''} | `taskset -c 0,1 {r['command']}` ({r['date']}) |")
    out.append("bevloc's whole step (decode, crop and resize six 1600x900 frames, the map, the graphs, the pose; "
               "criterion medians) against onnxruntime's model alone on the prepared 320x128 inputs (median "
               "of its runs), in one run; a ratio above 1 means bevloc is faster. Ratios taken in one run are "
               "the figures to compare across machines.")
    if rows:
        out += ["", "| bundle | bevloc 2 threads (ms) | bevloc 1 thread (ms) | onnxruntime 2 threads (ms) | ratio "
                "| machine | command |", "|---|---|---|---|---|---|---|", *rows]
    else:
        out += ["", "No record yet: `taskset -c 0,1 python3 benches/ort_ratio.py --variant f32 "
                "--json docs/figures/ort-ratio-f32.json` (and `--variant int8-qop --no-cargo`) writes one."]
    gate = load(ROOT / "benches" / "step_ir_baseline.json")
    for name, ir in gate["ir"].items():
        out += ["", f"Instruction gate (`bash benches/ir_gate.sh`, CI): `{name}` = {ir:,} instructions under "
                f"callgrind (valgrind's AVX2/FMA kernels whatever the host), tolerance {gate['tolerance_pct']}%."]
    return out


def scaling_section() -> list[str]:
    out = ["## Sizing an ECU: the step against the work (two pinned cores)", ""]
    path = RECORDS / "scaling.json"
    if not path.exists():
        return out + ["No record yet: `taskset -c 0,1 cargo bench -p bevloc-benches --bench scaling` then "
                      "`python3 benches/scaling_table.py` writes one."]
    r = load(path)
    out.append(source_line(f"{r['pinned']} {r['command']}; python3 benches/scaling_table.py", r["cpu"],
                           f"Bundle {r['bundle']}, {r['date']}; criterion medians of the whole step (decode, "
                           "resize, map, graphs, pose). 0 elements in range is the unconstrained pass-through "
                           "(no inference); absent cameras are the back ones, skipped (the set is degraded); "
                           "elements beyond the bench pose's own are poles at fixed spots.", r.get("note")))
    out += ["", "| map elements in range | cameras present | 1 thread (ms) | 2 threads (ms) |", "|---|---|---|---|"]
    for row in need(r, "rows", path):
        out.append(f"| {row['elements']} | {row['cameras']} | {row['ms_1t']:.1f} | {row['ms_2t']:.1f} |")
    return out


def aarch64_section() -> list[str]:
    out = ["## int8 against f32 on the ECU's instruction set (aarch64 under qemu)", ""]
    path = RECORDS / "aarch64-insns.json"
    if not path.exists():
        return out + ["No record yet: `bash board/cross/aarch64-insn-count.sh --json docs/figures/aarch64-insns.json` "
                      "writes one."]
    r = load(path)
    out.append(source_line(r["command"], r["host"], f"Guest: {r['guest']}; {r['steps']} steps after the first, "
                           "every frame localized (`status` ok). An instruction count is not a time: a NEON "
                           "multiply-accumulate counts as one instruction like a move, and memory traffic is "
                           "not counted; between two bundles on the same core it says which does more work.",
                           r.get("note")))
    out += ["", "| variant | guest instructions per step | against f32 | start, model load and check |", "|---|---|---|---|"]
    variants = need(r, "variants", path)
    f32 = need(variants, "f32", path)["insns_per_step"]
    for name, v in variants.items():
        out.append(f"| {name} | {v['insns_per_step'] / 1e6:,.1f} M | {v['insns_per_step'] / f32:.2f}x | "
                   f"{v['insns_start'] / 1e6:,.1f} M |")
    return out


def measured_section() -> list[str]:
    path = RECORDS / "measured.json"
    r = load(path)
    out = ["## Other measurements", "", "| what | figure | command | machine |", "|---|---|---|---|"]
    for row in need(r, "rows", path):
        for k in ("what", "figure", "command", "machine"):
            need(row, k, path)
        out.append(f"| {row['what']} | {row['figure']} | `{row['command']}` | {row['machine']} |")
    return out


def page() -> str:
    parts = ["# Figures", "",
             "Generated by `python3 docs/make_figures.py` from the JSON records in `docs/figures/`, the "
             "shipped manifests and the gate's baseline; CI checks that this page matches them. Each "
             "figure names its command and the machine it was taken on. To refresh one, rerun its "
             "command with `--json` into `docs/figures/` (the demo: copy `out/demo/summary.json` to "
             "`docs/figures/demo.json`) and rerun the script.", ""]
    for section in (eval_section, model_section, demo_section, ratio_section, scaling_section,
                    aarch64_section, measured_section):
        parts += section() + [""]
    return "\n".join(parts).rstrip() + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with docs/figures.md instead of writing it")
    a = ap.parse_args()
    text = page()
    if a.check:
        if not PAGE.exists() or PAGE.read_text() != text:
            print("docs/figures.md is not what the records give: run python3 docs/make_figures.py", file=sys.stderr)
            return 1
        print("docs/figures.md matches its records")
        return 0
    PAGE.write_text(text)
    print(f"wrote {PAGE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
