"""Every `intentnav` command the README and docs/ show runs, with sizes cut down, so they cannot
rot. The heavy benchmarks (simulation, faults, fuzz, soak) are only parsed here: their small
versions run in their own tests."""

import json
import re
import shlex
from pathlib import Path

import pytest

from intentnav.cli import build_parser, main

README = Path(__file__).resolve().parents[1] / "README.md"
DOCS = sorted((README.parent / "docs").glob("*.md"))
SMALL = {  # appended to a command (after the subcommand words) to cut it down
    "train": ["--steps", "2", "--val-every", "1", "--batch-size", "16", "--k", "2", "--val-windows", "20"],
    "segmenter train": ["--steps", "2", "--every", "4", "--val-images", "2"],
    "segmenter evaluate": ["--limit", "4"],
    "benchmark eth-ucy": ["--steps", "2"],
    "replay": ["--rate", "0"],
}
# The node spins until stopped (tests/online/test_ros2.py runs it); the heavy benchmarks have
# small versions in their own tests.
PARSED_ONLY = (
    "benchmark eth-ucy-scene",  # its options ablation: minutes on zara1; tests/benchmarks runs eth's
    "benchmark simulation",
    "benchmark faults",
    "benchmark fuzz",
    "benchmark soak",
    "benchmark online",
    "benchmark scene-options",
    "ros2",
)
ETH_UCY = ("train", "evaluate", "predict", "quickstart", "benchmark")


def readme_commands() -> list[str]:
    """The `intentnav ...` lines of the bash blocks of the README and docs/, in order, comments
    removed."""
    readme = README.read_text()
    head, robot = readme.split("\n## On a robot\n", 1)
    docs = {p.name: p.read_text() for p in DOCS}
    # The order the manual reads in (and the commands build on each other): the README up to the
    # robot, the commands, the scene options, the robot, then the rest of docs/.
    first = [docs.pop("commands.md", ""), docs.pop("scene-options.md", "")]
    text = "\n".join([head, *first, robot, *docs.values()])
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    lines = [line.split("#", 1)[0].strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if line.startswith("intentnav ")]


def _words(argv: list[str]) -> str:
    return " ".join(a for a in argv[:2] if not a.startswith("-"))


def test_every_command_line_parses():
    parser = build_parser()
    commands = readme_commands()
    assert len(commands) >= 20
    for line in commands:
        parser.parse_args(shlex.split(line)[1:])  # exits (fails) on an unknown option


@pytest.mark.slow
def test_every_command_runs(monkeypatch, eth_ucy_root, quick_reproduce):
    # From the folder of the session's quick reproduce, which `reproduce --quick` then reuses
    # (tests/test_reproduce.py checks a fresh run).
    monkeypatch.chdir(quick_reproduce.parent.parent)
    for line in readme_commands():
        argv = shlex.split(line)[1:]
        words = _words(argv)
        if words in PARSED_ONLY:
            continue
        argv = argv + SMALL.get(words, [])
        if argv[0] == "simulate":  # 18 s drives of 64 x 48 images
            argv[argv.index("--minutes") + 1] = "0.3"
            argv += ["--width", "64", "--height", "48"]
        if argv[0] in ETH_UCY and "--dataset" not in argv and "--data" not in argv:
            argv += ["--data", str(eth_ucy_root)]
        assert main(argv) == 0, line
    # The ETH/UCY piece: intentnav's flow sees the window's other agents, and the table says so.
    record = json.loads(Path("benchmarks/results/eth_ucy/runs/flow_zara1_s0.json").read_text())
    assert record["config"]["neighbours"] == 4 and record["test"]["windows"] > 0
    assert "the 4 nearest other agents" in Path("benchmarks/results/eth_ucy.md").read_text()
    assert "| sgan-lr |" in Path("benchmarks/results/eth_ucy_ablation.md").read_text()
