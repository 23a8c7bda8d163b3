import json
from pathlib import Path

import pytest

from intentnav.cli import main
from intentnav.evaluation import ablation
from intentnav.model.config import GanConfig


@pytest.mark.slow
def test_quick_reproduce_runs_every_stage_then_reuses_them(tmp_path, capsys, monkeypatch, quick_reproduce):
    out = quick_reproduce  # run once for the session (tests/conftest.py)
    report = out / "report" / "report.md"
    text = report.read_text()
    for part in ("Table 1", "Fig. 4", "Fig. 5", "Fig. 1", "Fig. 3", "acceptance rate", "paper: no scene", "**total**"):
        assert part in text
    for fig in ("fig1_first_person.png", "fig3_scene.png", "fig4_min_k.png", "fig5_examples.png"):
        assert (out / "report" / fig).stat().st_size > 10_000
    for fig in ("fig4_min_k_flow.png", "fig5_examples_flow.png", "fig_beta.png"):
        assert (out / "report" / fig).stat().st_size > 10_000
    recovered = (out / "report" / "fig_recovered.png").exists()  # a short bag may have no such failure
    assert (out / "report" / "report.html").read_text().count("<img") == 7 + recovered
    results = json.loads((out / "evaluate" / "results.json").read_text())
    for name in ("gan", "flow", "noisy_cv"):
        assert set(results["models"][name]["seeds"]) == {"0", "1", "2"}
    assert set(results["models"]["cv"]["seeds"]) == {"0"}
    # Violations against the simulated world: the rider's own futures keep to traversable ground.
    assert results["truth_violations"]["waypoints"] < 0.01
    for name in ("gan", "flow", "noisy_cv", "cv"):
        for entry in results["models"][name]["seeds"].values():
            v = [entry[src][key]["violations"] for src in ("builtin", "oracle") for key in ("no_scene", "with_scene")]
            assert all(0 <= x["waypoints"] <= x["segments"] <= 1 for x in v)
            # samplers: their accepted samples' calibration too, on the same windows as the proposals'
            scene_calib = entry["builtin"]["with_scene"].get("calibration")
            assert (scene_calib is None) == (name == "cv")
            if scene_calib is not None:
                assert scene_calib["windows"] == entry["calibration"]["windows"] and scene_calib["kde_nll"] is not None
    assert text.count("of the accepted ones (the true futures: ") == 2  # both Table 1s
    trained = json.loads((out / "train" / "stage.json").read_text())["outputs"]  # one pool, both models
    assert {kind: set(trained[kind]) for kind in ("gan", "flow")} == {"gan": {"0", "1", "2"}, "flow": {"0", "1", "2"}}
    configs = json.loads((out / "train" / "stage.json").read_text())["inputs"]["configs"]
    assert configs["gan"]["1"] == GanConfig.paper(k=20, steps=150, seed=1).to_dict()  # the paper's GAN
    for part in ("intentnav's flow", "noisy constant velocity", "constant velocity (k = 1)", "KDE NLL"):
        assert part in text
    # The README's control-loop snippet runs as written on this run's outputs.
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    snippet = readme.split("## In a control loop", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    scope: dict[str, object] = {}
    exec(snippet.replace("runs/reproduce/", f"{out}/"), scope)  # noqa: S102 - the README's own code
    assert scope["out"].trajectories.shape == (20, 8, 2)  # type: ignore[attr-defined]
    # The soak benchmark, two 1-second "minutes" at 30 Hz on the same outputs.
    from intentnav.benchmarks import soak

    monkeypatch.setattr(soak, "REPEAT_EVERY", 3)  # a repeat within 2 s however slow the machine
    s = soak.run(
        tmp_path / "res", out / "dataset" / "cache", out / "train" / "gan" / "seed0" / "best.pt", 2, minute_s=1.0
    )
    assert (
        s["minutes"] == 2
        and s["repeated_inputs"] >= 1
        and s["repeated_mismatches"] == 0
        and all(m["calls"] > 0 for m in s["per_minute"])
    )
    assert (tmp_path / "res" / "soak.md").is_file()
    # The online benchmark, shortened, on the same outputs (ROS 2 part: with the [ros2] extra).
    from intentnav.benchmarks import online

    o = online.run(tmp_path / "res", out / "dataset" / "cache", out / "train" / "flow" / "seed0" / "best.pt", 4.0, 6.0)
    assert o["end_to_end"]["estimates"] > 0 and o["end_to_end"]["trajectory_median_ms"] > 0
    assert o["end_to_end_all_options"]["estimates"] == o["end_to_end"]["estimates"]
    assert o["soak"]["estimates"] > 0 and o["soak"]["rss_minute_1_mb"] > 0
    assert "skipped" in o["ros2"] or o["ros2"]["estimates"] > 0
    assert (tmp_path / "res" / "online.md").is_file()
    # A GAN's stream gets the GAN's combination: the learned prior, from the cache's training tracks.
    g = online.all_options(out / "dataset" / "cache", tmp_path, "gan")
    assert g.prior_combine == ablation.ALL_GAN.prior == "max" and Path(g.prior).is_file()
    assert (
        g.path_spacing == ablation.ALL_GAN.path_spacing
        and not online.all_options(out / "dataset" / "cache", tmp_path).prior
    )
    # The scene options beside the paper's rule, one seed, on the same outputs.
    from intentnav.benchmarks import scene_options

    t = scene_options.run(tmp_path / "res", out, seeds=(0,))
    assert set(t["options"]) == set(ablation.options("test"))
    for o in t["options"].values():
        assert 0 <= o["violations_waypoints"] <= o["violations_segments"] <= 1 and 0 < o["acceptance_rate"] <= 1
    assert t["options"]["no scene (beta 0)"]["acceptance_rate"] == 1.0  # L^0 = 1: the proposals unchanged
    assert t["options"]["no scene (beta 0)"]["truth_zero"] == 0.0  # every true waypoint scores 1 under L^0
    assert t["depth_check"]["available"] and t["depth_check"]["within_10pct"] > 0.5
    sweep = ablation.beta_sweep(t["options"])
    assert sweep["beta"][0] == 0.0 and sweep["acceptance_rate"][0] == 1.0 and len(sweep["beta"]) == 7
    assert sweep["acceptance_rate"][-1] < sweep["acceptance_rate"][3] < 1.0  # beta 3 rejects more than 1
    assert (tmp_path / "res" / "scene_options_beta.png").is_file()
    # occlusion awareness only lifts scores: it never zeroes a true waypoint the paper's rule keeps
    aware = t["options"][f"occlusion {ablation.ALL.occlusion_margin:g} m"]
    assert aware["truth_zero"] <= t["options"]["paper"]["truth_zero"]
    # the footprint only lowers scores: it zeroes every true waypoint the paper's rule does, and maybe more
    fp = t["options"][f"footprint {ablation.FOOTPRINT:g} m"]
    assert fp["truth_zero"] >= t["options"]["paper"]["truth_zero"]
    # two processes sharing the options give the same rows (every option draws from its own seed)
    t2 = scene_options.run(tmp_path / "res2", out, seeds=(0,), jobs=2)
    assert list(t2["options"]) == list(t["options"])
    for name, o in t["options"].items():
        assert t2["options"][name]["runs"][0]["metrics"] == o["runs"][0]["metrics"], name
    # evaluate's parts draw from their own seeds: one seed alone, in one process, gives what the
    # stage's three seeds on two processes gave
    from intentnav.data.bags.cache import BagDataset
    from intentnav.reproduce import evaluate_seeds

    one = evaluate_seeds(BagDataset(out / "dataset" / "cache"), out, (1,), 20, calibration_windows=20, jobs=1)
    one = json.loads(json.dumps(one))
    for name in ("gan", "flow", "noisy_cv"):
        assert one["models"][name]["seeds"]["1"] == results["models"][name]["seeds"]["1"], name
    g = scene_options.run(tmp_path / "res", out, seeds=(0,), model="gan")
    assert g["model"] == "gan" and (tmp_path / "res" / "scene_options_gan.md").is_file()
    # the report's ablation and its stage outputs
    abl = json.loads((out / "ablation" / "ablation.json").read_text())
    assert set(abl["options"]) == set(ablation.options("test"))
    assert "options, one by one" in (out / "report" / "report.md").read_text()
    capsys.readouterr()
    # Unchanged inputs: every stage is reused.
    assert main(["reproduce", "--quick", "--out", str(out), "--jobs", "2"]) == 0
    assert capsys.readouterr().out.count("unchanged, reused") == 8
    # A changed cache file is no longer intentnav's: the run stops, naming it, and leaves it be.
    (out / "dataset" / "cache" / "test.npz").write_bytes(b"corrupt")
    assert main(["reproduce", "--quick", "--out", str(out), "--jobs", "2"]) == 2
    err = capsys.readouterr().err
    assert "dataset/cache/test.npz" in err and "changed since intentnav wrote" in err
    assert (out / "dataset" / "cache" / "test.npz").read_bytes() == b"corrupt"
    # Once it is gone, the stage (and what depends on it) is redone.
    (out / "dataset" / "cache" / "test.npz").unlink()
    assert main(["reproduce", "--quick", "--out", str(out), "--jobs", "2"]) == 0
    log = capsys.readouterr().out
    assert "[2/8] dataset: inputs changed or cache invalid, redoing" in log
    assert "[1/8] simulate: unchanged, reused" in log


def test_unwritable_output_is_a_clear_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["reproduce", "--quick", "--out", str(blocker / "sub")]) == 2
    assert "cannot write there" in capsys.readouterr().err


def test_the_shipped_segmenter_is_found_again_after_a_reinstall(tmp_path, monkeypatch):
    """A reused segmenter stage records where the shipped weights are; after a reinstall moves
    them, the stage is redone (it only records the new place) instead of pointing at the old."""
    import shutil

    from intentnav import reproduce
    from intentnav.reproduce.engine import file_hash
    from intentnav.scene import weights

    first = tmp_path / "site1" / "segnet.pt"
    first.parent.mkdir()
    shutil.copy(weights.default_weights(), first)
    monkeypatch.setattr(weights, "default_weights", lambda: first)
    cfg = reproduce.ReproduceConfig.quick_run(tmp_path / "out")
    logs: list[str] = []
    pipe = reproduce.Pipeline(cfg, log=logs.append)
    assert pipe._segmenter_stage(None).outputs["weights"] == str(first)  # type: ignore[arg-type]
    moved = tmp_path / "site2" / "segnet.pt"
    moved.parent.mkdir()
    shutil.move(first, moved)
    monkeypatch.setattr(weights, "default_weights", lambda: moved)
    again = reproduce.Pipeline(cfg, log=logs.append)._segmenter_stage(None)  # type: ignore[arg-type]
    assert again.outputs["weights"] == str(moved) and again.outputs["hash"] == file_hash(moved)
    assert any("segmenter: inputs changed" in line for line in logs)


def test_trained_segmenter_weights_are_found_in_a_moved_output_folder(tmp_path):
    """Trained weights are recorded relative to the output folder, the shipped ones absolute."""
    from intentnav.io import write_json
    from intentnav.layout import ReproduceLayout

    write_json({"outputs": {"weights": "segmenter/best.pt"}}, tmp_path / "a" / "segmenter" / "stage.json")
    (tmp_path / "a").rename(tmp_path / "b")
    assert ReproduceLayout(tmp_path / "b").segmenter_weights() == tmp_path / "b" / "segmenter" / "best.pt"
    write_json({"outputs": {"weights": "/site/segnet.pt"}}, tmp_path / "b" / "segmenter" / "stage.json")
    assert ReproduceLayout(tmp_path / "b").segmenter_weights() == Path("/site/segnet.pt")
