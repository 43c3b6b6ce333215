#!/usr/bin/env bash
# kill -9 at random moments, measured (#18 item 5): `aigen generate` and `aigen train` are each
# killed TRIALS times (default 20) at a random moment of an uninterrupted run's duration, then
# rerun with the same arguments (train: --resume) to the end; the final bytes must equal the
# uninterrupted run's. Not part of the quick suite: it takes tens of minutes on 2 cores.
#
#   AIGEN_DATA=../shared/data scripts/reliability/kill9.sh [TRIALS] [WORK_DIR]
# (KILL9_ITEMS: trajectories generated, default 400; KILL9_TRAIN_TRIALS: train trials, default TRIALS)
#
# Prints one line per trial and a summary `N passed, M failed`; exits 1 on any difference.
# Generate uses the shipped REVERIE speaker on REVERIE val_unseen (first 400 trajectories,
# chunks of 16, top-p sampling: per-item seeds; the shipped models have no discriminator, so
# the critic's options are covered by the CLI test instead); train uses the cpu preset cut to a
# few dozen steps with frequent checkpoints and evaluations (MLE and adversarial stages).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
trials=${1:-20}
work=${2:-$(mktemp -d)}
data=${AIGEN_DATA:?set AIGEN_DATA to a directory laid out like ../shared/data}
aigen=${AIGEN_BIN:-$root/target/release/aigen}
[ -x "$aigen" ] || { echo "build first: cargo build --release --locked -p aigen-cli" >&2; exit 2; }
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
mkdir -p "$work"
passed=0 failed=0

# A random moment in [0.05, 0.95] of a run that took $1 seconds, in seconds.
moment() { python3 -c "import random,sys; print(round(random.uniform(0.05, 0.95) * float(sys.argv[1]), 3))" "$1"; }

# Runs the command "$@" (a program, not a shell function: `$!` must be the process that gets
# the SIGKILL, not a subshell whose child would live on) in the background and kills it with
# SIGKILL after $1 seconds if it is still running.
kill_after() {
  local t=$1; shift
  "$@" >/dev/null 2>&1 &
  local pid=$!
  sleep "$t"
  kill -9 "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
}

verdict() { # name trial same?
  if [ "$3" = yes ]; then passed=$((passed + 1)); echo "$1 trial $2: identical";
  else failed=$((failed + 1)); echo "$1 trial $2: DIFFERS"; fi
}

# --- generate -------------------------------------------------------------------------------
input=$work/paths.jsonl
python3 - "$data/REVERIE/REVERIE_val_unseen.json" "$input" "${KILL9_ITEMS:-400}" <<'PY'
import json, sys
eps = json.load(open(sys.argv[1]))[:int(sys.argv[3])]
with open(sys.argv[2], "w") as f:
    for e in eps:
        f.write(json.dumps({"id": str(e["id"]), "scan": e["scan"], "path": e["path"],
                            "heading": e["heading"], "objid": str(e["objId"])}) + "\n")
PY
gen=("$aigen" generate --model "$root/models/reverie-speaker" --input "$input" --data-root "$data"
  --chunk-size 16 --strategy sample --top-p 0.9 --seed 3 --out)
start=$(date +%s.%N)
"${gen[@]}" "$work/gen-straight.jsonl" 2>/dev/null
gen_s=$(python3 -c "import sys; print(float(sys.argv[2]) - float(sys.argv[1]))" "$start" "$(date +%s.%N)")
chunks=$(find "$work/gen-straight.jsonl.shards" -name 'chunk-*.done.json' | wc -l)
echo "generate: uninterrupted run ${gen_s} s, $chunks chunks"
for i in $(seq 1 "$trials"); do
  out=$work/gen-$i.jsonl
  t=$(moment "$gen_s")
  kill_after "$t" "${gen[@]}" "$out"
  done_at_kill=$(find "$out.shards" -name 'chunk-*.done.json' 2>/dev/null | wc -l)
  "${gen[@]}" "$out" 2>/dev/null
  same=no; cmp -s "$out" "$work/gen-straight.jsonl" && cmp -s "$out.provenance.json" "$work/gen-straight.jsonl.provenance.json" && same=yes
  verdict generate "$i (killed at ${t} s, $done_at_kill of $chunks chunks finished)" "$same"
done

# --- train ----------------------------------------------------------------------------------
cat >"$work/train.toml" <<TOML
preset = "cpu"
threads = 1
[data]
dataset = "reverie"
root = "$data"
val_limit = 40
[mle]
steps = 40
warmup_steps = 5
[adversarial]
steps = 8
discriminator_warmup_steps = 2
[eval]
every = 20
checkpoint_every = 5
meteor = false
TOML
train=("$aigen" train --config "$work/train.toml" --out)
# The log minus its timing fields, and every model file: what must be identical.
digest() {
  python3 - "$1" <<'PY'
import hashlib, json, sys, os
d = sys.argv[1]
h = hashlib.sha256()
for line in open(os.path.join(d, "log.jsonl")):
    r = json.loads(line)
    for k in ("eval_seconds", "steps_per_s"):
        r.pop(k, None)
    h.update(json.dumps(r, sort_keys=True).encode())
for f in ("final/model.safetensors", "final/discriminator/model.safetensors", "best/model.safetensors"):
    h.update(open(os.path.join(d, f), "rb").read())
print(h.hexdigest())
PY
}
start=$(date +%s.%N)
"${train[@]}" "$work/run-straight" 2>/dev/null
train_s=$(python3 -c "import sys; print(float(sys.argv[2]) - float(sys.argv[1]))" "$start" "$(date +%s.%N)")
want=$(digest "$work/run-straight")
echo "train: uninterrupted run ${train_s} s"
for i in $(seq 1 "${KILL9_TRAIN_TRIALS:-$trials}"); do
  dir=$work/run-$i
  t=$(moment "$train_s")
  kill_after "$t" "${train[@]}" "$dir"
  at=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['dir'])" "$dir/checkpoints/latest.json" 2>/dev/null || echo none)
  if [ "$at" != none ]; then "${train[@]}" "$dir" --resume 2>/dev/null; else rm -rf "$dir"; "${train[@]}" "$dir" 2>/dev/null; fi
  same=no; [ "$(digest "$dir")" = "$want" ] && same=yes
  verdict train "$i (killed at ${t} s, latest checkpoint $at)" "$same"
done

echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
