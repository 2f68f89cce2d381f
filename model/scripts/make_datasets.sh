#!/usr/bin/env bash
# The datasets of the first training run (model/README.md). Deterministic and resumable:
# rerunning the same command keeps every finished shard and continues with the rest.
#   bash model/scripts/make_datasets.sh [DATA_DIR]        (default: data/ at the repository root)
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${1:-data}"
cargo build --release -p bevloc-board
B=target/release/bevloc
K=runtime/map/maps/karlsruhe_fzi/mapping_example.osm
T=runtime/map/maps/tokyo_tier4/lanelet2_map.osm
# Validation: held-out Karlsruhe lanelets. Test: Tokyo, never trained on.
$B dataset --map $K --split val   --count 1000  --seed 200 --perturbations 1 --out "$DATA/karlsruhe-val" --threads 2
$B dataset --map $T --split all   --count 1000  --seed 300 --perturbations 1 --out "$DATA/tokyo-test"   --threads 2
# Training: Karlsruhe train lanelets, two perturbations per rendered sample.
$B dataset --map $K --split train --count 24000 --seed 100 --perturbations 2 --out "$DATA/karlsruhe-train" --threads 2
