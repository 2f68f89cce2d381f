#!/usr/bin/env python3
"""The soak: `bevloc run` (the ECU binary) on a long replay, checked as it runs.

  python3 benches/soak.py --sets 10000          # the README's figures (about 20 min)
  python3 benches/soak.py --sets 1000           # CI's version

It records a short simulated route once (`bevloc-host record`, the dev profile's route), writes
a replay index of `--sets` sets that cycle through the recorded frames with advancing stamps
(the index names frame files; the frames are not copied), and runs `bevloc run` on it pinned
to two cores (`taskset -c 0,1`) with its records on a pipe. Every 100 records it samples the
process's resident memory (`VmRSS` in /proc). It then checks, and exits 1 if any fails:

- no record is lost: one record per set, set numbers 0..N-1 in order, every one localized;
- the allocation bound: `bevloc.allocations` (the loop's allocations per set, counted by the
  binary's allocator) is the same for every set after the first `--warmup` sets;
- memory is flat: no RSS sample after set `--flat-after` exceeds the sample at that set by
  more than `--rss-slack-mib`.

and reports the step's p50, p99 and p99/p50 (`bevloc.latency.total_ms`, nearest rank) and the
figures as one JSON object (`--json`, default out/soak/summary.json).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RIG = ROOT / "calib/rigs/nuscenes_like.json"
MAP = ROOT / "runtime/map/maps/tokyo_tier4/lanelet2_map.osm"
MODEL = ROOT / "model/artifacts/edge/f32"
# The recorded route's length: enough distinct frames that the step sees a changing scene.
RECORDED_SETS = 24
RATE_HZ = 12.0


def quantile(v: list[float], q: float) -> float:
    """Nearest rank, as the runtime's own reports and benches/run_latency.py."""
    s = sorted(v)
    return s[max(1, math.ceil(q * len(s))) - 1]


def cpu_name() -> str:
    """The CPU model and its widest x86 vector extension (the figures depend on both)."""
    info = Path("/proc/cpuinfo").read_text()
    model = next((l.split(":", 1)[1].strip() for l in info.splitlines() if l.startswith("model name")), os.uname().machine)
    flags = next((l.split(":", 1)[1].split() for l in info.splitlines() if l.startswith("flags")), [])
    isa = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else ""
    return f"{model} ({os.cpu_count()} cores{', ' + isa if isa else ''})"


def rss_kib(pid: int) -> int:
    """Resident memory of `pid`, KiB (VmRSS)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError(f"/proc/{pid}/status has no VmRSS")


def record_route(host: Path, work: Path) -> Path:
    """The dev profile's simulated route, recorded once (reused while its profile is unchanged)."""
    rec = work / f"route_{RECORDED_SETS}"
    if (rec / "replay.json").exists():
        return rec
    profile = work / "record.toml"
    profile.write_text(
        f'map = "{MAP}"\nrig = "{RIG}"\nmodel = "{MODEL}"\nthreads = 2\n'
        f'[source]\nkind = "sim"\nframes = {RECORDED_SETS}\nseed = 0\nrate_hz = {RATE_HZ}\n'
        '[initial_pose]\nkind = "source"\n'
    )
    tmp = work / "route_partial"
    shutil.rmtree(tmp, ignore_errors=True)
    subprocess.run([str(host), "record", "--config", str(profile), "--out", str(tmp)], check=True,
                   stdout=subprocess.DEVNULL)
    tmp.rename(rec)
    return rec


def write_long_index(rec: Path, sets: int) -> Path:
    """`soak.json` beside the recording: `sets` sets cycling through its frames, each
    camera's stamps advancing by the recorded rate (the replay checks they advance)."""
    index = json.loads((rec / "replay.json").read_text())
    base = index["sets"]
    period_ns = round(1e9 / RATE_HZ)
    t0 = base[0]["stamp_ns"]
    out = []
    for i in range(sets):
        s = base[i % len(base)]
        shift = t0 + i * period_ns - s["stamp_ns"]
        out.append({
            "stamp_ns": s["stamp_ns"] + shift,
            "initial": s["initial"],
            "truth": s["truth"],
            "frames": [{"file": f["file"], "stamp_ns": f["stamp_ns"] + shift} for f in s["frames"]],
        })
    index["sets"] = out
    long_dir = rec.parent / f"soak_{sets}"
    long_dir.mkdir(exist_ok=True)
    for f in {f["file"] for s in base for f in s["frames"]}:
        link = long_dir / f
        if not link.exists():
            link.symlink_to(rec / f)
    (long_dir / "replay.json").write_text(json.dumps(index))
    return long_dir


def run_soak(bevloc: Path, replay: Path, work: Path, sets: int, sample_every: int,
             memory: list[str]) -> tuple[list[dict[str, Any]], list[tuple[int, int]], float, int]:
    """Runs the ECU binary; returns its records, (set, RSS KiB) samples, the wall time and its
    peak RSS in KiB (the kernel's high-water mark over the whole run, start-up included)."""
    profile = work / "soak.toml"
    profile.write_text(
        f'map = "{MAP}"\nrig = "{RIG}"\nmodel = "{MODEL}"\nthreads = 2\ncpus = [0, 1]\n'
        f'[source]\nkind = "replay"\ndir = "{replay}"\n'
        '[initial_pose]\nkind = "source"\n[output]\nsink = { kind = "stdout" }\n'
        + ("[memory]\n" + "".join(f"{kv}\n" for kv in memory) if memory else "")
    )
    cmd = ["taskset", "-c", "0,1", str(bevloc), "run", "--config", str(profile)]
    started = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=open(work / "soak.log", "w"), text=True)
    records: list[dict[str, Any]] = []
    samples: list[tuple[int, int]] = []
    assert proc.stdout is not None
    for line in proc.stdout:
        records.append(json.loads(line))
        if len(records) % sample_every == 0:
            samples.append((len(records), rss_kib(proc.pid)))
            if len(records) % (10 * sample_every) == 0:
                print(f"  {len(records)}/{sets} sets, RSS {samples[-1][1] / 1024:.1f} MiB", flush=True)
    # wait4, not wait: its rusage carries the peak RSS (taskset execs the binary in place).
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = rc = os.waitstatus_to_exitcode(status)
    if rc != 0:
        raise SystemExit(f"bevloc run exited {rc}; see {work / 'soak.log'}")
    return records, samples, time.monotonic() - started, usage.ru_maxrss


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", type=int, default=10_000)
    ap.add_argument("--profile", default="release", help="cargo profile the binaries were built with")
    ap.add_argument("--work", type=Path, default=ROOT / "out/soak")
    ap.add_argument("--json", type=Path, default=None, help="summary file (default WORK/summary.json)")
    ap.add_argument("--warmup", type=int, default=10, help="sets before the allocation count must hold")
    ap.add_argument("--flat-after", type=int, default=200, help="set whose RSS later samples are held to")
    ap.add_argument("--rss-slack-mib", type=float, default=1.0)
    ap.add_argument("--sample-every", type=int, default=100)
    ap.add_argument("--memory", action="append", default=[], metavar="KEY=VALUE",
                    help='a key of the run profile\'s [memory] table, e.g. --memory \'heap = "system"\' '
                         "--memory 'kept_pack_mib = 64' (board/README, profile keys); repeatable")
    ap.add_argument("--bevloc", type=Path, default=None,
                    help="the bevloc binary to soak (default target/PROFILE/bevloc): an A/B against another build")
    args = ap.parse_args()
    target = ROOT / "target" / args.profile
    bevloc, host = args.bevloc or target / "bevloc", target / "bevloc-host"
    for b in (bevloc, host):
        if not b.exists():
            raise SystemExit(f"{b} is missing: cargo build --{args.profile} -p bevloc-board -p bevloc-tools")
    if args.sets <= max(args.warmup, args.flat_after):
        raise SystemExit(f"--sets {args.sets} must exceed --warmup and --flat-after")
    args.work.mkdir(parents=True, exist_ok=True)
    rec = record_route(host, args.work)
    replay = write_long_index(rec, args.sets)
    print(f"soak: {args.sets} sets over {RECORDED_SETS} recorded ones, {bevloc}")
    records, samples, wall_s, peak_kib = run_soak(bevloc, replay, args.work, args.sets, args.sample_every, args.memory)

    failures: list[str] = []
    numbers = [r["bevloc"]["set"] for r in records]
    if numbers != list(range(args.sets)):
        failures.append(f"set numbers are not 0..{args.sets - 1} in order ({len(records)} records)")
    not_localized = [r["bevloc"]["set"] for r in records if r["bevloc"]["status"] not in ("ok", "degraded")]
    if not_localized:
        failures.append(f"{len(not_localized)} sets not localized, first {not_localized[:5]}")
    allocs = [r["bevloc"].get("allocations") for r in records]
    steady = allocs[args.warmup:]
    if any(a is None for a in steady):
        failures.append("records without bevloc.allocations (is the counting allocator installed?)")
        steady = [a for a in steady if a is not None]
    if steady and min(steady) != max(steady):
        failures.append(f"allocations per set vary after warm-up: {min(steady)}..{max(steady)}")
    base = next((kib for n, kib in samples if n >= args.flat_after), None)
    later = [kib for n, kib in samples if n > args.flat_after]
    growth_mib = (max(later) - base) / 1024 if base is not None and later else float("nan")
    if not growth_mib <= args.rss_slack_mib:
        failures.append(f"RSS grew {growth_mib:.2f} MiB after set {args.flat_after} (slack {args.rss_slack_mib} MiB)")
    total = [r["bevloc"]["latency"]["total_ms"] for r in records[args.warmup:] if "latency" in r["bevloc"]]
    p50, p99 = quantile(total, 0.5), quantile(total, 0.99)
    summary = {
        "bevloc": str(bevloc),
        "sets": args.sets,
        "records": len(records),
        "wall_s": round(wall_s, 1),
        "allocations_per_set": {"min": min(steady), "max": max(steady)} if steady else None,
        "rss_mib": {
            "first_sample": round(samples[0][1] / 1024, 1),
            f"at_set_{args.flat_after}": round(base / 1024, 1) if base else None,
            "max": round(max(k for _, k in samples) / 1024, 1),
            "growth_after_flat_mib": round(growth_mib, 2),
            "peak": round(peak_kib / 1024, 1),
        },
        "step_ms": {"p50": p50, "p99": p99, "p99_over_p50": round(p99 / p50, 3)},
        "cpu": cpu_name(),
        "command": f"python3 benches/soak.py --sets {args.sets}" + "".join(f" --memory '{kv}'" for kv in args.memory)
        + (f" --bevloc {args.bevloc}" if args.bevloc else ""),
        "date": time.strftime("%Y-%m-%d"),
        "failures": failures,
    }
    out = args.json or args.work / "summary.json"
    out.write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    for f in failures:
        print(f"FAIL: {f}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
