"""Nothing intentnav did not write is ever deleted or overwritten (ownership by manifest);
its own interrupted leftovers are cleaned, and two commands never write one folder at once."""

import contextlib
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from intentnav.cli import main
from intentnav.errors import ConfigError, OutputError
from intentnav.io import (
    MARKER,
    atomic_path,
    claim_folder,
    foreign_files,
    release_locks,
    remove_file,
    remove_owned,
    write_json,
)

DEAD_PID = 2**22 + 12345  # above Linux's pid_max default: never a live process
SIM = ["simulate", "--bags", "3", "--minutes", "0.2", "--jobs", "1", "--width", "64", "--height", "48"]
SMALL = ["--steps", "2", "--val-every", "1", "--batch-size", "8", "--k", "3"]


def _snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (symlinks as their target) with its bytes' digest."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_symlink():
            out[rel] = "-> " + os.readlink(p)
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _refused(capsys, argv: list[str], says: str = "intentnav did not write") -> str:
    code = main(argv)
    err = [line for line in capsys.readouterr().err.strip().splitlines() if "%|" not in line]
    assert code == 2 and len(err) == 1 and err[0].startswith("intentnav: error:"), (argv, code, err)
    assert says in err[0], err[0]
    return err[0]


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """One output folder of each kind a command claims, written by intentnav itself."""
    base = tmp_path_factory.mktemp("owned")
    o = {k: base / k for k in ("bags", "cache", "run", "segmenter", "segment")}
    assert main([*SIM, "--out", str(o["bags"])]) == 0
    assert main(["dataset", "build", str(o["bags"]), "--split", "1", "1", "1", "--out", str(o["cache"])]) == 0
    data = ["--dataset", "bags", "--data", str(o["cache"])]
    assert main(["train", *data, "--model", "flow", "--out", str(o["run"]), *SMALL]) == 0
    seg = ["segmenter", "train", "--data", str(o["cache"]), "--steps", "2", "--every", "1"]
    assert main([*seg, "--out", str(o["segmenter"])]) == 0
    assert main(["segment", "--data", str(o["cache"]), "--backend", "oracle", "--out", str(o["segment"])]) == 0
    release_locks()
    return o


def _commands(o: dict[str, Path], out: Path) -> dict[str, list[str]]:
    """Every command that claims a folder, writing into ``out``."""
    data = ["--dataset", "bags", "--data", str(o["cache"])]
    return {
        "simulate": [*SIM, "--out", str(out)],
        "simulate --force": [*SIM, "--force", "--out", str(out)],
        "dataset build": ["dataset", "build", str(o["bags"]), "--split", "1", "1", "1", "--out", str(out)],
        "train": ["train", *data, "--model", "flow", "--out", str(out), *SMALL],
        "train --resume": ["train", *data, "--model", "flow", "--out", str(out), *SMALL, "--resume"],
        "segmenter train": ["segmenter", "train", "--data", str(o["cache"]), "--steps", "2", "--out", str(out)],
        "segment": ["segment", "--data", str(o["cache"]), "--backend", "oracle", "--out", str(out)],
        "reproduce": ["reproduce", "--quick", "--out", str(out)],
    }


@pytest.mark.slow
def test_a_user_file_in_any_claimed_folder_survives_every_command(outputs, tmp_path, capsys):
    """Every claimed folder, with a file of the user's placed in it, given as --out to every
    command that claims a folder (8 x 5 combinations, and through a symlink and ``x/../D``):
    each refuses with one line naming the file, and not a byte of the folder changes."""
    capsys.readouterr()
    for kind, folder in outputs.items():
        (folder / "thesis.tex").write_text("precious")
        before = _snapshot(folder)
        link = tmp_path / f"link_{kind}"
        link.symlink_to(folder)
        (folder.parent / "x").mkdir(exist_ok=True)
        dotted = folder.parent / "x" / ".." / kind
        for out in (folder, link, dotted):
            for name, argv in _commands(outputs, out).items():
                if name == "dataset build" and kind in ("bags",):
                    continue  # its input: refused as such (below)
                reads_cache = ("dataset build", "segment", "segmenter train", "train", "train --resume")
                if kind == "cache" and name in reads_cache:
                    continue  # the cache is their input
                line = _refused(capsys, argv, "")
                said = ("thesis.tex", "inside the output", "not a dataset cache")
                assert any(x in line for x in said), (name, line)
                assert _snapshot(folder) == before, (kind, name, out)
        (folder / "thesis.tex").unlink()
    # The cache as the output of the commands that read it: refused, untouched.
    cache = outputs["cache"]
    (cache / "thesis.tex").write_text("precious")
    before = _snapshot(cache)
    for argv in (
        ["dataset", "build", str(outputs["bags"]), "--split", "1", "1", "1", "--out", str(cache)],
        ["train", "--dataset", "bags", "--data", str(cache), "--model", "flow", "--out", str(cache), *SMALL],
        ["segment", "--data", str(cache), "--backend", "oracle", "--out", str(cache)],
    ):
        assert main(argv) == 2
        assert _snapshot(cache) == before
    (cache / "thesis.tex").unlink()
    capsys.readouterr()
    # Without the user's file, each folder is still its command's own: accepted again.
    assert main(["dataset", "build", str(outputs["bags"]), "--split", "1", "1", "1", "--out", str(cache)]) == 0


def test_the_reported_chain_keeps_every_user_file(tmp_path, capsys, eth_ucy_root):
    """``train --out D`` on a user folder holding a config.json (directly, by symlink, through
    ``x/../D``, and by quickstart), then ``dataset build --out D``: refused, nothing touched."""
    d = tmp_path / "D"
    d.mkdir()
    (d / "config.json").write_text('{"mine": true}')
    (d / "best.pt").write_text("my model")
    (tmp_path / "x").mkdir()
    (tmp_path / "link").symlink_to(d)
    before = _snapshot(d)
    data = ["--data", str(eth_ucy_root), "--scene", "eth"]
    for out in (d, tmp_path / "link", tmp_path / "x" / ".." / "D"):
        _refused(capsys, ["train", *data, "--out", str(out), *SMALL], "config.json")
        _refused(capsys, ["quickstart", "--data", str(eth_ucy_root), "--out", str(out)], "config.json")
    assert _snapshot(d) == before
    (d / "thesis.tex").write_text("precious")
    bags = tmp_path / "bags"
    assert main([*SIM, "--out", str(bags)]) == 0
    capsys.readouterr()
    _refused(capsys, ["dataset", "build", str(bags), "--split", "1", "1", "1", "--out", str(d)], "not a dataset cache")
    assert (d / "thesis.tex").read_text() == "precious" and (d / "config.json").read_text() == '{"mine": true}'


@pytest.mark.slow
def test_outputs_recognised_by_their_names_are_not_claimed(tmp_path, capsys):
    """A user folder holding meta.json and train.npz, a hand-made marker, user files named like
    intentnav's temporaries, a user bag named drive_00.bag: none is taken or touched."""
    bags = tmp_path / "bags"
    assert main([*SIM, "--out", str(bags)]) == 0
    build = ["dataset", "build", str(bags), "--split", "1", "1", "1", "--out"]
    looks = tmp_path / "looks"
    looks.mkdir()
    (looks / "meta.json").write_text("{}")
    (looks / "train.npz").write_bytes(b"mine")
    capsys.readouterr()
    _refused(capsys, [*build, str(looks)], "not a dataset cache")
    marked = tmp_path / "marked"
    marked.mkdir()
    (marked / MARKER).touch()  # a marker without a manifest grants nothing
    (marked / "notes.txt").write_text("mine")
    _refused(capsys, [*build, str(marked)], "not a dataset cache")
    with pytest.raises(ConfigError, match="not a manifest"):
        claim_folder(marked)
    with pytest.raises(ConfigError):
        remove_owned(marked)
    forged = tmp_path / "forged"
    forged.mkdir()
    forged_manifest = {"format": "intentnav-manifest", "version": 1, "files": {"../x": [1, 1, "a"]}}
    (forged / MARKER).write_text(json.dumps(forged_manifest))
    (forged / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError):
        claim_folder(forged)
    # Names of temporaries: P/.cache.tmp999999/ beside --out P/cache, and a run folder's file.
    p = tmp_path / "P"
    p.mkdir()
    stale_like = p / f".cache.tmp{DEAD_PID}"
    stale_like.mkdir()
    (stale_like / "data.txt").write_text("mine")
    assert main([*build, str(p / "cache")]) == 0
    assert (stale_like / "data.txt").read_text() == "mine"
    run = tmp_path / "run"
    data = ["--dataset", "bags", "--data", str(p / "cache")]
    assert main(["train", *data, "--model", "flow", "--out", str(run), *SMALL]) == 0
    (run / f".best.tmp{DEAD_PID}notes.txt").write_text("mine")
    capsys.readouterr()
    _refused(capsys, ["train", *data, "--model", "flow", "--out", str(run), *SMALL, "--resume"], "notes.txt")
    assert (run / f".best.tmp{DEAD_PID}notes.txt").read_text() == "mine"
    # A user's bag (or any file) where simulate writes: refused with and without --force.
    sim_out = tmp_path / "sim"
    sim_out.mkdir()
    (sim_out / "drive_00.bag").write_text("my notes, not a bag")
    _refused(capsys, [*SIM, "--out", str(sim_out)], "drive_00.bag")
    _refused(capsys, [*SIM, "--force", "--out", str(sim_out)], "drive_00.bag")
    assert (sim_out / "drive_00.bag").read_text() == "my notes, not a bag"
    # A ROS 2 bag's data file carries its own name, not a temporary's.
    mcap = tmp_path / "mcap"
    assert main([*SIM[:2], "1", *SIM[3:], "--storage", "mcap", "--out", str(mcap)]) == 0
    assert sorted(p.name for p in (mcap / "drive_00").iterdir()) == ["drive_00.mcap", "metadata.yaml"]


def test_an_edited_output_is_foreign_and_a_stale_temporary_is_removed(tmp_path):
    mine = claim_folder(tmp_path / "mine")
    write_json({"a": 1}, mine / "x.json")
    assert foreign_files(mine) == []
    (mine / "x.json").write_text('{"a": 2}')  # the user edited it: now theirs
    assert foreign_files(mine) == ["x.json"]
    with pytest.raises(OutputError, match="was not written by intentnav"):
        write_json({"a": 3}, mine / "x.json")
    with pytest.raises(OutputError, match="was not written by intentnav"):
        remove_file(mine / "x.json")
    with pytest.raises(ConfigError, match="x.json"):
        remove_owned(mine)
    assert (mine / "x.json").read_text() == '{"a": 2}'
    # A temporary named in the manifest whose writer is dead is removed; one of a live writer stays.
    (mine / "x.json").unlink()
    man = json.loads((mine / MARKER).read_text())
    live = os.getppid()
    man["temporaries"] = {f".y.intentnav-tmp-{DEAD_PID}-00.pt": DEAD_PID, f".z.intentnav-tmp-{live}-00.pt": live}
    (mine / MARKER).write_text(json.dumps(man))
    for name in man["temporaries"]:
        (mine / name).write_text("half")
    release_locks()
    claim_folder(mine)
    assert not (mine / f".y.intentnav-tmp-{DEAD_PID}-00.pt").exists()
    assert (mine / f".z.intentnav-tmp-{os.getppid()}-00.pt").exists()
    # A file of the same temporary form that no manifest names is the user's.
    (mine / f".w.intentnav-tmp-{DEAD_PID}-00.pt").write_text("mine")
    with atomic_path(mine / "w.pt") as tmp:
        tmp.write_text("whole")
    assert (mine / f".w.intentnav-tmp-{DEAD_PID}-00.pt").read_text() == "mine"
    release_locks()


def test_symlinks_inside_an_owned_folder_are_foreign_and_never_followed(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "precious.txt").write_text("mine")
    mine = claim_folder(tmp_path / "mine")
    write_json({}, mine / "a.json")
    (mine / "link").symlink_to(outside)
    (mine / "flink").symlink_to(outside / "precious.txt")
    assert foreign_files(mine) == ["flink", "link"]
    with pytest.raises(ConfigError):
        remove_owned(mine)
    assert (outside / "precious.txt").read_text() == "mine"
    release_locks()


@pytest.mark.slow
def test_single_output_files_of_the_user_need_force(tmp_path, capsys, eth_ucy_root):
    ckpt_run = tmp_path / "run"
    data = ["--data", str(eth_ucy_root), "--scene", "eth"]
    assert main(["train", *data, "--out", str(ckpt_run), "--model", "flow", *SMALL]) == 0
    ckpt = str(ckpt_run / "best.pt")
    mine = tmp_path / "mine.json"
    mine.write_text("my results")
    capsys.readouterr()
    _refused(capsys, ["evaluate", *data, "--checkpoint", ckpt, "--k", "3", "--json", str(mine)], "--force")
    _refused(capsys, ["predict", *data, "--checkpoint", ckpt, "--k", "3", "--out", str(mine)], "--force")
    assert mine.read_text() == "my results"
    assert main(["evaluate", *data, "--checkpoint", ckpt, "--k", "3", "--json", str(mine), "--force"]) == 0
    assert "ade" in mine.read_text().lower()
    # Written by intentnav: replaced without --force.
    assert main(["evaluate", *data, "--checkpoint", ckpt, "--k", "3", "--json", str(mine)]) == 0


_HOLD = """
import sys, time
from intentnav.io import claim_folder
claim_folder(sys.argv[1], "run")
print("claimed", flush=True)
time.sleep(60)
"""


def test_two_commands_never_write_one_folder_at_once(tmp_path, capsys, eth_ucy_root):
    run = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(run)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "claimed"
        data = ["--data", str(eth_ucy_root), "--scene", "eth"]
        _refused(capsys, ["train", *data, "--out", str(run), "--model", "flow", *SMALL], f"pid {holder.pid}")
        with pytest.raises(ConfigError, match="another intentnav command"):
            remove_owned(run)
    finally:
        holder.kill()
        holder.wait()
    assert main(["train", *data, "--out", str(run), "--model", "flow", *SMALL]) == 0  # the lock died with it


@pytest.mark.slow
def test_two_trainings_started_together_leave_one_complete_run(tmp_path, eth_ucy_root):
    """The reported race: seeds 1 and 2 into one --out at once. One wins; the other says so."""
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "intentnav", "train", "--data", str(eth_ucy_root), "--scene", "eth"]
    cmd += ["--out", str(run), "--model", "flow", "--steps", "30", "--val-every", "10", "--batch-size", "8"]
    procs = [subprocess.Popen([*cmd, "--seed", s], stderr=subprocess.PIPE, text=True) for s in ("1", "2")]
    results = [(p.wait(timeout=600), p.stderr.read() if p.stderr else "") for p in procs]
    codes = sorted(c for c, _ in results)
    assert codes == [0, 2], results
    loser = next(err for c, err in results if c == 2)
    assert "another intentnav command" in loser or "exists: pass --resume" in loser, loser
    seed = json.loads((run / "config.json").read_text())["seed"]
    winner = next(i for i, (c, _) in enumerate(results) if c == 0)
    assert seed == (1, 2)[winner]


def test_claim_and_remove_only_touch_owned_folders(tmp_path):
    mine = claim_folder(tmp_path / "mine")
    write_json({"x": 1}, mine / "x.json")
    assert claim_folder(mine) == mine  # its own: accepted again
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
    release_locks()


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
    release_locks()  # the run folder's lock, held open on the tmpfs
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
    assert sorted(p.name for p in small_disk.iterdir()) == [".intentnav", "result.json", "run"]  # no temporary


def test_publishing_replaces_only_its_own_report(tmp_path):
    from intentnav.report import publish

    report = tmp_path / "run" / "report"
    write_json({"x": 1}, report / "report.md")
    write_json({"models": {}}, tmp_path / "run" / "results.json")
    readme = tmp_path / "README.md"
    readme.write_text("intro\n")
    dest = tmp_path / "published"
    with contextlib.suppress(KeyError, TypeError):  # the README block needs a real run's results; copied first
        publish(report, tmp_path / "run" / "results.json", dest, readme)
    assert (dest / "report.md").is_file() and (dest / "results.json").is_file()
    (dest / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="notes.txt"):
        publish(report, tmp_path / "run" / "results.json", dest, readme)
    assert (dest / "notes.txt").read_text() == "mine"
