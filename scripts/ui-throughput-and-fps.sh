#!/usr/bin/env bash
# Throughput with and without the UI on identical work (same preset, seed, epochs), and the UI's
# frame rate while training. Usage: scripts/ui-throughput-and-fps.sh [path/to/commnet]
set -u
ROOT=$(cd "$(dirname "$0")/.." && pwd)
B=${1:-$ROOT/target/release/commnet}
rm -rf /tmp/uiperf && mkdir -p /tmp/uiperf/headless /tmp/uiperf/tui
SET="--set train.epochs=8"
$B --dir /tmp/uiperf/headless train --preset traffic-medium-commnet-mlp --threads 2 --quiet $SET > /tmp/uiperf/headless.log 2>&1
tmux kill-session -t p 2>/dev/null
tmux new-session -d -s p -x 120 -y 36 "$B --dir /tmp/uiperf/tui tui --threads 2 $SET; sleep 600"
sleep 3; tmux send-keys -t p t
: > /tmp/uiperf/fps.txt
for i in $(seq 1 200); do
  sleep 1
  tmux capture-pane -t p -p | grep -oE '^ +[0-9]+ fps' >> /tmp/uiperf/fps.txt
  if tmux capture-pane -t p -p | grep -q FINISHED; then break; fi
done
tmux send-keys -t p q; sleep 2; tmux kill-session -t p 2>/dev/null
python3 - <<'PY'
import json,glob
def eps(d):
    f=glob.glob(d+'/*/metrics.jsonl')[0]
    m=[json.loads(l) for l in open(f)]
    return [x['episodes_per_s'] for x in m], [x['success'] for x in m], sum(x['epoch_s'] for x in m)
h,hs,ht=eps('/tmp/uiperf/headless'); t,ts,tt=eps('/tmp/uiperf/tui')
print('headless eps/s per epoch', [round(x) for x in h], 'total', round(ht,1),'s')
print('tui      eps/s per epoch', [round(x) for x in t], 'total', round(tt,1),'s')
print('same episodes (success per epoch identical):', hs==ts)
print('UI cost: %.1f %% of training time' % (100*(tt-ht)/ht))
fps=[int(l.split()[0]) for l in open('/tmp/uiperf/fps.txt') if l.strip()]
print('fps samples while training: n=%d min=%d median=%d' % (len(fps), min(fps), sorted(fps)[len(fps)//2]))
PY
