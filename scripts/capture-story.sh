#!/usr/bin/env bash
# Capture the Story view (and a bAbI run's Runs and Train views) of the real binary in tmux at
# 80x24 and 140x45 as text, into docs/screens/80x24/ and docs/screens/140x45/, as
# scripts/capture-views.sh does for the other views. bAbI data is not shipped, so the run is
# named: a trained bAbI run folder (it is copied; its data folder must be readable).
# Usage: scripts/capture-story.sh RUN_DIR [path/to/commnet]   (default: target/release/commnet)
set -u
ROOT=$(cd "$(dirname "$0")/.." && pwd)
RUN=${1:?usage: scripts/capture-story.sh RUN_DIR [path/to/commnet]}
B=${2:-$ROOT/target/release/commnet}
WORK=$(mktemp -d)
cp -r "$RUN" "$WORK/"
rm -f "$WORK"/*/.writer.lock
ID=$(basename "$RUN")
S=capstory
cap() { tmux capture-pane -t $S -p > "$OUT/$1.txt"; }
keys() { tmux send-keys -t $S "$@"; sleep "${WAIT:-1}"; }
for size in 80x24 140x45; do
  W=${size%x*}; H=${size#*x}
  OUT=$ROOT/docs/screens/$size
  mkdir -p "$OUT"
  tmux kill-session -t $S 2>/dev/null
  tmux new-session -d -s $S -x "$W" -y "$H" "$B --dir $WORK tui $ID; sleep 600"
  sleep 4
  # The fourth test question (eight sentences), then its supporting fact hidden.
  keys Right Right Right
  cap story
  keys Down Down Down Down Down Down
  keys Space; cap story-hidden
  keys x; WAIT=15 keys w; cap story-next-wrong
  keys 3; cap babi-runs
  keys 1; cap babi-train
  keys q; sleep 2
done
tmux kill-session -t $S 2>/dev/null
rm -rf "$WORK"
ls -la "$ROOT/docs/screens/80x24" "$ROOT/docs/screens/140x45"
