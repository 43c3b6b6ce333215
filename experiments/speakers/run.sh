#!/usr/bin/env bash
# Trains one shipped speaker to convergence and scores it: NAME is reverie-benchmark,
# reverie-known-goal or r2r (configuration NAME.toml beside this script). Trains
# $RUNS/<dataset>-speaker-NAME (resumable), decodes val_seen and val_unseen greedily (the CLI's
# defaults: greedy, seed 0, --no-repeat-ngram 3), scores them with references grouped by `id`
# (REVERIE; `path_id` for R2R) and, for REVERIE, also against every instruction of the path
# (`path_pooled_*_eval.json`), then copies the best model into models/<model-name>/.
#   AIGEN_DATA=../shared/data bash experiments/speakers/run.sh reverie-benchmark
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/lib.sh
# The body is one function, so bash has parsed all of it before it starts: editing this file
# while a run is under way cannot change what that run does.
main() {
local name=${1:?usage: run.sh reverie-benchmark|reverie-known-goal|r2r}
out=experiments/speakers/$name
case "$name" in
  reverie-benchmark|reverie-known-goal)
    dataset=reverie; R=$AIGEN_DATA/REVERIE
    train=$R/data_v2/REVERIE_train.json
    splits=(val_seen="$R/REVERIE_val_seen.json" val_unseen="$R/REVERIE_val_unseen.json")
    model=models/reverie-speaker
    [ "$name" = reverie-known-goal ] && model=models/reverie-speaker-known-goal ;;
  r2r)
    dataset=r2r; R=$AIGEN_DATA/R2R
    train=$R/R2R_train.json
    splits=(val_seen="$R/R2R_val_seen.json" val_unseen="$R/R2R_val_unseen.json")
    model=models/r2r-speaker ;;
  *) echo "unknown speaker $name" >&2; exit 2 ;;
esac
run=$RUNS/$dataset-speaker-$name
mkdir -p "$run"
# Load average every 30 s while this script runs (the model card states it next to the times).
(while sleep 30; do echo "$(date +%s) $(cat /proc/loadavg)"; done) >> "$run/loadavg.txt" &
sampler=$!
trap 'kill $sampler 2>/dev/null || true' EXIT
EVAL_FLAGS="--grounding --data-root $AIGEN_DATA" run_experiment "$dataset" "speaker-$name" "$out" "$train" \
    --config "experiments/speakers/$name.toml" --seed "${SEED:-0}" -- "${splits[@]}"
if [ "$dataset" = reverie ]; then
    for spec in "${splits[@]}"; do
        split=${spec%%=*} file=${spec#*=}
        python3 experiments/speakers/pooled_refs.py "$file" > "$run/${split}_path_pooled_refs.json"
        "$AIGEN" eval --refs "$run/${split}_path_pooled_refs.json" --preds "$out/${split}_predictions.json" \
            --train "$train" --json "$run/${split}_path_pooled_eval.json" | sed "/^text (/,\$d" | tail -n 12
        python3 - "$run/${split}_path_pooled_eval.json" "$out/path_pooled_${split}_eval.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
for m in r.get("metrics", {}).values():
    m.pop("per_item", None)
json.dump(r, open(sys.argv[2], "w"), indent=1, sort_keys=True)
PY
    done
fi
# The shipped model: generator, tokenizer and configuration (no discriminator: these speakers
# are MLE-only, their discriminator was never trained).
rm -rf "$model.tmp" && mkdir -p "$model.tmp"
for f in "$run/best"/*; do
    [ "$(basename "$f")" = discriminator ] || cp -r "$f" "$model.tmp/"
done
[ -f "$model/README.md" ] && cp "$model/README.md" "$model.tmp/README.md"
# The recorded configuration names no machine's data root (data.root falls back to --data-root).
sed -i '/^root = /d' "$model.tmp/train_config.toml"
rm -rf "$model" && mv "$model.tmp" "$model"
# The model card's check: the first 50 items of val_unseen, decoded with the shipped directory
# exactly as the test in crates/aigen-cli/tests/shipped_models.rs does.
val_unseen=${splits[1]#*=}
check=$run/check50
mkdir -p "$check"
python3 -c "import json,sys; json.dump(json.load(open(sys.argv[1]))[:50], open(sys.argv[2],'w'))" \
    "$val_unseen" "$check/items.json"
"$AIGEN" generate --model "$model" --input "$check/items.json" --data-root "$AIGEN_DATA" \
    --out "$check/gen.jsonl"
"$AIGEN" export --input "$check/gen.jsonl" --format predictions --out "$check/preds.json"
"$AIGEN" eval --refs "$check/items.json" --preds "$check/preds.json" --json "$check/eval.json" >/dev/null
python3 experiments/speakers/card.py "$name" "$run" "$out" "$model" "${val_unseen#$AIGEN_DATA/}"
echo "== $name done: $out, $model"
}
main "$@"
