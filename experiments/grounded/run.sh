#!/usr/bin/env bash
# Issue #25, item 3: trains one variant (selection on the held-out scans, 1,500 MLE steps) and
# scores REVERIE v1 val_seen / val_unseen greedily with the coco metrics and the grounding
# measures (references by `id`).
#   AIGEN_DATA=../shared/data bash experiments/grounded/run.sh SETTING VARIANT
# SETTING: known_goal | benchmark. VARIANT: base | subst (mle.object_substitution = 0.5) |
# drop (mle.object_dropout = 0.3) | smooth (mle.label_smoothing = 0.1) | all (the three) |
# copy (generator.copy = true, issue #25 item 4) | wd (mle.weight_decay = 0.01) | dropout
# (generator.dropout = 0.3, default 0.1), or several joined by `+` (`copy+drop`).
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
AIGEN=${AIGEN:-target/release/aigen}
RUNS=${RUNS:-experiments/runs}
setting=${1:?setting}; variant=${2:?variant}
name=$setting-$variant
run=$RUNS/grounded-$name
out=experiments/grounded/$name
mkdir -p "$out" "$RUNS"
cfg=$(mktemp --suffix .toml)
trap 'rm -f "$cfg"' EXIT
{
  sed -n '/^preset/,$p' experiments/grounded/base.toml | sed '/^\[mle\]/q' | sed '$d'
  printf '\n[prefix]\nsetting = "%s"\n\n[mle]\n' "$setting"
  sed -n '/^\[mle\]/,/^\[adversarial\]/p' experiments/grounded/base.toml | sed '1d;$d'
  for part in ${variant//+/ }; do
    case "$part" in
      base) ;;
      subst) echo "object_substitution = 0.5" ;;
      drop) echo "object_dropout = 0.3" ;;
      smooth) echo "label_smoothing = 0.1" ;;
      all) printf 'object_substitution = 0.5\nobject_dropout = 0.3\nlabel_smoothing = 0.1\n' ;;
      copy | dropout) ;;
      wd) echo "weight_decay = 0.01" ;;
      *) echo "unknown variant part $part" >&2; exit 2 ;;
    esac
  done
  echo
  sed -n '/^\[adversarial\]/,$p' experiments/grounded/base.toml
  generator=""
  case "+$variant+" in *+copy+*) generator+=$'copy = true\n' ;; esac
  case "+$variant+" in *+dropout+*) generator+=$'dropout = 0.3\n' ;; esac
  if [ -n "$generator" ]; then printf '\n[generator]\n%s' "$generator"; fi
} > "$cfg"
cp "$cfg" "$out/config.toml"
(while sleep 30; do echo "$(date +%s) $(cat /proc/loadavg)"; done) >> "$out/loadavg.txt" &
sampler=$!
trap 'kill $sampler 2>/dev/null || true; rm -f "$cfg"' EXIT
t0=$(date +%s)
if [ ! -f "$run/trained" ]; then
  resume=(); [ -f "$run/config.toml" ] && resume=(--resume)
  "$AIGEN" train --out "$run" --dataset reverie --data-root "$AIGEN_DATA" --config "$cfg" "${resume[@]}"
  touch "$run/trained"
fi
echo "$(( $(date +%s) - t0 ))" > "$out/train_seconds"
R=$AIGEN_DATA/REVERIE
for split in val_seen val_unseen; do
  "$AIGEN" generate --model "$run/best" --input "$R/REVERIE_$split.json" --data-root "$AIGEN_DATA" \
    --out "$run/$split.jsonl" --strategy greedy --seed 0 --max-new-tokens 60
  "$AIGEN" export --input "$run/$split.jsonl" --format predictions --out "$out/${split}_predictions.json"
  "$AIGEN" eval --refs "$R/REVERIE_$split.json" --preds "$out/${split}_predictions.json" \
    --train "$R/data_v2/REVERIE_train.json" --grounding --data-root "$AIGEN_DATA" \
    --metrics bleu,rouge_l,cider_d --json "$run/${split}_eval.json" | tee "$out/${split}_eval.txt"
done
# The selection curve (CIDEr-D on the held-out scans by step).
python3 - "$run/log.jsonl" > "$out/selection_curve.txt" <<'PY'
import json, sys
for line in open(sys.argv[1]):
    r = json.loads(line)
    if r.get("event") == "eval":
        print(r["step"], round(r["val_CIDEr"], 4))
PY
