#!/usr/bin/env bash
# Capture every view of the real binary in tmux at 80x24 and 140x45 as text, into
# docs/screens/80x24/ and docs/screens/140x45/ (indexed in docs/screens/README.md).
# Usage: scripts/capture-views.sh [path/to/commnet]   (default: target/release/commnet)
set -u
ROOT=$(cd "$(dirname "$0")/.." && pwd)
B=${1:-$ROOT/target/release/commnet}
WORK=$(mktemp -d)
cp -r "$ROOT/saved_runs/traffic-medium-commnet-mlp-s1" "$WORK/"
S=capviews
cap() { tmux capture-pane -t $S -p > "$OUT/$1.txt"; }
keys() { tmux send-keys -t $S "$@"; sleep "${WAIT:-1}"; }
start() {
  tmux kill-session -t $S 2>/dev/null
  tmux new-session -d -s $S -x "$W" -y "$H" "$1; sleep 600"
  sleep 4
}
for size in 80x24 140x45; do
  W=${size%x*}; H=${size#*x}
  OUT=$ROOT/docs/screens/$size
  mkdir -p "$OUT"
  # The traffic workbench on the shipped run's folder: READY (with the resume offer when a
  # run is unfinished), training, the episode view, the runs list, analysis and help.
  rm -rf "$WORK/new" && mkdir -p "$WORK/new"
  cp -r "$WORK/traffic-medium-commnet-mlp-s1" "$WORK/new/"
  start "$B --dir $WORK/new tui --threads 1 --set train.episodes_per_update=16 --set train.updates_per_epoch=4"
  cap train-ready
  keys t; keys + + +; sleep 14; cap train-running
  keys e; cap train-running-smoothed
  keys 2; keys Right Right Right Right Right Right Right Right Right Right; cap episode
  keys Down; keys b; cap episode-take-the-wheel
  keys 3; cap runs
  keys / t r a f; keys Enter; cap runs-filtered
  keys 4; cap analysis
  keys Down; cap analysis-cluster
  keys '?'; cap help
  keys Escape; keys T; keys 2; cap episode-light-theme
  keys q; sleep 3
  # Levers, supervised: the levers grid, its metrics explained, the cross-entropy chart.
  rm -rf "$WORK/lev" && mkdir -p "$WORK/lev"
  start "$B --dir $WORK/lev tui --preset levers-commnet-supervised --threads 1 --set train.updates_per_epoch=20"
  keys t; sleep 12; cap levers-train-running
  keys 2; cap levers-episode
  keys q; sleep 3
  # Two rounds of targeted attention on the hard junction: whom the selected car listens to.
  rm -rf "$WORK/att" && mkdir -p "$WORK/att"
  start "$B --dir $WORK/att tui --preset beyond-traffic-hard-tarmac2-rnn --threads 1 --set train.episodes_per_update=8 --set train.updates_per_epoch=2"
  keys 2; keys Right Right Right Right Right Right Right Right Right Right Right Right
  keys Down Down Down Down Down Down Down; cap episode-attention
  keys r; cap episode-attention-round-1
  keys q; sleep 3
  # Combat: the win, draw and loss curves of the Train view.
  rm -rf "$WORK/cmb" && mkdir -p "$WORK/cmb"
  start "$B --dir $WORK/cmb tui --preset combat-commnet-mlp --threads 1 --set train.episodes_per_update=16 --set train.updates_per_epoch=4"
  keys t; keys + + +; sleep 20; cap combat-train-running
  keys q; sleep 3
done
# Below the minimum size the workbench says so and waits for a larger window.
W=70; H=20; OUT=$ROOT/docs/screens
start "$B --dir $WORK/lev tui --threads 1"
cap too-small
tmux kill-session -t $S 2>/dev/null
rm -rf "$WORK"
ls -la "$ROOT/docs/screens/80x24" "$ROOT/docs/screens/140x45"
