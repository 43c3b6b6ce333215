#!/usr/bin/env bash
# `aigen eval` vs pycocoevalcap 1.2 on 5,000 R2R-sized items, side by side in one run
# (docs/benchmarks.md, section "`aigen eval` vs pycocoevalcap 1.2").
#   scripts/bench/eval_bench.sh [OUT_DIR]
# Needs: AIGEN_DATA (R2R annotations), a python with pycocoevalcap==1.2 (AIGEN_PYTHON, default
# the pinned one of `scripts/dev.sh venv metrics`, built only when AIGEN_PYTHON is unset) and java
# for its jars, and a release `aigen` (AIGEN_BIN, default ${CARGO_TARGET_DIR:-target}/release/aigen;
# build it with `cargo build --release -p aigen-cli`).
# The native METEOR finds meteor-1.5.jar + paraphrase-en.gz in that pycocoevalcap; its binary
# paraphrase cache is built before timing (the first run ever parses paraphrase-en.gz, ~10 s).
# Prints the machine's load average and one line per run: wall seconds and corpus scores.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
out=${1:-${TMPDIR:-/tmp}/aigen-eval-bench}
py=${AIGEN_PYTHON:-$("$root/scripts/dev.sh" venv metrics)}
bin=${AIGEN_BIN:-${CARGO_TARGET_DIR:-$root/target}/release/aigen}
data=${AIGEN_DATA:?set AIGEN_DATA to the data directory holding R2R/}
helper="$root/scripts/bench/eval_bench.py"
export AIGEN_PYTHON=$py
[ -x "$bin" ] || { echo "no aigen binary at $bin (set AIGEN_BIN)" >&2; exit 2; }
mkdir -p "$out"
"$py" "$helper" make "$data" "$out"
refs="$out/bench_refs.json" preds="$out/bench_preds.json"

# Warm-up (not timed): page cache, JVM class data, the paraphrase cache.
"$bin" eval --refs "$refs" --preds "$preds" --metrics meteor >/dev/null

now() { date +%s.%N; }
load() { cut -d' ' -f1-3 /proc/loadavg; }
echo "cpu: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
echo "load average before: $(load)"

toolkit() { # label, extra args
  local label=$1; shift
  local line
  line=$("$py" "$helper" toolkit "$out" "$@")
  echo "$label | $line"
}
ours() { # label, extra args
  local label=$1; shift
  local t0 t1
  t0=$(now)
  "$bin" eval --refs "$refs" --preds "$preds" --json "$out/report.json" "$@" >/dev/null
  t1=$(now)
  echo "$label | {\"seconds\": $(echo "$t1 - $t0" | bc -l | sed 's/^\./0./')," \
    "$("$py" "$helper" summary "$out/report.json" | cut -c2-)"
}

toolkit "pycocoevalcap BLEU+ROUGE-L+CIDEr"
ours "aigen eval --metrics bleu,rouge_l,cider_d (native, + diversity)" --metrics bleu,rouge_l,cider_d
toolkit "pycocoevalcap all four (METEOR via the jar)" --meteor
ours "aigen eval --metrics bleu,meteor,rouge_l,cider_d (native METEOR)" --metrics bleu,meteor,rouge_l,cider_d
ours "aigen eval --metrics bleu,meteor,rouge_l,cider_d --meteor-engine jar" \
  --metrics bleu,meteor,rouge_l,cider_d --meteor-engine jar
for i in 1 2 3; do
  ours "aigen eval --metrics bleu,rouge_l,cider_d (repeat $i)" --metrics bleu,rouge_l,cider_d
  ours "aigen eval --metrics bleu,meteor,rouge_l,cider_d (repeat $i)" --metrics bleu,meteor,rouge_l,cider_d
done
echo "load average after: $(load)"
