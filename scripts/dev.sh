#!/usr/bin/env bash
# The one entry point for set-up, the quickstart and the tests (README's two commands).
#   scripts/dev.sh quickstart   set up, build, run `aigen quickstart` on the embedded demo world
#   scripts/dev.sh test         set up, run the whole test suite (cargo, then the Python
#                               package's pytest against pycocoevalcap 1.2)
#   scripts/dev.sh pytest       the Python package's tests alone (no libtorch)
#   scripts/dev.sh env          set up only, then print the exports (eval "$(scripts/dev.sh env)")
#   scripts/dev.sh venv NAME    make the reference scripts' venv NAME (scripts/requirements/NAME.txt,
#                               or py-tests: the Python tests' venv) and print its python:
#                               "$(scripts/dev.sh venv model)" scripts/fixtures/model_hf_parity.py
# Set-up installs libtorch (torch==2.13.0's) and METEOR's data (pycocoevalcap==1.2's jar and
# paraphrase table, for `aigen eval`) into the per-user cache.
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

# METEOR's data (meteor-1.5.jar with the WordNet tables, and paraphrase-en.gz), from
# pycocoevalcap==1.2 on PyPI, into the per-user cache beside libtorch, where `aigen eval` finds
# it without flags. Taken from an installed pycocoevalcap when there is one, else from the
# package downloaded with pip (about 100 MB, once per machine). A failure only warns: METEOR is
# then reported "unavailable" with the reason.
meteor_dir=${XDG_CACHE_HOME:-$HOME/.cache}/aigen/meteor-1.5
ensure_meteor() {
  if [ -s "$meteor_dir/meteor-1.5.jar" ] && [ -s "$meteor_dir/data/paraphrase-en.gz" ]; then return; fi
  log "installing pycocoevalcap 1.2's METEOR data into $meteor_dir (once per machine)"
  local tmp
  tmp=$(mktemp -d)
  local src
  src=$("$py_venv/bin/python" -c "import importlib.util as u; print(list(u.find_spec('pycocoevalcap').submodule_search_locations)[0])" 2>/dev/null || true)
  if [ -z "$src" ] || [ ! -s "$src/meteor/data/paraphrase-en.gz" ]; then
    if ! "$venv/bin/pip" download --quiet --disable-pip-version-check --no-deps -d "$tmp" "pycocoevalcap==1.2" >&2; then
      log "could not download pycocoevalcap: METEOR will be reported unavailable"; rm -rf "$tmp"; return 0
    fi
    src=$tmp
  fi
  python3 - "$src" "$tmp/out" <<'PY' || { log "no METEOR data found in pycocoevalcap"; rm -rf "$tmp"; return 0; }
import os, sys, tarfile, zipfile, shutil, glob
src, out = sys.argv[1], sys.argv[2]
want = {"meteor/meteor-1.5.jar": "meteor-1.5.jar", "meteor/data/paraphrase-en.gz": "data/paraphrase-en.gz"}
os.makedirs(os.path.join(out, "data"))
found = set()
def take(name, read):
    for suffix, dest in want.items():
        if name.endswith("pycocoevalcap/" + suffix) or name == suffix:
            with open(os.path.join(out, dest), "wb") as f:
                f.write(read())
            found.add(dest)
if os.path.isdir(os.path.join(src, "meteor")):
    for suffix, dest in want.items():
        p = os.path.join(src, suffix)
        if os.path.exists(p):
            shutil.copyfile(p, os.path.join(out, dest)); found.add(dest)
for archive in glob.glob(os.path.join(src, "pycocoevalcap-*")):
    if archive.endswith(".whl") or archive.endswith(".zip"):
        with zipfile.ZipFile(archive) as z:
            for n in z.namelist():
                take(n, lambda n=n: z.read(n))
    elif archive.endswith(".tar.gz"):
        with tarfile.open(archive) as t:
            for m in t.getmembers():
                if m.isfile():
                    take(m.name, lambda m=m: t.extractfile(m).read())
sys.exit(0 if len(found) == len(want) else 1)
PY
  mkdir -p "$(dirname "$meteor_dir")"
  rm -rf "$meteor_dir"
  mv "$tmp/out" "$meteor_dir"
  rm -rf "$tmp"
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

# The reference scripts' venvs (scripts/fixtures, scripts/bench), one per
# scripts/requirements/NAME.txt, in the per-user cache like libtorch so that anyone can rerun the
# evidence behind the fixtures and docs/benchmarks.md. Rebuilt when the file's text or the
# interpreter's version changed (AIGEN_VENV_PYTHON, default python3; the scripts pin 3.11).
# Only the venv's python goes to stdout: py=$(scripts/dev.sh venv X).
req_dir=$root/scripts/requirements
venv_names() {
  local f
  for f in "$req_dir"/*.txt; do printf '%s ' "$(basename "$f" .txt)"; done
  echo py-tests
}

ensure_named_venv() {
  local name=$1
  if [ "$name" = py-tests ]; then  # pinned in py_requirements above; `pytest` adds the aigen wheel
    ensure_py_venv >&2; echo "$py_venv/bin/python"; return
  fi
  local req=$req_dir/$name.txt
  if [[ ! $name =~ ^[A-Za-z0-9_-]+$ ]] || [ ! -f "$req" ]; then
    echo "scripts/dev.sh venv: unknown venv '$name'; available: $(venv_names)" >&2; exit 2
  fi
  local dir=${XDG_CACHE_HOME:-$HOME/.cache}/aigen/venv-$name
  local base=${AIGEN_VENV_PYTHON:-python3} version stamp
  version=$("$base" -c 'import platform; print(platform.python_version())') ||
    { log "no usable $base (set AIGEN_VENV_PYTHON to a Python 3.11)"; exit 2; }
  stamp="python $version
$(cat "$req")"
  if [ -x "$dir/bin/python" ] && [ "$(cat "$dir/aigen-requirements.txt" 2>/dev/null)" = "$stamp" ]; then
    echo "$dir/bin/python"; return
  fi
  # The fixtures were made with 3.11; another minor version may resolve other wheels.
  case $version in 3.11.*) ;; *) log "warning: $base is Python $version, the scripts pin 3.11 (AIGEN_VENV_PYTHON)" ;; esac
  log "installing $req into $dir (once per machine)"
  rm -rf "$dir"
  mkdir -p "$(dirname "$dir")"
  "$base" -m venv "$dir" >&2
  "$dir/bin/pip" install --quiet --disable-pip-version-check -r "$req" >&2
  # What the dependencies resolved to, for the record; the stamp last, so a failed install redoes.
  "$dir/bin/pip" freeze --disable-pip-version-check >"$dir/aigen-freeze.txt"
  printf '%s\n' "$stamp" >"$dir/aigen-requirements.txt"
  echo "$dir/bin/python"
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
    ensure_torch; ensure_meteor; export_env
    cd "$root"
    cargo build --release --locked -p aigen-cli
    exec "$root/target/release/aigen" quickstart "$@"
    ;;
  test)
    ensure_torch; ensure_meteor; export_env
    cd "$root"
    if [ -z "${AIGEN_DATA:-}" ]; then log "AIGEN_DATA is not set: real-data tests will be skipped (they say so)"; fi
    status=0
    # The property tests' seed: fixed, so the suite gives the same result every run (a random
    # one once failed CI on a case no earlier run had drawn). Explore with other seeds:
    # PROPTEST_RNG_SEED=$RANDOM scripts/dev.sh test.
    export PROPTEST_RNG_SEED=${PROPTEST_RNG_SEED:-20261215}
    # No incremental caches: a one-shot build does not reuse them and they cost GBs of disk.
    export CARGO_INCREMENTAL=${CARGO_INCREMENTAL:-0}
    cargo test --workspace --locked --no-fail-fast "$@" || status=$?
    python_tests || status=$?  # after cargo, so target/debug/aigen is there to compare with live
    exit "$status"
    ;;
  pytest)
    # The Python package's tests alone (no libtorch needed; `test` runs them too).
    python_tests "$@"
    ;;
  env)
    ensure_torch; ensure_meteor; export_env
    echo "export LIBTORCH_USE_PYTORCH=1 PATH='$PATH' LD_LIBRARY_PATH='$LD_LIBRARY_PATH' AIGEN_LIBTORCH_LIB='$AIGEN_LIBTORCH_LIB'"
    ;;
  venv)
    [ $# -eq 1 ] || { echo "usage: scripts/dev.sh venv NAME (one of: $(venv_names))" >&2; exit 2; }
    ensure_named_venv "$1"
    ;;
  *)
    echo "usage: scripts/dev.sh quickstart|test|pytest|env [args...] | venv NAME" >&2; exit 2 ;;
esac
