#!/usr/bin/env bash
# Build the shipped example run in saved_runs/ from a finished training run, and analyse it.
#   scripts/ship-example.sh /work/results_runs/traffic-medium-commnet-mlp-s1
set -euo pipefail
SRC=${1:?path of a finished traffic-medium-commnet-mlp run}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
B="$ROOT/target/release/commnet"
ID=$(basename "$SRC")
DST="$ROOT/saved_runs/$ID"
rm -rf "$DST"
mkdir -p "$DST"
cp "$SRC/config.json" "$SRC/metrics.jsonl" "$SRC/status.json" "$SRC/checkpoint.bin" "$DST/"
[ -f "$SRC/evals.jsonl" ] && cp "$SRC/evals.jsonl" "$DST/"
"$B" --dir "$ROOT/saved_runs" analyze "$ID" --episodes 40 --threads 2
du -sh "$DST" "$DST"/*
