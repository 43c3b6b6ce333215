"""Shared fixtures: the reference implementation (pycocoevalcap 1.2, with java), aigen's
scorers, the real data (AIGEN_DATA, skipped loudly when unset) and the `aigen` binary when one
is built (AIGEN_BIN, else target/debug or target/release: the live comparison)."""

import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cases  # noqa: E402


def pytest_report_header(config):
    from importlib.metadata import version

    lines = [f"pycocoevalcap {version('pycocoevalcap')}, numpy {version('numpy')}, java {shutil.which('java')}"]
    lines.append(f"AIGEN_DATA={cases.data_dir() or 'unset: real-data tests SKIPPED'}")
    lines.append(f"aigen binary for live comparisons: {aigen_binary() or 'none: committed fixtures only'}")
    return lines


@pytest.fixture(scope="session")
def data():
    d = cases.data_dir()
    if d is None:
        warnings.warn("SKIPPED: AIGEN_DATA is not set, real-data tests do not run")
        pytest.skip("SKIPPED: AIGEN_DATA is not set (a directory laid out like ../shared/data)")
    return Path(d)


@pytest.fixture(scope="session")
def reference():
    """pycocoevalcap 1.2's scorers; its METEOR keeps one JVM for the session."""
    from importlib.metadata import version

    assert version("pycocoevalcap") == "1.2", "the tests pin pycocoevalcap==1.2"
    if shutil.which("java") is None:
        pytest.fail("java is needed by pycocoevalcap's tokenizer and METEOR (the reference)")
    from pycocoevalcap.bleu.bleu import Bleu
    from pycocoevalcap.cider.cider import Cider
    from pycocoevalcap.meteor.meteor import Meteor
    from pycocoevalcap.rouge.rouge import Rouge
    from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer

    return dict(PTBTokenizer=PTBTokenizer(), Bleu=Bleu(4), Meteor=Meteor(), Rouge=Rouge(), Cider=Cider())


@pytest.fixture(scope="session")
def ours():
    from aigen.coco import Bleu, Cider, Meteor, PTBTokenizer, Rouge

    return dict(PTBTokenizer=PTBTokenizer(), Bleu=Bleu(4), Meteor=Meteor(), Rouge=Rouge(), Cider=Cider())


def aigen_binary():
    """A runnable `aigen` (it links libtorch: dev.sh's environment), or None."""
    root = cases.ROOT / "target"
    candidates = [os.environ.get("AIGEN_BIN"), root / "debug" / "aigen", root / "release" / "aigen"]
    for c in candidates:
        if c and Path(c).is_file():
            try:
                subprocess.run([str(c), "--version"], check=True, capture_output=True, timeout=60)
                return str(c)
            except (OSError, subprocess.SubprocessError):
                continue
    return None


@pytest.fixture(scope="session")
def cli():
    """Runs the `aigen` binary with arguments, or None when there is none."""
    binary = aigen_binary()
    if binary is None:
        return None

    def run(*args):
        return subprocess.run([binary, *map(str, args)], check=True, capture_output=True, text=True)

    return run
