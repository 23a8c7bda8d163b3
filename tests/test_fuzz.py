"""Generated inputs for every public entry point: each works with finite, in-range outputs or
raises the project's own one-line error (the small version of `intentnav benchmark fuzz`)."""

import hashlib
import json
import re
from pathlib import Path

import pytest

from intentnav.benchmarks.fuzz import KINDS, run_kind
from intentnav.errors import IntentNavError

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


def test_the_reported_hostile_checkpoints_run_nothing_in_any_command(tmp_path, capsys, eth_ucy_root):
    """The issue's three files (a bare pickle whose loading calls os.system, a torch.save
    archive whose history holds such an object, a real checkpoint with one added and its
    digest recomputed) through every command that loads a checkpoint: one line each, and the
    sentinel is never created."""
    import io as _io

    import torch

    from intentnav.benchmarks import hostile, payloads
    from intentnav.cli import main
    from intentnav.io import write_bytes
    from intentnav.io.checkpoint import load_checkpoint_file

    data = ["--data", str(eth_ucy_root), "--scene", "eth"]
    run = tmp_path / "run"
    assert main(["train", *data, "--model", "flow", "--out", str(run), "--steps", "2", "--val-every", "1"]) == 0
    sentinel = tmp_path / hostile.SENTINEL
    real = load_checkpoint_file(run / "last.pt")
    buf = _io.BytesIO()
    torch.save({"version": 1, "history": [payloads.Opens(sentinel)]}, buf)
    with_payload = {**real, "history": [*real["history"], {"x": payloads.Opens(sentinel)}]}
    buf2 = _io.BytesIO()
    torch.save(with_payload, buf2)
    files = {
        "bare": payloads.system_payload(sentinel),
        "archive": buf.getvalue(),
        "real, digest recomputed": payloads.framed(buf2.getvalue()),
    }
    bag = tmp_path / "drive.bag"
    bag.write_bytes(_small_bag(tmp_path))
    capsys.readouterr()
    for name, content in files.items():
        bad = run / "last.pt"
        bad.unlink()
        write_bytes(content, bad)  # inside a run folder of intentnav's, as a shared run would be
        ck = ["--checkpoint", str(bad)]
        for argv in (
            ["evaluate", *data, *ck, "--k", "3"],
            ["predict", *data, *ck, "--k", "3", "--out", str(tmp_path / "p.npz")],
            ["replay", str(bag), *ck],
            ["ros2", *ck],
            ["benchmark", "inference", *ck, "--results", str(tmp_path / "res"), "--data", str(eth_ucy_root)],
            ["train", *data, "--model", "flow", "--out", str(run), "--steps", "4", "--val-every", "1", "--resume"],
            ["checkpoint", "upgrade", str(bad)],
        ):
            code = main(argv)
            err = [x for x in capsys.readouterr().err.splitlines() if "%|" not in x and x.strip()]
            assert code == 2 and len(err) == 1 and err[0].startswith("intentnav: error:"), (name, argv[0], err)
            assert not sentinel.exists(), f"{name} through {argv[0]}: the payload ran"
    from intentnav.model.training import load_model

    for content in files.values():
        p = tmp_path / "x.pt"
        p.unlink(missing_ok=True)
        p.write_bytes(content)
        with pytest.raises(IntentNavError):
            load_model(p)
    assert not sentinel.exists()


def _small_bag(folder: Path) -> bytes:
    from intentnav.benchmarks.contract import small_bag

    return small_bag(folder / "bagwork")


def test_hostile_segmenter_weights_and_caches_run_nothing_in_any_command(tmp_path, capsys):
    """Segmenter weights with payloads through ``segment``, ``segmenter evaluate`` and ``replay``,
    and a cache whose arrays carry one through ``train``, ``segment`` and ``prior``: one line each,
    and nothing runs."""
    import io as _io

    import torch

    from intentnav.benchmarks import payloads
    from intentnav.cli import main
    from intentnav.data.bags.cache import BuildConfig, build_dataset
    from intentnav.io import write_bytes, write_json

    sentinel = tmp_path / "ran"
    bag = tmp_path / "drive.bag"
    bag.write_bytes(_small_bag(tmp_path))
    bags = []
    for i in range(3):
        b = tmp_path / f"b{i}.bag"
        b.write_bytes(bag.read_bytes())
        bags.append(b)
    cache = tmp_path / "cache"
    build_dataset(bags, cache, BuildConfig(obs_len=4, pred_len=4, split=(1, 1, 1)))
    buf = _io.BytesIO()
    torch.save({"format": "intentnav-segnet-2", "config": {}, "state": {"w": payloads.Opens(sentinel)}}, buf)
    weights = {
        "bare": payloads.open_payload(sentinel),
        "archive": buf.getvalue(),
        "framed": payloads.framed(buf.getvalue()),
    }
    capsys.readouterr()
    for name, content in weights.items():
        w = tmp_path / f"{name}.pt"
        w.write_bytes(content)
        for argv in (
            ["segment", "--data", str(cache), "--weights", str(w), "--out", str(tmp_path / "seg")],
            ["segmenter", "evaluate", "--data", str(cache), "--weights", str(w)],
            ["replay", str(bag), "--weights", str(w), "--backend", "builtin", "--checkpoint", str(w)],
        ):
            code = main(argv)
            err = [x for x in capsys.readouterr().err.splitlines() if "%|" not in x and x.strip()]
            assert code == 2 and len(err) == 1, (name, argv[0], err)
            assert not sentinel.exists(), f"{name} through {argv[0]}: the payload ran"
    # A cache whose train.npz holds an object array with a payload, its digest recomputed.
    meta = json.loads((cache / "meta.json").read_text())
    hostile = payloads.torch_zip({"past.npy": payloads.object_npy(sentinel)})
    (cache / "train.npz").unlink()
    write_bytes(hostile, cache / "train.npz")
    meta["sha256"]["train"] = hashlib.sha256(hostile).hexdigest()
    (cache / "meta.json").unlink()
    write_json(meta, cache / "meta.json")
    for argv in (
        ["train", "--dataset", "bags", "--data", str(cache), "--out", str(tmp_path / "run"), "--steps", "1"],
        ["prior", "--data", str(cache), "--out", str(tmp_path / "prior.npz")],
        ["segmenter", "train", "--data", str(cache), "--steps", "1", "--out", str(tmp_path / "segrun")],
    ):
        code = main(argv)
        err = [x for x in capsys.readouterr().err.splitlines() if "%|" not in x and x.strip()]
        assert code == 2 and len(err) == 1, (argv[0], err)
        assert not sentinel.exists()
