#!/usr/bin/env bash
# The matching model's whole chain, one command (model/doc/experiments.md, "Heads"): data, import of the
# shipped front end, BEV caches, train or resume the head within a time budget, export with the
# parity gate, int8, evaluation on Tokyo, and shipping through the gate (ship.sh refuses an
# artifact worse than the shipped one on today's Tokyo pairs).
#
#   bash model/scripts/chain.sh --budget-min 60 [--resume model/checkpoints/matching.pt]
#        [--data data] [--train-count 16000] [--train-seed 100] [--view linear|ipm] [--end-to-end]
#        [--town-cues towns|autoware] [--no-ship] [-- TRAIN_HEAD_ARGS...]
#
# --end-to-end: the trunk trains too, through the IPM view, from the images (train_head
# --end-to-end; no BEV caches are built, each step runs the trunk on its six images).
#
# --view: the view module of a fresh head (default: the resumed checkpoint's, else ipm):
# ipm caches the IPM BEV of the frozen trunk (bevloc_model.ipm_cache) instead of the View
# Relation's (bevloc_model.bev_cache).
#
# --town-cues: how the training towns map their cues (bevloc-host dataset --town-cues; sim/README.md,
# "Towns"); autoware sets are their own folders (towns-train-sS-autoware), validation stays towns-val.
#
# --train-seed picks the training towns' places (a new seed is new data for a resumed run);
# a comma list (--train-seed 101,102, end to end) trains on all those sets as one, so a
# resumed run adds new towns to the ones it saw instead of replacing them;
# arguments after `--` go to bevloc_model.train_head (e.g. --new-cycle --lr 1e-3
# --total-samples 40000 for a second cosine cycle). Python: $PY, else .venv/bin/python, else
# python3.
#
# Deterministic and resumable: datasets and caches keep every finished shard or block, the
# trainer continues from --resume. On a CUDA machine the same command runs; torch picks the
# device in train_head (bf16 where the GPU has it). Needs the model venv (torch) and cargo.
set -euo pipefail
cd "$(dirname "$0")/../.."
budget=60; resume=""; data=data; count=16000; seed=100; ship=1; view=""; e2e=0; cues=towns; extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --budget-min) budget="$2"; shift 2;;
    --resume) resume="$2"; shift 2;;
    --data) data="$2"; shift 2;;
    --train-count) count="$2"; shift 2;;
    --train-seed) seed="$2"; shift 2;;
    --no-ship) ship=0; shift;;
    --view) view="$2"; shift 2;;
    --end-to-end) e2e=1; shift;;
    --town-cues) cues="$2"; shift 2;;
    --) shift; extra=("$@"); break;;
    *) echo "chain.sh: unknown argument $1" >&2; exit 2;;
  esac
done
py="${PY:-python3}"
[ -z "${PY:-}" ] && [ -x .venv/bin/python ] && py=.venv/bin/python

cargo build --release -p bevloc-tools
B=target/release/bevloc-host
# jemalloc under torch, where the machine has it (apt-get install libjemalloc2): glibc's malloc
# maps each large tensor afresh and returns it when freed, so a training step spent half its
# time in the kernel faulting pages in (312,716 minor faults/s, 50 % system time); jemalloc with
# decay off keeps what it freed: 513 faults/s and 2.5x the samples per second (model/README.md,
# "Train"). BEVLOC_NO_JEMALLOC=1 keeps glibc's.
jemalloc=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2
[ "$(uname -m)" = aarch64 ] && jemalloc=/usr/lib/aarch64-linux-gnu/libjemalloc.so.2
if [ -z "${BEVLOC_NO_JEMALLOC:-}" ] && [ -z "${LD_PRELOAD:-}" ] && [ -f "$jemalloc" ]; then
  export LD_PRELOAD="$jemalloc" MALLOC_CONF="${MALLOC_CONF:-dirty_decay_ms:-1,muzzy_decay_ms:-1}"
  echo "chain: torch runs on jemalloc ($jemalloc)"
elif [ -z "${BEVLOC_NO_JEMALLOC:-}" ] && [ -z "${LD_PRELOAD:-}" ]; then
  echo "chain: no $jemalloc: training runs on glibc's malloc, about 2.5x slower on CPU (apt-get install libjemalloc2)" >&2
fi
T=runtime/map/maps/tokyo_tier4/lanelet2_map.osm
[ -f "$data/towns-val/index.json" ] || $B dataset --towns val --places 100 --count 2000 --seed 200 --perturbations 1 --out "$data/towns-val" --threads 2
[ -f "$data/tokyo-test/index.json" ] || $B dataset --map $T --split all --count 1000 --seed 300 --perturbations 1 --out "$data/tokyo-test" --threads 2
# Seed 100 keeps the folder name the earlier runs' provenance records; others get their own.
trains=()
for s in ${seed//,/ }; do
  t="$data/towns-train"
  [ "$s" != 100 ] && t="$data/towns-train-s$s"
  [ "$cues" != towns ] && t="$data/towns-train-s$s-$cues"
  [ -f "$t/index.json" ] || $B dataset --towns train --town-cues "$cues" --places 2000 --count "$count" --seed "$s" --out "$t" --threads 2
  trains+=("$t")
done
train="${trains[0]}"
if [ "${#trains[@]}" -gt 1 ] && [ "$e2e" != 1 ]; then
  echo "chain.sh: several --train-seed sets train end to end only (--end-to-end)" >&2; exit 2
fi

$py -m bevloc_model.import_onnx --bundle model/artifacts/edge/f32 --out runs/imported.pt
if [ -z "$view" ]; then
  view=ipm
  [ -n "$resume" ] && view=$($py -c "import sys, torch; print(torch.load(sys.argv[1], weights_only=False)['model_config'].get('view', 'linear'))" "$resume")
fi
if [ "$view" = ipm ]; then
  cache_mod=bevloc_model.ipm_cache; ext=ipm
else
  cache_mod=bevloc_model.bev_cache; ext=bev
fi
init=(--init runs/imported.pt --view "$view")
[ -n "$resume" ] && init=(--resume "$resume")
# The IPM caches come from the trunk that trains on them: the resumed checkpoint's (its trunk
# may have trained end to end since the shipped bundle), else the shipped one's import.
# train_head refuses a cache another trunk made; a cache from another source is rebuilt.
cache_init="${resume:-runs/imported.pt}"
common=(--train "${trains[@]}" --val "$data/towns-val" --out runs/matching --budget-min "$budget")
# The committed log is the checkpoint's whole history: a resumed run into a fresh folder
# starts its log from the checkpoint's, so the replaced log keeps the earlier runs' lines.
if [ -n "$resume" ] && [ -f "${resume%.pt}.log.jsonl" ] && [ ! -s runs/matching/log.jsonl ]; then
  mkdir -p runs/matching && cp "${resume%.pt}.log.jsonl" runs/matching/log.jsonl
fi
if [ "$e2e" = 1 ]; then
  [ "$view" = ipm ] || { echo "chain.sh: --end-to-end trains the IPM view (this run's view is $view)" >&2; exit 2; }
  $py -m bevloc_model.train_head "${init[@]}" --end-to-end "${common[@]}" "${extra[@]}"
else
  src=(); [ "$view" = ipm ] && src=(--init "$cache_init")
  $py -m $cache_mod "${src[@]}" --data "$data/towns-val" --out "$data/towns-val.$ext"
  # The training cache grows while the head trains on what is cached so far.
  $py -m $cache_mod "${src[@]}" --data "$train" --out "$train.$ext" --threads 1 &
  cache_pid=$!
  until [ -f "$train.$ext/meta.json" ]; do sleep 5; done
  $py -m bevloc_model.train_head "${init[@]}" --train-bev "$train.$ext" --val-bev "$data/towns-val.$ext" \
      "${common[@]}" "${extra[@]}"
  kill "$cache_pid" 2>/dev/null || true
fi
if [ ! -f runs/matching/best.pt ]; then
  echo "chain: no validation beat the resumed checkpoint; nothing to commit or ship"
  exit 0
fi
# The committed checkpoint: replaced only when the held-out towns' score improved.
$py - <<'EOF'
import shutil, torch
from pathlib import Path
new = torch.load("runs/matching/best.pt", weights_only=False)
dst = Path("model/checkpoints/matching.pt")
old = torch.load(dst, weights_only=False) if dst.exists() else None
if old is None or new["val"]["score"] < old["val"]["score"]:
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy("runs/matching/best.pt", dst)
    shutil.copy("runs/matching/log.jsonl", dst.with_suffix(".log.jsonl"))
    print(f"checkpoint: {dst} replaced (val score {new['val']['score']:.4f})")
else:
    print(f"checkpoint: kept {dst} (val score {old['val']['score']:.4f} <= {new['val']['score']:.4f})")
EOF
[ "$ship" = 1 ] && PY="$py" bash model/scripts/ship.sh runs/matching/best.pt edge "$data" "$train"
