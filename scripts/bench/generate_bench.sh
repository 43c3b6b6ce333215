#!/usr/bin/env bash
# The real bulk job, aigen against HF `generate`, in one run (#17): prompts of REVERIE val_unseen
# built as `aigen generate` builds them, greedy, no-repeat-3-gram on both sides.
#   paper: random GPT-2 12 x 768 (vocabulary 50257), lengths forced to the human instructions'
#          token counts on both sides; the first PAPER_ITEMS trajectories (default 400) side by
#          side, then aigen's best configuration on PAPER_LONG (default 2000) for the projection.
#   cpu:   the shipped known-goal speaker (4 x 256) with its own EOS, all 1,328 val_unseen
#          trajectories side by side, then aigen's best on the first CPU_LONG (default 5000)
#          trajectories of data_v2 train.
# Each line of the output is one process's JSON (so peak RSS is that configuration's), aigen and
# HF alternating; then the matmul-only floors and the memory bandwidth (gemm_floor.py). Run it on
# a quiet machine and write the load average beside the numbers.
#
#   AIGEN_DATA=../shared/data scripts/bench/generate_bench.sh [OUT.jsonl] [WORK_DIR]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
data=${AIGEN_DATA:?set AIGEN_DATA to a directory laid out like ../shared/data}
out=${1:-generate_bench.jsonl}
work=${2:-$(mktemp -d)}
aigen=${AIGEN_BIN:-$root/target/release/aigen}
# The HF side runs in the pinned model venv unless AIGEN_BENCH_PYTHON names another python; the
# default is only built (once, several GB) when the variable is unset.
py=${AIGEN_BENCH_PYTHON:-$("$root/scripts/dev.sh" venv model)}
threads=${THREADS:-2}
# A shipped speaker of the cpu size without the copying head: the Hugging Face side cannot
# represent a copying speaker (`--export` refuses one), so the REVERIE speakers (issue #25) are
# not compared here; the R2R speaker has the same size and prompt kinds.
model=$root/models/r2r-speaker
split=$data/REVERIE/REVERIE_val_unseen.json
mkdir -p "$work"
: >"$out"

note() { python3 -c "import json,sys,os; print(json.dumps({'note': sys.argv[1], 'load': os.getloadavg()}))" "$1" | tee -a "$out"; }
bench() { "$aigen" bench generate --model "$model" --data-root "$data" --threads "$threads" "$@" | tee -a "$out"; }
hf() { "$py" "$root/scripts/bench/generate_hf.py" --threads "$threads" "$@" | tee -a "$out"; }
floor() { "$py" "$root/scripts/bench/gemm_floor.py" --threads "$threads" "$@" | tee -a "$out"; }

main() {
  note "start"
  # --- paper size -----------------------------------------------------------------------------
  local n=${PAPER_ITEMS:-400}
  local paper=(--input "$split" --random-weights paper --items "$n")
  bench "${paper[@]}" --batch 64 --export "$work/paper" >/dev/null
  for dtype in f32 bf16; do
    for b in 16 32 64; do
      hf --export "$work/paper" --dtype "$dtype" --batch "$b"
      bench "${paper[@]}" --dtype "$dtype" --batch "$b" --schedule static
      bench "${paper[@]}" --dtype "$dtype" --batch "$b" --schedule continuous
    done
    bench "${paper[@]}" --dtype "$dtype" --batch 128 --schedule continuous
  done
  note "paper long run"
  bench --input "$split" --random-weights paper --items "${PAPER_LONG:-2000}" --dtype bf16 --batch 64
  # --- cpu size: the shipped known-goal speaker, its own EOS ---------------------------------
  note "cpu size"
  bench --input "$split" --batch 64 --export "$work/cpu" >/dev/null
  for dtype in f32 bf16; do
    for b in 64 256; do
      hf --export "$work/cpu" --dtype "$dtype" --batch "$b" --compare
      bench --input "$split" --dtype "$dtype" --batch "$b" --schedule static
      bench --input "$split" --dtype "$dtype" --batch "$b" --schedule continuous
    done
  done
  note "cpu long run"
  bench --input "$data/REVERIE/data_v2/REVERIE_train.json" --items "${CPU_LONG:-5000}" --dtype bf16 --batch 256
  bench --input "$data/REVERIE/data_v2/REVERIE_train.json" --items "${CPU_LONG:-5000}" --dtype f32 --batch 256
  # --- floors ---------------------------------------------------------------------------------
  note "floors"
  for dtype in f32 bf16; do
    for b in 16 32 64 128; do floor --dtype "$dtype" --batch "$b"; done
    floor --dtype "$dtype" --mode prefill --batch 16 --prompt 24
    for b in 64 256; do floor --dtype "$dtype" --batch "$b" --layers 4 --hidden 256 --vocab 2000; done
    floor --dtype "$dtype" --mode prefill --batch 16 --prompt 24 --layers 4 --hidden 256 --vocab 2000
  done
  floor --mode bandwidth
  note "end"
}
main
