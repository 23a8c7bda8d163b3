import json
import re
import subprocess
import sys

import numpy as np
import pytest

from intentnav.cli import main
from intentnav.data.bags.cache import BagDataset
from intentnav.model.config import GanConfig
from intentnav.scene.segment import segment_chunks
from intentnav.scene.segmenters import OracleSegmenter


def test_train_evaluate_predict_smoke(tmp_path, eth_ucy_root, capsys):
    run = tmp_path / "run"
    common = ["--data", str(eth_ucy_root), "--scene", "eth"]
    small = ["--val-every", "2", "--batch-size", "32", "--k", "4", "--val-windows", "50"]
    rc = main(["train", "--model", "gan", *common, "--out", str(run), "--steps", "4", *small])
    assert rc == 0
    assert (run / "best.pt").exists() and (run / "last.pt").exists()
    # Training again into the same folder without --resume is refused, not overwritten.
    assert main(["train", "--model", "gan", *common, "--out", str(run), "--steps", "4"]) == 2
    assert "pass --resume" in capsys.readouterr().err
    # Resume to more steps.
    assert main(["train", "--model", "gan", *common, "--out", str(run), "--steps", "6", *small, "--resume"]) == 0

    out = tmp_path / "eval.json"
    assert (
        main(
            [
                "evaluate",
                *common,
                "--checkpoint",
                str(run / "best.pt"),
                "--k",
                "5",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "min_5_joint_window" in text and "70 groups" in text
    result = json.loads(out.read_text())
    assert result["windows"] == 181 and len(result["curve"]["k"]) == 5
    assert result["metrics"]["min_k_per_agent"]["ade"] <= result["metrics"]["random"]["ade"]

    npz = tmp_path / "pred.npz"
    assert (
        main(
            [
                "predict",
                *common,
                "--checkpoint",
                str(run / "best.pt"),
                "--k",
                "3",
                "--out",
                str(npz),
            ]
        )
        == 0
    )
    with np.load(npz) as d:
        assert d["samples"].shape == (181, 3, 12, 2) and d["past"].shape == (181, 8, 2)
        assert d["future"].shape == (181, 12, 2) and d["group"].shape == (181,)
        assert float(d["dt"]) == pytest.approx(0.4)


def test_bad_input_is_one_line_error(tmp_path, capsys):
    assert main(["evaluate", "--checkpoint", str(tmp_path / "nope.pt")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("intentnav: error:") and "no such checkpoint" in err
    assert len(err.splitlines()) == 1
    assert main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert main(["benchmark", "scene-options", "--models", "sgan", "--reproduce-out", str(tmp_path)]) == 2
    assert "one of reproduce's models" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:  # argparse's own refusal
        main(["benchmark", "eth-ucy", "--seeds", "-1", "--merge-only"])
    # whole bounds in full
    assert stop.value.code == 2 and "-1 is outside 0 to 9223372036854775807" in capsys.readouterr().err


def test_module_entry_point():
    out = subprocess.run([sys.executable, "-m", "intentnav", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("intentnav ")


@pytest.mark.slow
def test_simulate_build_train_on_bags(tmp_path, capsys):
    bags = tmp_path / "bags"
    sim = ["simulate", "--bags", "3", "--minutes", "0.3", "--jobs", "1", "--width", "64", "--height", "48", "--out"]
    assert main([*sim, str(bags)]) == 0
    assert sorted(p.name for p in bags.glob("*.bag")) == [f"drive_0{i}.bag" for i in range(3)]
    cache = tmp_path / "cache"
    assert main(["dataset", "build", str(bags), "--split", "1", "1", "1", "--out", str(cache)]) == 0
    out = capsys.readouterr().out
    assert "test: 21 windows from 1 bags" in out and "constant velocity" in out
    data = ["--dataset", "bags", "--data", str(cache)]
    run = tmp_path / "run"
    small = ["--steps", "2", "--val-every", "1", "--batch-size", "8", "--k", "3"]
    assert main(["train", *data, "--out", str(run), *small]) == 0
    assert main(["evaluate", *data, "--checkpoint", str(run / "best.pt"), "--k", "3"]) == 0
    assert "8 -> 8 steps of 0.5 s" in capsys.readouterr().out
    # reproduce's GAN: the replica with the adopted departures, 200 epochs of the training windows
    gan, paper = tmp_path / "gan", ["--model", "gan", "--gan-preset", "paper", "--k", "3", "--batch-size", "16"]
    assert main(["train", *data, *paper, "--out", str(gan)]) == 0
    windows = int(re.search(r"(\d+) train windows", capsys.readouterr().out).group(1))  # type: ignore[union-attr]
    expected = GanConfig.paper(k=3, batch_size=16, steps=round(200 * windows / 16))
    assert json.loads((gan / "config.json").read_text()) == expected.to_dict()
    seg = tmp_path / "seg"
    assert main(["segmenter", "train", "--data", str(cache), "--out", str(seg), "--steps", "2", "--every", "1"]) == 0
    assert (seg / "best.pt").is_file() and (seg / "best.onnx").is_file()
    report = tmp_path / "seg.json"
    assert (
        main(["segmenter", "evaluate", "--data", str(cache), "--weights", str(seg / "best.pt"), "--json", str(report)])
        == 0
    )
    result = json.loads(report.read_text())
    assert 0 <= result["miou"] <= 1 and result["split"] == "test"
    assert result["training"]["step"] == 2 and result["training"]["train_config"]["steps"] == 2
    # An image index past the split is refused before any image is segmented.
    assert main(["segment", "--data", str(cache), "--figure", "1000000", "--out", str(tmp_path / "s")]) == 2
    assert "the test split has 36 images" in capsys.readouterr().err.splitlines()[-1] and not (tmp_path / "s").exists()
    # Segmenting resumes from the chunks on disk (here an interrupted run's one chunk).
    oracle = ["segment", "--data", str(cache), "--backend", "oracle", "--out"]
    assert main([*oracle, str(tmp_path / "o1")]) == 0
    segment_chunks(BagDataset(cache), "test", OracleSegmenter(), tmp_path / "o2", oracle=True)
    assert main([*oracle, str(tmp_path / "o2")]) == 0
    assert np.array_equal(np.load(tmp_path / "o1" / "trav_test.npy"), np.load(tmp_path / "o2" / "trav_test.npy"))
    assert "36/36" in capsys.readouterr().err
    # A cache built for 8 + 8 refuses other lengths instead of silently mismatching.
    assert main(["train", *data, "--out", str(tmp_path / "r2"), "--pred-len", "12"]) == 2
    assert "the cache has pred_len = 8" in capsys.readouterr().err


def test_config_flags_are_generated_with_help():
    """Every field of the configs the CLI exposes is a flag whose help is the field's comment."""
    import dataclasses
    import typing

    from intentnav.cli import build_parser, field_comments
    from intentnav.data.bags.cache import BuildConfig
    from intentnav.model.config import GanConfig
    from intentnav.scene.training import SegTrainConfig
    from intentnav.sim.recorder import RecordConfig
    from intentnav.sim.renderer import CameraConfig

    for cls in (GanConfig, SegTrainConfig, RecordConfig, CameraConfig, BuildConfig):
        comments, hints = field_comments(cls), typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if not dataclasses.is_dataclass(hints[f.name]):  # nested configs are not flags
                assert comments.get(f.name), f"{cls.__name__}.{f.name} has no comment"
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices
    simulate = sub["simulate"].format_help()
    assert "--hfov-deg" in simulate and "horizontal field of view" in simulate
    assert "{jpeg,png}" in simulate and "--no-compressed" in simulate
    train = sub["train"].format_help()
    assert "generator Adam learning rate (default 0.0005; 1e-09 to 1)" in " ".join(train.split())
    assert "training steps (default 4000; 1 to 10000000); flow: default 30000" in " ".join(train.split())
    assert "--ode-steps" in train and "--model {gan,flow}" in train
    seg = next(a for a in sub["segmenter"]._actions if a.dest == "segmenter_command").choices["train"]
    assert "--traversable-weight" in seg.format_help() and "--crop" in seg.format_help()


@pytest.mark.slow
def test_quickstart_trains_and_evaluates(tmp_path, eth_ucy_root, capsys):
    out = tmp_path / "qs"
    small = ["--steps", "2", "--val-every", "1", "--batch-size", "32", "--k", "3", "--val-windows", "50"]
    assert main(["quickstart", "--data", str(eth_ucy_root), "--scene", "eth", "--out", str(out), *small]) == 0
    result = json.loads((out / "evaluation.json").read_text())
    assert result["windows"] == 181 and result["k"] == 20
    assert main(["quickstart", "--data", str(eth_ucy_root), "--scene", "eth", "--out", str(out), *small]) == 0


def test_dataset_build_takes_a_ros2_bag_folder(tmp_path, capsys):
    sim = ["simulate", "--bags", "3", "--minutes", "0.3", "--jobs", "1", "--width", "64", "--height", "48"]
    assert main([*sim, "--storage", "mcap", "--out", str(tmp_path / "bags")]) == 0
    bags = sorted((tmp_path / "bags").glob("drive_*"))
    assert all((b / "metadata.yaml").is_file() for b in bags)
    assert main(["dataset", "build", *map(str, bags), "--split", "1", "1", "1", "--out", str(tmp_path / "c")]) == 0
    assert "test: 21 windows from 1 bags" in capsys.readouterr().out


def test_train_and_evaluate_the_flow(tmp_path, eth_ucy_root, capsys):
    run = tmp_path / "flow"
    common = ["--data", str(eth_ucy_root), "--scene", "eth"]
    small = ["--steps", "4", "--val-every", "2", "--batch-size", "32", "--k", "4", "--val-windows", "50"]
    assert main(["train", "--model", "flow", *common, "--out", str(run), *small, "--hidden-dim", "16"]) == 0
    assert json.loads((run / "config.json").read_text())["hidden_dim"] == 16
    capsys.readouterr()
    out = tmp_path / "eval.json"
    assert main(["evaluate", *common, "--checkpoint", str(run / "best.pt"), "--k", "5", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "model: flow" in text and "noisy cv ADE/FDE" in text and "KDE NLL" in text
    result = json.loads(out.read_text())
    assert result["model"] == "flow" and result["calibration"]["samples"] == 1000
    assert result["baselines"]["noisy_cv"]["fitted_on"] == "eth_ucy/eth/val"
    # An option of the other model is refused before any work.
    assert main(["train", "--model", "flow", *common, "--out", str(tmp_path / "x"), "--g-lr", "1e-3"]) == 2
    assert "--g-lr is an option of --model gan" in capsys.readouterr().err
    assert main(["train", "--model", "flow", *common, "--out", str(tmp_path / "x"), "--gan-preset", "paper"]) == 2
    assert "--gan-preset is an option of --model gan" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    # The flow's schedule spans its steps: resuming with others is a one-line error.
    assert (
        main(
            [
                "train",
                "--model",
                "flow",
                *common,
                "--out",
                str(run),
                *small,
                "--hidden-dim",
                "16",
                "--steps",
                "8",
                "--resume",
            ]
        )
        == 2
    )
    assert "different config: steps: 4 != 8" in capsys.readouterr().err


def test_every_benchmark_suite_lists_only_its_own_options():
    import argparse

    from intentnav.benchmarks import SUITES
    from intentnav.cli import build_parser
    from intentnav.cli.benchmark import SUITE_OPTIONS

    parser = build_parser()
    bench = next(a for a in parser._actions if a.dest == "command").choices["benchmark"]
    suites = next(a for a in bench._actions if isinstance(a, argparse._SubParsersAction)).choices
    assert sorted(suites) == sorted(SUITES)
    for name, p in suites.items():
        dests = {a.dest for a in p._actions if a.option_strings} - {"help", "threads"}
        assert dests == set(SUITE_OPTIONS[name]), name
    eth = suites["eth-ucy"].format_help()
    assert "--merge-only" in eth and "--ros-seconds" not in eth and "--cases" not in eth
