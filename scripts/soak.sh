#!/usr/bin/env bash
# Crash-and-corruption soak of saved runs.
#
#   scripts/soak.sh [KILLS]        (default 60 kills; needs python3; about two minutes)
#
# 1. Trains a small levers run without interruption (the reference).
# 2. Trains the same run (same seed, config and thread count) while killing it with SIGKILL at
#    random moments, resuming after each kill; at every resume a second writer is started on the
#    same run and must be refused. At the end the metrics (minus wall-clock timings) and the
#    weights and optimiser state must equal the reference's bit for bit.
# 3. Damages every saved file (truncated, one bit flipped, emptied, garbage, newer version) and
#    runs every command that reads it: none may panic or abort (exit 101 / 134).
# 4. Where the machine lets it mount a small tmpfs: a full disk and a read-only file system must
#    give an error, and the run must resume bit-exact afterwards.
#
# Prints the figures at the end; exits non-zero on the first broken promise.
set -u
export RUST_BACKTRACE=0
KILLS=${1:-60}
BIN=${COMMNET:-$(dirname "$0")/../target/debug/commnet}
BIN=$(realpath "$BIN")
[ -x "$BIN" ] || { echo "build first: cargo build (or set COMMNET=path/to/commnet)"; exit 2; }
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
EPOCHS=150
ARGS=(--preset levers-commnet-supervised --threads 1 --quiet --seed 5
      --set train.epochs=$EPOCHS --set train.updates_per_epoch=3
      --set train.episodes_per_update=16 --set model.hidden=32)
ID=levers-commnet-supervised-s5
fail() { echo "SOAK FAILED: $*"; exit 1; }

# Compares two runs: metrics without timings, checkpoint tensors and trainer counters.
same_run() {
python3 - "$1" "$2" <<'EOF'
import json, struct, sys
def metrics(d):
    out = []
    for l in open(d + "/metrics.jsonl"):
        m = json.loads(l)
        for k in ("episodes_per_s", "agent_steps_per_s", "epoch_s", "wall_s"):
            m.pop(k, None)
        out.append(m)
    return out
def ckpt(d):
    b = open(d + "/checkpoint.bin", "rb").read()
    h = struct.unpack("<Q", b[12:20])[0]
    head = json.loads(b[20:20 + h])
    t = head["meta"]["trainer"]
    t.pop("wall_s", None)
    t.get("progress", {}).pop("elapsed_s", None)
    return head["tensors"], t, b[20 + h:-8]
a, b = sys.argv[1], sys.argv[2]
ma, mb = metrics(a), metrics(b)
if ma != mb:
    print("metrics differ: %d vs %d lines" % (len(ma), len(mb)))
    for i, (x, y) in enumerate(zip(ma, mb)):
        if x != y:
            print(" first difference at line", i + 1); break
    sys.exit(1)
ta, tb = ckpt(a), ckpt(b)
if ta[0] != tb[0] or ta[1] != tb[1]:
    print("checkpoint headers differ", ta[1], tb[1]); sys.exit(1)
if ta[2] != tb[2]:
    print("weights differ"); sys.exit(1)
EOF
}

echo "== reference: $EPOCHS epochs uninterrupted"
"$BIN" --dir "$WORK/ref" train "${ARGS[@]}" >/dev/null || fail "reference run"

echo "== kill -9 at random moments, resume each time, until $KILLS kills"
kills=0; resumes=0; refused=0; attempts=0; trials=0; exact=0
while [ $kills -lt "$KILLS" ]; do
  rm -rf "$WORK/kill"; mkdir -p "$WORK/kill"; trials=$((trials + 1))
  "$BIN" --dir "$WORK/kill" train "${ARGS[@]}" >/dev/null 2>&1 &
  pid=$!
  while :; do
    sleep "0.$(( RANDOM % 3 ))$(( RANDOM % 10 ))"
    if kill -0 $pid 2>/dev/null; then
      kill -9 $pid 2>/dev/null && kills=$((kills + 1))
      wait $pid 2>/dev/null
    else
      wait $pid; rc=$?
      [ $rc -eq 0 ] || { cat "$WORK/err" 2>/dev/null; fail "a resume failed (exit $rc)"; }
      if [ -f "$WORK/kill/$ID/status.json" ] && grep -q '"finished"' "$WORK/kill/$ID/status.json"; then
        break
      fi
    fi
    if [ ! -f "$WORK/kill/$ID/config.json" ]; then
      # Killed before the run was set up: it holds nothing yet; start it again.
      rm -rf "$WORK/kill"; mkdir -p "$WORK/kill"
      "$BIN" --dir "$WORK/kill" train "${ARGS[@]}" >/dev/null 2>&1 & pid=$!; continue
    fi
    "$BIN" --dir "$WORK/kill" train --resume $ID --threads 1 --quiet >/dev/null 2>"$WORK/err" &
    pid=$!; resumes=$((resumes + 1))
    # A second writer on the same run must be refused while the first holds it.
    sleep 0.05
    if kill -0 $pid 2>/dev/null; then
      attempts=$((attempts + 1))
      out=$("$BIN" --dir "$WORK/kill" train --resume $ID --threads 1 --quiet 2>&1)
      if echo "$out" | grep -q "is being trained by process"; then refused=$((refused + 1));
      elif kill -0 $pid 2>/dev/null; then echo "$out"; fail "a second writer was not refused"; fi
    fi
  done
  same_run "$WORK/ref/$ID" "$WORK/kill/$ID" || fail "trial $trials: the killed-and-resumed run differs from the reference"
  exact=$((exact + 1))
  echo "   trial $trials bit-exact (kills so far $kills)"
done
echo "   kills $kills, resumes $resumes, bit-exact finishes $exact of $trials, concurrent writers refused $refused of $attempts"

echo "== every saved file damaged, every command that reads it"
"$BIN" --dir "$WORK/ref" eval $ID --episodes 8 >/dev/null || fail "eval of the reference"
"$BIN" --dir "$WORK/ref" analyze $ID --episodes 20 --probe-episodes 0 >/dev/null || fail "analyze"
cp -a "$WORK/ref/$ID" "$WORK/pristine"
damaged=0; panics=0; seen=""
for f in config.json status.json metrics.jsonl checkpoint.bin checkpoint.prev.bin evals.jsonl analysis/analysis.json; do
  for how in truncate flip empty garbage newer; do
    rm -rf "$WORK/ref/$ID"; cp -a "$WORK/pristine" "$WORK/ref/$ID"
    p="$WORK/ref/$ID/$f"
    [ -f "$p" ] || continue
    python3 - "$p" "$how" <<'EOF'
import sys, os, json, random
p, how = sys.argv[1], sys.argv[2]
b = open(p, "rb").read()
if how == "truncate": b = b[: len(b) // 2]
elif how == "flip":
    i = random.randrange(len(b)); b = b[:i] + bytes([b[i] ^ (1 << random.randrange(8))]) + b[i + 1:]
elif how == "empty": b = b""
elif how == "garbage": b = os.urandom(max(64, len(b) // 3))
elif how == "newer":
    if b[:8] == b"CNETCKPT": b = b[:8] + (99).to_bytes(4, "little") + b[12:]
    else:
        try:
            v = json.loads(b.splitlines()[0] if p.endswith(".jsonl") else b)
            v["format_version"] = 99
            b = json.dumps(v).encode()
        except Exception: b = b'{"format_version": 99}'
open(p, "wb").write(b)
EOF
    damaged=$((damaged + 1)); seen="$seen $f"
    for cmd in "runs" "eval $ID --episodes 4" "play $ID" "analyze $ID --show" "train --resume $ID --threads 1 --quiet"; do
      "$BIN" --dir "$WORK/ref" $cmd >/dev/null 2>"$WORK/err"; rc=$?
      if [ $rc -eq 101 ] || [ $rc -eq 134 ] || grep -q panicked "$WORK/err"; then
        panics=$((panics + 1)); echo "   PANIC: $f $how: $cmd (exit $rc)"; cat "$WORK/err"
      fi
    done
  done
done
[ $panics -eq 0 ] || fail "$panics commands panicked on damaged files"
echo "   $damaged damaged files x 5 commands: no panic, no abort (files:$(echo $seen | tr ' ' '\n' | sort -u | tr '\n' ' '))"

echo "== full and read-only file system"
mnt="$WORK/mnt"; mkdir -p "$mnt"
ck=$(stat -c %s "$WORK/pristine/checkpoint.bin")
if mount -t tmpfs -o size=$(( ck * 6 / 1024 + 512 ))k tmpfs "$mnt" 2>/dev/null; then
  # Leave room for about one and a half checkpoints: the first saves, a later one cannot.
  free=$(df -k --output=avail "$mnt" | tail -1)
  dd if=/dev/zero of="$mnt/fill" bs=1k count=$(( free - ck * 3 / 2 / 1024 )) 2>/dev/null
  out=$("$BIN" --dir "$mnt" train "${ARGS[@]}" 2>&1); rc=$?
  [ $rc -eq 1 ] || fail "full disk: expected an error (exit 1), got exit $rc: $out"
  echo "   full disk: $(echo "$out" | grep -m1 -i "no space" || echo "$out" | tail -1)"
  rm -f "$mnt/fill"
  "$BIN" --dir "$mnt" train --resume $ID --threads 1 --quiet >/dev/null 2>"$WORK/err" || { cat "$WORK/err"; fail "resume after the disk was freed"; }
  same_run "$WORK/pristine" "$mnt/$ID" || fail "run changed by the full disk"
  echo "   full disk: nothing lost, resume bit-exact afterwards"
  mount -o remount,ro "$mnt" && {
    out=$("$BIN" --dir "$mnt" train --resume $ID --threads 1 --quiet 2>&1); rc=$?
    [ $rc -eq 1 ] || fail "read-only file system: exit $rc: $out"
    echo "   read-only: refused ($(echo "$out" | tail -1))"
  }
  umount "$mnt"
else
  echo "   skipped: cannot mount a tmpfs here"
fi

echo
echo "SOAK PASSED: kills $kills, resumes $resumes, bit-exact finishes $exact of $trials," \
     "concurrent writers refused $refused of $attempts, damaged files $damaged (x5 commands, 0 panics)"
