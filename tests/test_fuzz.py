"""Generated inputs for every public entry point: each works with finite, in-range outputs or
raises the project's own one-line error (the small version of `intentnav benchmark fuzz`)."""

import re
from pathlib import Path

import pytest

from intentnav.benchmarks.fuzz import KINDS, run_kind

CASES = {"bag": 60, "estimate": 150, "image": 150, "cli": 100, "checkpoint": 200, "segmenter_weights": 100}


@pytest.mark.parametrize("kind", KINDS)
def test_fuzz(kind, tmp_path):
    from intentnav.cli import build_parser, main

    result = run_kind(kind, CASES.get(kind, 300), tmp_path, seed=1, cli=(main, build_parser))
    assert result["cases"] >= 0.9 * CASES.get(kind, 300)  # hypothesis may stop early on small spaces
    assert result.get("ok", 0) + result.get("refused", 0) == result["cases"]


SRC = Path(__file__).resolve().parents[1] / "src" / "intentnav"
# What could turn a file into code, and the one place allowed to read checkpoints.
FORBIDDEN = (
    (re.compile(r"^\s*(import pickle|from pickle |import cPickle|import dill|import marshal)", re.M), None),
    (re.compile(r"\bpickle\.loads?\("), None),
    (re.compile(r"allow_pickle\s*=\s*True"), None),
    (re.compile(r"weights_only\s*=\s*False"), None),
    (re.compile(r"\byaml\.(load|unsafe_load|full_load)\("), None),
    (re.compile(r"\btorch\.load\("), "io/checkpoint.py"),
    (re.compile(r"\bnp\.load\("), "io/arrays.py"),
)


def test_nothing_in_src_unpickles():
    """Every torch.load is io.checkpoint's (weights_only, after the byte digest), every np.load
    io.arrays' (no pickles, headers checked); nothing else can turn a file into code."""
    found = []
    for path in SRC.rglob("*.py"):
        text = path.read_text()
        rel = path.relative_to(SRC).as_posix()
        for pattern, allowed in FORBIDDEN:
            for m in pattern.finditer(text):
                if allowed != rel:
                    found.append(f"{rel}:{text[: m.start()].count(chr(10)) + 1}: {m.group(0).strip()}")
    assert not found, found
    assert "weights_only=True" in (SRC / "io" / "checkpoint.py").read_text()
    assert "allow_pickle=False" in (SRC / "io" / "arrays.py").read_text()
