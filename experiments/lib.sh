# Shared steps of the experiment scripts: train (resumable), generate greedy predictions for each
# report split, score them with `aigen eval`, and write a summary with wall-clock times.
#
# Inputs (environment): AIGEN_DATA (data root laid out like ../shared/data), AIGEN (the binary,
# default target/release/aigen), RUNS (run directories, default experiments/runs, not committed),
# DECODE (decoding flags for `aigen generate`, default greedy) and MODEL (`best`, the default:
# best validation CIDEr; or `final`: the end of training) with TAG (a suffix that keeps those
# outputs apart inside the run directory), and EVAL_FLAGS (more `aigen eval` flags, e.g.
# `--grounding --data-root DIR`).
set -euo pipefail

: "${AIGEN_DATA:?set AIGEN_DATA to the data root (laid out like ../shared/data)}"
AIGEN=${AIGEN:-target/release/aigen}
RUNS=${RUNS:-experiments/runs}

now() { date +%s.%N; }
elapsed() { python3 -c "import sys; print(round(float(sys.argv[2]) - float(sys.argv[1]), 1))" "$1" "$2"; }

# run_experiment DATASET NAME OUTDIR TRAIN_FILE TRAIN_ARGS... -- SPLIT=FILE...
# Trains $RUNS/$DATASET-$NAME (resuming if interrupted, skipping if finished), then for every
# SPLIT=FILE writes $OUTDIR/${SPLIT}_predictions.json and ${SPLIT}_eval.json, and
# $OUTDIR/summary.json with the metrics and the times.
run_experiment() {
    local dataset=$1 name=$2 outdir=$3 train_file=$4
    shift 4
    local train_args=()
    while [ $# -gt 0 ] && [ "$1" != "--" ]; do train_args+=("$1"); shift; done
    [ "${1:-}" = "--" ] && shift
    local run="$RUNS/$dataset-$name"
    mkdir -p "$outdir" "$RUNS"
    local t0 t1
    t0=$(now)
    # STOP_AFTER=N ends training after N steps (ablations at a fixed budget); `trained` marks a
    # run whose training command finished, so a rerun only redoes generation and scoring.
    local stop=()
    [ -n "${STOP_AFTER:-}" ] && stop=(--stop-after "$STOP_AFTER")
    if [ -f "$run/trained" ]; then
        echo "== $run already trained; skipping training"
    elif [ -f "$run/config.toml" ]; then
        echo "== resuming $run"
        "$AIGEN" train --out "$run" --resume --dataset "$dataset" --data-root "$AIGEN_DATA" \
            "${train_args[@]}" "${stop[@]}" 2> >(tee -a "$run.train.log" >&2)
    else
        echo "== training $run: ${train_args[*]} ${stop[*]}"
        "$AIGEN" train --out "$run" --dataset "$dataset" --data-root "$AIGEN_DATA" \
            "${train_args[@]}" "${stop[@]}" 2> >(tee -a "$run.train.log" >&2)
    fi
    t1=$(now)
    if [ ! -f "$run/trained" ]; then
        # Wall-clock time of the invocation that finished training: a resumed run's earlier
        # invocations are not in it (their times are in $run.train.log).
        elapsed "$t0" "$t1" > "$run/train_seconds"
        touch "$run/trained"
    fi
    local splits=()
    for spec in "$@"; do
        local split=${spec%%=*} file=${spec#*=}
        local g0 g1
        g0=$(now)
        "$AIGEN" generate --model "$run/${MODEL:-best}" --input "$file" --data-root "$AIGEN_DATA" \
            --out "$run/$split${TAG:-}.jsonl" ${DECODE:---strategy greedy --seed 0} \
            --max-new-tokens "${MAX_NEW_TOKENS:-60}"
        g1=$(now)
        "$AIGEN" export --input "$run/$split${TAG:-}.jsonl" --format predictions \
            --out "$outdir/${split}_predictions.json"
        "$AIGEN" eval --refs "$file" --preds "$outdir/${split}_predictions.json" \
            --train "$train_file" ${EVAL_FLAGS:-} --json "$run/${split}${TAG:-}_eval.json" | tee "$run/${split}${TAG:-}_eval.txt"
        python3 - "$run/${split}${TAG:-}_eval.json" "$outdir/${split}_eval.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
for m in r.get("metrics", {}).values():
    m.pop("per_item", None)
json.dump(r, open(sys.argv[2], "w"), indent=1, sort_keys=True)
PY
        splits+=("$split=$(elapsed "$g0" "$g1")")
    done
    python3 - "$run" "$outdir" "$(cat "$run/train_seconds")" "${splits[@]}" <<'PY'
import json, sys
run, outdir, train_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
summary = {"run": run, "train_seconds": train_s, "splits": {}}
# The run's configuration without the machine's data root (data.root falls back to --data-root).
cfg = "".join(l for l in open(f"{run}/config.toml").readlines(True) if not l.startswith("root = "))
summary["config_toml"] = cfg
for spec in sys.argv[4:]:
    split, gen_s = spec.split("=")
    ev = json.load(open(f"{outdir}/{split}_eval.json"))
    summary["splits"][split] = {"generate_seconds": float(gen_s), "eval": ev}
json.dump(summary, open(f"{outdir}/summary.json", "w"), indent=1, sort_keys=True)
print(f"wrote {outdir}/summary.json")
PY
}
