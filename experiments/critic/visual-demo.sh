#!/usr/bin/env bash
# Issue #29: does a critic learn from image features? No image features of Matterport3D are
# public here, so this asks it on a demo world, whose synthetic content features
# (`aigen demo --features 64`) carry each view's room type and visible objects: 12 training
# buildings of 150 episodes, 8 unseen ones of 40 (larger than the default world, so that the
# 320 val_unseen items measure something). Four critics of the demo preset's sizes, reading the
# world's files (`data.dataset = "reverie"`), no match cues, 4,000 steps each, per seed:
#   names        geometry + object names (no features)
#   names-visual geometry + object names + the content features
#   visual       geometry + the content features, no object names
#   visual-moved geometry + the same features given to other viewpoints (a seeded random
#                permutation of the rows, across buildings), no object names: the control,
#                the same values without their alignment
# Each is evaluated with `aigen critic eval` on the demo world's val_unseen (unseen buildings).
#   bash experiments/critic/visual-demo.sh            # SEEDS="0 1 2" by default
# Optional: AIGEN (default target/release/aigen), OUT (default experiments/critic/visual-demo),
# RUNS (default experiments/runs).
set -euo pipefail
cd "$(dirname "$0")/../.."
AIGEN=${AIGEN:-target/release/aigen}
OUT=${OUT:-experiments/critic/visual-demo}
RUNS=${RUNS:-experiments/runs}
SEEDS=${SEEDS:-0 1 2}
world=$RUNS/visual-demo-world
mkdir -p "$OUT" "$RUNS"
(while sleep 30; do echo "$(date +%s) $(cat /proc/loadavg)"; done) >> "$OUT/loadavg.txt" &
sampler=$!
trap 'kill $sampler 2>/dev/null || true' EXIT
features=$world/features/demo_content_d64.tsv
moved=$world/features/moved_d64.tsv
if [ ! -f "$features" ]; then
  "$AIGEN" demo --out "$world" --features 64 --train-buildings 12 --unseen-buildings 8 \
    --train-episodes 150 --val-episodes 40
fi
if [ ! -f "$moved" ]; then
  python3 - "$features" "$moved.tmp" <<'PY'
import sys
import random
rows = [l.rstrip("\n").split("\t") for l in open(sys.argv[1])]
values = [r[-1] for r in rows]
random.Random(0).shuffle(values)
with open(sys.argv[2], "w") as f:
    for r, v in zip(rows, values):
        f.write("\t".join(r[:-1] + [v]) + "\n")
PY
  mv "$moved.tmp" "$moved"
fi
split=$world/REVERIE/REVERIE_val_unseen.json
for seed in $SEEDS; do
  for variant in names names-visual visual visual-moved; do
    run=$RUNS/visual-demo-$variant-s$seed
    cfg=$OUT/$variant-s$seed.toml
    case $variant in
      names) prefix='use_visual = false'; feat=() ;;
      names-visual) prefix='use_visual = true'; feat=(--features "$features") ;;
      visual) prefix=$'use_visual = true\nuse_objects = false'; feat=(--features "$features") ;;
      visual-moved) prefix=$'use_visual = true\nuse_objects = false'; feat=(--features "$moved") ;;
    esac
    data="root = \"$world\""
    [ ${#feat[@]} -gt 0 ] && data+=$'\n'"features = \"${feat[1]}\""
    cat > "$cfg" <<TOML
preset = "demo"
seed = $seed
[data]
dataset = "reverie"
val_limit = 200
$data
[prefix]
$prefix
[critic]
steps = 4000
batch_size = 16
warmup_steps = 10
lr = 1e-3
eval_every = 1000
TOML
    if [ ! -f "$run/trained" ]; then
      resume=(); [ -d "$run/checkpoints" ] && resume=(--resume)
      t0=$(date +%s)
      "$AIGEN" critic train --config "$cfg" --out "$run" "${resume[@]}"
      echo "$(( $(date +%s) - t0 ))" > "$run/train_seconds"
      touch "$run/trained"
    fi
    "$AIGEN" critic eval --model "$run/best" --split "$split" --data-root "$world" \
      "${feat[@]}" --out "$OUT/$variant-s$seed.json" > /dev/null
    cp "$run/train_seconds" "$OUT/$variant-s$seed.train_seconds"
  done
done
python3 - "$OUT" $SEEDS <<'PY' | tee "$OUT/table.md"
import json, statistics, sys
out, seeds = sys.argv[1], sys.argv[2:]
kinds = ["other_scan", "same_scan", "goal_swap", "level", "reorder"]
print("| critic | " + " | ".join(kinds) + " | mean |")
print("|---|" + "---:|" * (len(kinds) + 1))
for v in ["names", "names-visual", "visual", "visual-moved"]:
    cells = []
    for k in kinds + ["mean"]:
        xs = []
        for s in seeds:
            r = json.load(open(f"{out}/{v}-s{s}.json"))
            xs.append(r["mean_auc"] if k == "mean" else r["kinds"][k].get("auc"))
        xs = [x for x in xs if x is not None]
        sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
        cells.append(f"{statistics.mean(xs):.3f} ± {sd:.3f}")
    print(f"| {v} | " + " | ".join(cells) + " |")
PY
