#!/usr/bin/env bash
# The one entry point for set-up, the quickstart and the tests (README's two commands).
#   scripts/dev.sh quickstart   set up, build, run `aigen quickstart` on the embedded demo world
#   scripts/dev.sh test         set up, run the whole test suite (cargo, then the Python
#                               package's pytest against pycocoevalcap 1.2)
#   scripts/dev.sh pytest       the Python package's tests alone (no libtorch)
#   scripts/dev.sh env          set up only, then print the exports (eval "$(scripts/dev.sh env)")
# Set-up is idempotent: the libtorch venv (and the Python tests' venv) live in a per-user cache
# outside the checkout and are only (re)built when missing, broken or differently pinned.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
torch_version=2.13.0
venv=${AIGEN_TORCH_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/aigen/torch-$torch_version}

log() { echo "[aigen setup] $*" >&2; }

# The Python package's test environment (crates/aigen-py): pinned, in its own cached venv.
py_requirements="maturin==1.16.0 pytest==9.2.0 pycocoevalcap==1.2 pycocotools==2.0.11 numpy==2.4.6"
py_venv=${AIGEN_PY_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/aigen/py-tests-1}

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

ensure_py_venv() {
  if [ -x "$py_venv/bin/python" ] && [ "$(cat "$py_venv/requirements.txt" 2>/dev/null)" = "$py_requirements" ]; then
    return
  fi
  log "installing $py_requirements into $py_venv (once per machine)"
  rm -rf "$py_venv"
  mkdir -p "$(dirname "$py_venv")"
  python3 -m venv "$py_venv"
  # shellcheck disable=SC2086 # one word per requirement
  "$py_venv/bin/pip" install --quiet --disable-pip-version-check $py_requirements
  echo "$py_requirements" >"$py_venv/requirements.txt"
}

# Builds the `aigen` wheel once (release), installs it in the test venv and runs pytest.
python_tests() {
  ensure_py_venv
  local wheels
  wheels=$(mktemp -d)
  local t0=$SECONDS
  "$py_venv/bin/maturin" build --release --locked --quiet -m "$root/crates/aigen-py/Cargo.toml" \
    -i "$py_venv/bin/python" -o "$wheels" || return
  "$py_venv/bin/pip" install --quiet --disable-pip-version-check --force-reinstall --no-deps "$wheels"/aigen-*.whl || return
  rm -rf "$wheels"
  log "built and installed the aigen wheel in $((SECONDS - t0)) s"
  (cd "$root/crates/aigen-py" && "$py_venv/bin/python" -m pytest -q -rs tests "$@")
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
    status=0
    cargo test --workspace --locked --no-fail-fast "$@" || status=$?
    python_tests || status=$?  # after cargo, so target/debug/aigen is there to compare with live
    exit "$status"
    ;;
  pytest)
    # The Python package's tests alone (no libtorch needed; `test` runs them too).
    python_tests "$@"
    ;;
  env)
    ensure_torch; export_env
    echo "export LIBTORCH_USE_PYTORCH=1 PATH='$PATH' LD_LIBRARY_PATH='$LD_LIBRARY_PATH' AIGEN_LIBTORCH_LIB='$AIGEN_LIBTORCH_LIB'"
    ;;
  *)
    echo "usage: scripts/dev.sh quickstart|test|pytest|env [args...]" >&2; exit 2 ;;
esac
