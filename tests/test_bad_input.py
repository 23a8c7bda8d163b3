"""Bad input from the command line gets one line on stderr and exit status 2, before any work."""

import numpy as np
import pytest
import torch

from intentnav.cli import main
from intentnav.io.checkpoint import load_checkpoint_file, save_checkpoint


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, eth_ucy_root):
    run = tmp_path_factory.mktemp("run")
    small = ["--steps", "1", "--val-every", "1", "--batch-size", "16", "--k", "2", "--val-windows", "20"]
    assert main(["train", "--data", str(eth_ucy_root), "--scene", "eth", "--out", str(run), *small]) == 0
    return run / "best.pt"


def _one_line_error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, (argv, code, err)
    assert len(err) >= 1 and err[-1].startswith("intentnav: error:"), (argv, err)
    assert not any("Traceback" in line for line in err), (argv, err)
    return err[-1]


def _main_exit(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors exit
        return exc.code


@pytest.mark.parametrize(
    "argv, says",
    [
        (["evaluate", "--checkpoint", "x.pt", "--k", "0"], "--k"),
        (["evaluate", "--checkpoint", "x.pt", "--k", "-3"], "--k"),
        (["evaluate", "--checkpoint", "x.pt", "--k", "1000000"], "--k"),
        (["evaluate", "--checkpoint", "x.pt", "--seed", "-1"], "--seed"),
        (["train", "--model", "gan", "--out", "r", "--clip", "-1"], "clip"),
        (["train", "--model", "gan", "--out", "r", "--d-steps", "0"], "d_steps"),
        (["train", "--out", "r", "--threads", "0"], "--threads"),
        (["train", "--out", "r", "--device", "cuda"], "CUDA"),
        (["train", "--out", "r", "--device", "bogus"], "not a torch device"),
        (["simulate", "--width", "0"], "width"),
        (["simulate", "--hfov-deg", "0"], "hfov_deg"),
        (["simulate", "--hfov-deg", "180"], "hfov_deg"),
        (["simulate", "--bags", "-2"], "--bags"),
        (["simulate", "--minutes", "nan"], "minutes"),
        (["segmenter", "train", "--data", "d", "--lr", "-1"], "lr"),
    ],
)
def test_cli_options_out_of_range(tmp_path, capsys, monkeypatch, argv, says):
    monkeypatch.chdir(tmp_path)
    code = _main_exit(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("intentnav: error:") and says in err[0], err
    assert not any(tmp_path.iterdir()), "nothing may be written before the options are checked"


def test_bad_files_are_one_line_errors(tmp_path, capsys, checkpoint, eth_ucy_root):
    data = ["--data", str(eth_ucy_root), "--scene", "eth"]
    # Checkpoints: truncated, random bytes, missing the generator, config not matching weights.
    blob = checkpoint.read_bytes()
    bad = tmp_path / "bad.pt"
    for content in (blob[: len(blob) // 2], b"", np.random.default_rng(0).bytes(1000)):
        bad.write_bytes(content)
        assert "checkpoint" in _one_line_error(capsys, ["evaluate", *data, "--checkpoint", str(bad)])
    ckpt = load_checkpoint_file(checkpoint)  # intact files whose content is wrong: checked after the digest
    bad.unlink()  # the test's own file: intentnav does not overwrite it
    save_checkpoint({k: v for k, v in ckpt.items() if k != "generator"}, bad)
    assert "holds no model weights" in _one_line_error(capsys, ["evaluate", *data, "--checkpoint", str(bad)])
    ckpt["config"] = {**ckpt["config"], "hidden_dim": 64}
    save_checkpoint(ckpt, bad)
    assert "weights" in _one_line_error(capsys, ["evaluate", *data, "--checkpoint", str(bad)])
    # Outputs under a file, a folder, or where nothing can be written: refused before the work
    # (nothing is evaluated, so nothing but the error is printed).
    (tmp_path / "afile").write_text("x")
    for out in (tmp_path / "afile" / "e.json", tmp_path, "/proc/intentnav/e.json"):
        assert main(["evaluate", *data, "--checkpoint", str(checkpoint), "--json", str(out)]) == 2
        printed = capsys.readouterr()
        assert printed.out == "" and printed.err.count("\n") == 1, printed
        assert "cannot write there" in printed.err or "is a folder" in printed.err
    assert "is a folder" in _one_line_error(capsys, ["predict", *data, "--checkpoint", str(checkpoint), "--out", "."])
    # Dataset caches: empty, truncated or with the wrong keys.
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "meta.json").write_text('{"version": 1, "config": {"dt": 0.5, "obs_len": 8, "pred_len": 8}}')
    for content in (b"", b"PK\x03\x04junk"):
        (cache / "train.npz").write_bytes(content)
        assert "rebuild" in _one_line_error(
            capsys, ["train", "--dataset", "bags", "--data", str(cache), "--out", str(tmp_path / "r")]
        )
    np.savez(cache / "train.npz", wrong=np.zeros(3))
    assert "rebuild" in _one_line_error(
        capsys, ["train", "--dataset", "bags", "--data", str(cache), "--out", str(tmp_path / "r")]
    )


def test_a_library_message_over_many_lines_is_printed_as_one(capsys, monkeypatch):
    from intentnav.cli import app as cli
    from intentnav.errors import DataError, one_line

    assert one_line("Could not parse:\n'MSG: x'\n28\n") == "Could not parse: 'MSG: x' 28"

    def broken(args):
        raise DataError("bag.bag: cannot read the bag (AnyReaderError: Could not parse:\nMSG: tf2\n28)")

    parser = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_func(parser(), broken))
    assert cli.main(["dataset", "build", "x.bag"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Could not parse: MSG: tf2 28" in err


def _with_func(parser, func):
    sub = next(a for a in parser._actions if a.dest == "command").choices["dataset"]
    build = next(a for a in sub._actions if a.dest == "dataset_command").choices["build"]
    build.set_defaults(func=func)
    return parser


def test_an_older_checkpoint_is_refused_then_upgraded_without_running_code(tmp_path, capsys, checkpoint):
    """A version-1 file (a bare torch.save with its content digest inside) gets one line naming
    the upgrade; the upgrade reads it with weights_only, checks that digest and rewrites it; one
    without a digest, or with a payload, is refused and nothing runs."""
    from intentnav.benchmarks import payloads
    from intentnav.io.checkpoint import legacy_digest
    from intentnav.model.training import load_model

    content = load_checkpoint_file(checkpoint)
    old = tmp_path / "old.pt"
    torch.save({**content, "sha256": legacy_digest(content)}, old)
    code = main(["evaluate", "--checkpoint", str(old)])
    err = capsys.readouterr().err
    assert code == 2 and "intentnav checkpoint upgrade" in err and err.count("\n") == 1
    assert main(["checkpoint", "upgrade", str(old)]) == 0
    assert "digest verified" in capsys.readouterr().out
    assert load_model(old).kind == load_model(checkpoint).kind
    bare = tmp_path / "bare.pt"
    torch.save(content, bare)  # no digest: cannot be verified
    assert main(["checkpoint", "upgrade", str(bare)]) == 2
    assert "no content digest" in capsys.readouterr().err
    sentinel = tmp_path / "ran"
    hostile = tmp_path / "hostile.pt"
    torch.save({**content, "history": [payloads.Opens(sentinel)], "sha256": "x"}, hostile)
    assert main(["checkpoint", "upgrade", str(hostile)]) == 2
    capsys.readouterr()
    assert not sentinel.exists()
