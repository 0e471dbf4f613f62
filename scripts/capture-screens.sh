#!/usr/bin/env bash
# Capture screens of the real binary in tmux (120x36) for the closing note.
set -u
B=/work/main/target/release/commnet
OUT=/work/main/docs/screens
cap() { tmux capture-pane -t w -p > "$OUT/$1.txt"; }
start() { tmux kill-server 2>/dev/null; tmux new-session -d -s w -x 120 -y 36 "$1; sleep 600"; sleep "${2:-3}"; }
keys() { tmux send-keys -t w "$@"; sleep 1; }
rm -rf /tmp/tuicap && mkdir -p /tmp/tuicap
cd /tmp/tuicap
# Traffic: train view while training, episode view (untrained policy, take the wheel), runs view.
start "$B --dir /tmp/tuicap tui --threads 2" 3
cap traffic-train-ready
keys t; sleep 20; cap traffic-train-running
keys Down Down; sleep 1; cap traffic-train-selected-car
keys 2; keys Right Right Right Right Right Right Right Right; keys Down; cap traffic-episode
keys b; cap traffic-episode-take-the-wheel
keys 3; cap traffic-runs
keys '?'; cap help; keys x
keys q; sleep 3
# Levers: a trained run in the episode view, then its train view; a new run training.
start "$B --dir /work/results_runs tui levers-commnet-supervised-s1 --threads 1" 4
cap levers-episode-trained
keys Right; cap levers-episode-trained-after-pull
keys 1; cap levers-train-finished-run
keys q; sleep 2
start "$B --dir /tmp/tuicap tui --preset levers-commnet-reinforce --threads 2" 3
keys t; sleep 25; cap levers-train-running
keys q; sleep 3
# Analysis view: the shipped example (all clusters, one cluster, the norm and brake maps, the
# probe), then a lever run's Fig. 4 view.
start "$B --dir /work/main/saved_runs tui --threads 1" 3
keys 4; cap analysis-traffic-all
keys Down; cap analysis-traffic-cluster-A
keys Down; cap analysis-traffic-cluster-B
keys m; cap analysis-traffic-comm-norm-map
keys m; cap analysis-traffic-brake-map
keys m p; cap analysis-traffic-probe
keys q; sleep 2
rm -rf /tmp/levana && mkdir -p /tmp/levana
cp -r /work/results_runs/levers-commnet-supervised-s1 /tmp/levana/
"$B" --dir /tmp/levana analyze levers-commnet-supervised-s1 --threads 1 > /dev/null
start "$B --dir /tmp/levana tui --preset levers-commnet-supervised --threads 1" 3
keys 4; cap analysis-levers
keys z; cap analysis-levers-pc3
keys q; sleep 2
# Too small.
tmux kill-server 2>/dev/null; tmux new-session -d -s w -x 70 -y 20 "$B --dir /tmp/tuicap tui; sleep 60"; sleep 3; cap too-small
tmux kill-server 2>/dev/null
ls -la "$OUT"
