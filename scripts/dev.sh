#!/usr/bin/env bash
# The one entry point for set-up, the quickstart and the tests (README's two commands).
#   scripts/dev.sh quickstart   set up, build, run `aigen quickstart` on the embedded demo world
#   scripts/dev.sh test         set up, run the whole test suite
#   scripts/dev.sh env          set up only, then print the exports (eval "$(scripts/dev.sh env)")
# Set-up is idempotent: the libtorch venv lives in a per-user cache outside the checkout and is
# only (re)built when it is missing or broken.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
torch_version=2.13.0
venv=${AIGEN_TORCH_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/aigen/torch-$torch_version}

log() { echo "[aigen setup] $*" >&2; }

torch_ok() {
  [ -x "$venv/bin/python" ] &&
    "$venv/bin/python" - "$torch_version" <<'PY' >/dev/null 2>&1
import sys, os, torch
assert torch.__version__.split('+')[0] == sys.argv[1], torch.__version__
assert os.path.exists(os.path.join(os.path.dirname(torch.__file__), 'lib', 'libtorch_cpu.so'))
PY
}

ensure_torch() {
  if torch_ok; then return; fi
  log "installing torch==$torch_version into $venv (about 5 GB, once per machine)"
  rm -rf "$venv"
  mkdir -p "$(dirname "$venv")"
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check "torch==$torch_version"
  torch_ok || { log "torch install in $venv is broken"; exit 2; }
}

export_env() {
  local lib
  lib=$("$venv/bin/python" -c 'import os, torch; print(os.path.join(os.path.dirname(torch.__file__), "lib"))' 2>/dev/null)
  export LIBTORCH_USE_PYTORCH=1
  export PATH="$venv/bin:$PATH"
  export LD_LIBRARY_PATH="$lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  export AIGEN_LIBTORCH_LIB="$lib"
}

cmd=${1:-}
shift || true
case "$cmd" in
  quickstart)
    ensure_torch; export_env
    cd "$root"
    cargo build --release --locked -p aigen-cli
    exec "$root/target/release/aigen" quickstart "$@"
    ;;
  test)
    ensure_torch; export_env
    cd "$root"
    if [ -z "${AIGEN_DATA:-}" ]; then log "AIGEN_DATA is not set: real-data tests will be skipped (they say so)"; fi
    exec cargo test --workspace --locked --no-fail-fast "$@"
    ;;
  env)
    ensure_torch; export_env
    echo "export LIBTORCH_USE_PYTORCH=1 PATH='$PATH' LD_LIBRARY_PATH='$LD_LIBRARY_PATH' AIGEN_LIBTORCH_LIB='$AIGEN_LIBTORCH_LIB'"
    ;;
  *)
    echo "usage: scripts/dev.sh quickstart|test|env [args...]" >&2; exit 2 ;;
esac
