from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from intentnav.io import release_locks

REPO = Path(__file__).resolve().parents[1]


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--eth-ucy",
        default=os.environ.get("INTENTNAV_ETH_UCY", str(REPO.parent / "shared" / "data" / "eth_ucy")),
        help="ETH/UCY root (default ../shared/data/eth_ucy beside the repository)",
    )


@pytest.fixture(scope="session")
def eth_ucy_root(request: pytest.FixtureRequest) -> Path:
    root = Path(request.config.getoption("--eth-ucy"))
    if not (root / "eth").is_dir():
        why = f"ETH/UCY data not found at {root}; pass --eth-ucy"
        if os.environ.get("INTENTNAV_REQUIRE_DATA") == "1":  # CI: missing data is a failure
            pytest.fail(why)
        pytest.skip(why)
    return root


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    torch.set_num_threads(1)
    yield
    release_locks()  # what a test claimed in this process, as the CLI does at a command's end


@pytest.fixture(scope="session")
def quick_reproduce(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One `intentnav reproduce --quick` run shared by the tests that need its outputs. It sits
    at ``runs/reproduce-quick`` (the command's default --out) under a session folder, so the
    README's own ``intentnav reproduce --quick``, run from that folder, reuses it."""
    from intentnav.cli import main

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("session") / "runs" / "reproduce-quick"
    assert main(["reproduce", "--quick", "--out", str(out), "--jobs", "2"]) == 0
    return out
