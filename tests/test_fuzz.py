"""Generated inputs for every public entry point: each works with finite, in-range outputs or
raises the project's own one-line error (the small version of `intentnav benchmark fuzz`)."""

import pytest

from intentnav.benchmarks.fuzz import KINDS, run_kind

CASES = {"bag": 60, "estimate": 150, "image": 150, "cli": 100}


@pytest.mark.parametrize("kind", KINDS)
def test_fuzz(kind, tmp_path):
    from intentnav.cli import build_parser, main

    result = run_kind(kind, CASES.get(kind, 300), tmp_path, seed=1, cli=(main, build_parser))
    assert result["cases"] >= 0.9 * CASES.get(kind, 300)  # hypothesis may stop early on small spaces
    assert result.get("ok", 0) + result.get("refused", 0) == result["cases"]
