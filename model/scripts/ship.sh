#!/usr/bin/env bash
# From a trained checkpoint to the shipped artifacts, one step per line (model/README.md,
# "Commands"): export f32 with the parity gate, quantize to int8 (QDQ and QOperator), measure
# every variant on the held-out Tokyo benchmark through onnxruntime (metrics go into each
# manifest), measure the shipped bundles again on the same pairs, refuse the candidate if any
# axis is worse (model/scripts/ship_gate.py), then copy f32 and int8-qop (the format whose int8
# ops reach tract's int8 kernels; tract runs QDQ in f32) to model/artifacts/<name>/, with one
# golden sample each, so that the shipped artifacts stay under 40 MB. int8-qdq stays under
# runs/, measured.
#   [QUICK=1] bash model/scripts/ship.sh CHECKPOINT [NAME] [DATA_DIR] [CALIB_DIR]
# QUICK=1 leaves out the evaluation of int8-qdq (not shipped) and the image ablation of the
# shipped bundles' re-measurement (the gate reads the refined rows only): 15 of 25 minutes on
# two cores.
# Needs the model venv (torch, onnx, onnxruntime; PY=... picks its python) and the datasets of
# make_datasets.sh (towns-val for parity and golden, tokyo-test) and a training set for the int8
# calibration (CALIB_DIR, default DATA_DIR/towns-train; chain.sh passes the one it trained on).
set -euo pipefail
ckpt="$1"; name="${2:-edge}"; data="${3:-data}"; calib="${4:-$data/towns-train}"
py="${PY:-python}"
cd "$(dirname "$0")/../.."
exp="runs/ship-$name"
rm -rf "$exp"; mkdir -p "$exp"
$py -m bevloc_model.export --checkpoint "$ckpt" --data "$data/towns-val" --out "$exp" --golden-samples 1
$py -m bevloc_model.quantize --export "$exp" --data "$calib" --calib-samples 256
variants=(f32 int8-qdq int8-qop)
[ -n "${QUICK:-}" ] && variants=(f32 int8-qop)
for v in "${variants[@]}"; do
  $py -m bevloc_model.evaluate --onnx "$exp/$v" --data "$data/tokyo-test" \
      --out "$exp/eval-tokyo-$v" --update-manifest
done
dst="model/artifacts/$name"
# The gate: the shipped bundles measured again on the same Tokyo pairs.
for v in f32 int8-qop; do
  if [ -f "$dst/$v/manifest.json" ]; then
    $py -m bevloc_model.evaluate --onnx "$dst/$v" --data "$data/tokyo-test" --out "$exp/eval-tokyo-shipped-$v" \
        ${QUICK:+--no-ablation}
    python3 model/scripts/ship_gate.py "$exp/eval-tokyo-$v/metrics.json" "$exp/eval-tokyo-shipped-$v/metrics.json"
  fi
done
# The budget: every shipped bundle together under 40 MB (the repository standard), checked
# before anything is replaced.
files=()
for v in f32 int8-qop; do
  files+=("$exp/$v"/{trunk.onnx,view.onnx,head.onnx,manifest.json,golden.safetensors})
  files+=("$exp/eval-tokyo-$v"/{metrics.json,metrics.md,error_cdf.png})
done
new_bytes=$(cat "${files[@]}" | wc -c)
other_bytes=$(find model/artifacts -type f ! -path "$dst/*" -print0 | xargs -0 cat | wc -c)
limit=$((40 * 1000 * 1000))
echo "size: candidate $new_bytes B + other shipped $other_bytes B (limit $limit B)"
if [ $((new_bytes + other_bytes)) -gt "$limit" ]; then
  echo "refused: the shipped artifacts would be $((new_bytes + other_bytes)) B, over the 40 MB budget" >&2
  exit 1
fi
rm -rf "$dst"; mkdir -p "$dst"
for v in f32 int8-qop; do
  mkdir -p "$dst/$v"
  cp "$exp/$v"/{trunk.onnx,view.onnx,head.onnx,manifest.json,golden.safetensors} "$dst/$v/"
  cp "$exp/eval-tokyo-$v"/{metrics.json,metrics.md,error_cdf.png} "$dst/$v/"
done
du -sh "$dst"
$py model/scripts/check_artifacts.py "$dst"
