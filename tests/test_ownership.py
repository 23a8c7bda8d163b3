"""Nothing intentnav did not write is ever deleted or overwritten; leftovers are cleaned."""

import os
import signal
import subprocess
import sys
import time

import pytest

from intentnav.cli import main
from intentnav.errors import ConfigError
from intentnav.io import MARKER, atomic_path, claim_folder, remove_owned, remove_stale_temporaries

DEAD_PID = 2**22 + 12345  # above Linux's pid_max default: never a live process


def _sim(tmp_path, out):
    args = ["simulate", "--bags", "3", "--minutes", "0.2", "--jobs", "1", "--width", "64", "--height", "48"]
    return main([*args, "--out", str(out)])


def test_dataset_build_never_deletes_its_inputs_or_foreign_folders(tmp_path, capsys, monkeypatch):
    p = tmp_path / "p"
    assert _sim(tmp_path, p / "bags") == 0
    (p / "notes.txt").write_text("mine")
    capsys.readouterr()
    before = sorted(x.name for x in (p / "bags").iterdir())
    build = ["dataset", "build", str(p / "bags"), "--split", "1", "1", "1"]
    # The bags' parent as the output (the reported data loss), and the bags' own folder.
    for out in (p, p / "bags"):
        assert main([*build, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "inside the output folder" in err
    # A foreign folder with other files, and "." (a traceback before).
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("precious")
    assert main([*build, "--out", str(foreign)]) == 2
    assert "not a dataset cache of intentnav's" in capsys.readouterr().err
    monkeypatch.chdir(foreign)
    assert main([*build, "--out", "."]) == 2
    assert sorted(x.name for x in (p / "bags").iterdir()) == before
    assert (p / "notes.txt").read_text() == "mine" and (foreign / "thesis.tex").read_text() == "precious"
    # Its own cache is replaced, and an interrupted build's leftover is cleaned.
    cache = tmp_path / "cache"
    assert main([*build, "--out", str(cache)]) == 0
    assert (cache / MARKER).is_file()
    stale = tmp_path / f".cache.tmp{DEAD_PID}"
    stale.mkdir()
    assert main([*build, "--out", str(cache)]) == 0
    assert not stale.exists()


def test_simulate_and_publish_refuse_foreign_folders(tmp_path, capsys):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "a.txt").write_text("keep")
    capsys.readouterr()
    assert _sim(tmp_path, foreign) == 2
    assert "was not written by intentnav" in capsys.readouterr().err
    from intentnav.report import publish

    with pytest.raises(ConfigError, match="refusing to replace"):
        publish(tmp_path, tmp_path / "r.json", foreign, tmp_path / "README.md")
    assert (foreign / "a.txt").read_text() == "keep"


def test_claim_and_remove_only_touch_owned_folders(tmp_path):
    mine = claim_folder(tmp_path / "mine")
    (mine / "x").write_text("1")
    assert claim_folder(mine) == mine  # marked: accepted again
    remove_owned(mine)
    assert not mine.exists()
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "y").write_text("2")
    with pytest.raises(ConfigError):
        claim_folder(theirs)
    with pytest.raises(ConfigError):
        remove_owned(theirs)
    assert (theirs / "y").read_text() == "2"
    (tmp_path / "afile").write_text("3")
    with pytest.raises(ConfigError, match="is a file"):
        claim_folder(tmp_path / "afile")


def test_stale_temporaries_of_dead_writers_are_removed(tmp_path):
    dead = tmp_path / f".best.tmp{DEAD_PID}.pt"
    live = tmp_path / f".best.tmp{os.getppid()}.pt"  # a running process: kept
    other = tmp_path / f".other.tmp{DEAD_PID}.pt"
    for p in (dead, live, other):
        p.write_text("half")
    with atomic_path(tmp_path / "best.pt") as tmp:
        tmp.write_text("whole")
    assert not dead.exists() and live.exists() and other.exists()
    assert remove_stale_temporaries(tmp_path, ".other.tmp") == [other]


@pytest.mark.parametrize(
    "run", ["with worker_pool(2) as pool:\n        pool.map(work, range(2))", "list(map_isolated(work, [0, 1], 2))"]
)
def test_workers_die_with_their_parent(tmp_path, run):
    """A SIGKILLed command leaves no worker behind (prctl PR_SET_PDEATHSIG)."""
    pids = tmp_path / "pids"
    script = f"""
import os, time
from intentnav.process import map_isolated, worker_pool

def work(_):
    with open({str(pids)!r}, "a") as f:
        f.write(f"{{os.getpid()}}\\n")
    time.sleep(60)

if __name__ == "__main__":
    {run}
"""
    (tmp_path / "parent.py").write_text(script)
    parent = subprocess.Popen([sys.executable, str(tmp_path / "parent.py")], cwd=tmp_path)
    for _ in range(300):
        if pids.exists() and len(pids.read_text().split()) == 2:
            break
        time.sleep(0.1)
    workers = [int(x) for x in pids.read_text().split()]
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    for _ in range(100):
        alive = [w for w in workers if os.path.exists(f"/proc/{w}") and "zombie" not in _state(w)]
        if not alive:
            break
        time.sleep(0.1)
    assert not alive, f"workers {alive} outlived their parent"


def _state(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/status") as f:
            return next(line for line in f if line.startswith("State:")).lower()
    except (OSError, StopIteration):
        return "zombie"


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MB tmpfs (root only; skipped where mounting is not allowed)."""
    folder = tmp_path / "disk"
    folder.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(folder)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    yield folder
    subprocess.run(["umount", str(folder)], check=False)


def test_a_full_disk_fails_early_and_keeps_earlier_outputs(small_disk):
    import numpy as np

    from intentnav.data.windows import WindowSet
    from intentnav.errors import OutputError
    from intentnav.io import write_json
    from intentnav.model.config import GanConfig
    from intentnav.model.training import train_run

    rng = np.random.default_rng(0)
    w = np.cumsum(rng.normal(0, 1, (64, 16, 2)), axis=1)
    ws = WindowSet(w[:, :8], w[:, 8:], np.arange(64), 0.5)
    with pytest.raises(OutputError, match="MB free, training"):
        train_run(GanConfig(batch_size=16, k=2, steps=2, hidden_dim=256, mlp_dim=512), ws, ws, small_disk / "run")
    assert not (small_disk / "run" / "last.pt").exists()
    write_json({"v": 1}, small_disk / "result.json")
    with pytest.raises(OutputError, match="earlier outputs are intact"):
        write_json({"v": "x" * 2_000_000}, small_disk / "result.json")  # does not fit
    assert (small_disk / "result.json").read_text() == '{\n  "v": 1\n}\n'
    assert sorted(p.name for p in small_disk.iterdir()) == ["result.json", "run"]  # no temporary left
