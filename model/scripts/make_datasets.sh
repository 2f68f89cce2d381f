#!/usr/bin/env bash
# The datasets of the world issue's splits (model/doc/experiments.md, "Splits"). Deterministic and
# resumable: rerunning the same command keeps every finished shard and continues with the rest.
#   bash model/scripts/make_datasets.sh [DATA_DIR]        (default: data/ at the repository root)
# Sizes at format 2 (JPEG q95, K = 0): about 0.12 MB per sample, so towns-train is about 12 GB.
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${1:-data}"
cargo build --release -p bevloc-tools
B=target/release/bevloc-host
K=runtime/map/maps/karlsruhe_fzi/mapping_example.osm
T=runtime/map/maps/tokyo_tier4/lanelet2_map.osm
# Validation (checkpoint selection): 100 held-out towns (seeds 2^40..), one stored deviation
# per sample so every evaluation sees the same pairs.
$B dataset --towns val --places 100 --count 2000 --seed 200 --perturbations 1 --out "$DATA/towns-val" --threads 2
# Test: Tokyo, never trained on and never used for selection.
$B dataset --map $T --split all --count 1000 --seed 300 --perturbations 1 --out "$DATA/tokyo-test" --threads 2
# Training: 2,000 towns (50 samples each) and all of Karlsruhe; K = 0, so the loader draws a
# fresh deviation every time a sample is used.
$B dataset --map $K --split all --count 24000 --seed 101 --out "$DATA/karlsruhe-train" --threads 2
$B dataset --towns train --places 2000 --count 100000 --seed 100 --out "$DATA/towns-train" --threads 2
