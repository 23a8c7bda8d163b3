import json

import numpy as np
import pytest

from intentnav.benchmarks import eth_ucy, eth_ucy_scene
from intentnav.data.windows import WindowSet
from intentnav.evaluation import experiments
from intentnav.io import write_json


@pytest.mark.slow
def test_runs_merge_into_tables(tmp_path, eth_ucy_root, monkeypatch):
    """One tiny (scene, seed) piece of each suite, run in-process, merged into the tables."""
    job = {
        "data": str(eth_ucy_root),
        "model": "gan",
        "scene": "eth",
        "seed": 0,
        "results": str(tmp_path / "res"),
        "runs": str(tmp_path / "runs"),
        "steps": 3,
    }
    monkeypatch.setattr(eth_ucy, "PROTOCOL", {**eth_ucy.PROTOCOL, "k": 3})
    monkeypatch.setattr(experiments, "CALIBRATION_SAMPLES", 50)
    monkeypatch.setattr(experiments, "CALIBRATION_WINDOWS", 20)
    rec = eth_ucy.run_one(job)
    assert rec["test"]["windows"] == 181 and rec["peak_rss_mb"] > 0
    assert rec["test"]["calibration"]["samples"] == 50 and rec["test"]["calibration"]["windows"] == 20
    assert rec["baselines"]["cv"]["calibration"]["kde_nll"] is None  # one deterministic trajectory
    assert rec["baselines"]["noisy_cv"]["fitted_on"] == "eth_ucy/eth/val"
    assert rec["val"]["windows"] > 0 and "curve" not in rec["val"]  # where the ablation chooses
    second = eth_ucy.run_one({**job, "seed": 1})
    # a piece whose record is missing resumes its run folder's last.pt (here a finished one):
    # nothing is trained again and the recorded cost is the run's own
    (tmp_path / "res/eth_ucy/runs/gan_eth_s1.json").unlink()
    resumed = eth_ucy.run_one({**job, "seed": 1})
    assert resumed["train_cpu_s"] == second["train_cpu_s"] > 0 and resumed["test"] == second["test"]
    flow = eth_ucy.run_one({**job, "model": "flow"})
    assert flow["config"]["hidden_dim"] == 256 and flow["test"]["calibration"]["kde_nll"] > 0
    # rescoring reads the recorded training and scores the checkpoint again: the same numbers
    again = eth_ucy.run_one({**job, "model": "flow", "rescore": True})
    assert again["test"] == flow["test"] and again["train_cpu_s"] == flow["train_cpu_s"]
    # merge-only names pieces that were never run, and runs none of them
    pieces = eth_ucy.Pieces(
        eth_ucy_root, ("eth", "zara1"), (0, 5), tmp_path / "res", tmp_path / "runs", merge_only=True
    )
    assert pieces.todo(eth_ucy.SUITE) == []
    table = eth_ucy.run(pieces)
    assert sorted(table["scenes"]) == ["eth"]
    eth = table["scenes"]["eth"]
    runs = [json.loads((tmp_path / "res/eth_ucy/runs" / f"gan_eth_s{s}.json").read_text()) for s in (0, 1)]
    ade = [r["test"]["metrics"]["min_k_joint_window"]["ade"] for r in runs]
    assert eth["gan"]["min_k_joint_window"]["ade"]["mean"] == sum(ade) / 2
    assert eth["gan"]["seeds"] == [0, 1] and eth["flow"]["seeds"] == [0] and eth["cv"]["seeds"] == [0, 1]
    assert table["average"] == {}  # average needs every scene
    md = (tmp_path / "res" / "eth_ucy.md").read_text()
    for row in (
        "| eth | flow (intentnav) | 1 |",
        "| GAN, intentnav's settings | 2 |",
        "| noisy CV | 2 |",
        "| CV (k = 1) | 2 |",
    ):
        assert row in md
    assert "0.71 / 1.29" in md and "†" not in md
    assert not (tmp_path / "res" / "eth_ucy_ablation.md").exists()  # no ablation piece yet
    eth_ucy.run_one({**job, "model": "sgan-rotation"})
    eth_ucy.merge(tmp_path / "res")
    assert "| sgan-rotation | augment_rotation True | val |" in (tmp_path / "res" / "eth_ucy_ablation.md").read_text()
    # the paper's GAN (reproduce's) is read from the pieces of the ablation row it adopted
    assert eth_ucy.paper_pieces() == "sgan-lr"
    lr = eth_ucy.run_one({**job, "model": "sgan-lr"})
    paper = eth_ucy.merge(tmp_path / "res")["scenes"]["eth"]["paper"]
    assert (
        paper["seeds"] == [0]
        and paper["min_k_joint_window"]["ade"]["mean"] == lr["test"]["metrics"]["min_k_joint_window"]["ade"]
    )
    assert "| eth | the paper's GAN (the replica, g_lr 0.0005) | 1 |" in (tmp_path / "res" / "eth_ucy.md").read_text()
    # a row whose records are gone keeps the replaced table's numbers, marked as carried
    (tmp_path / "res/eth_ucy/runs/flow_eth_s0.json").unlink()
    carried = eth_ucy.merge(tmp_path / "res")["scenes"]["eth"]
    assert carried["flow"] == {**eth["flow"], "carried": True} and "carried" not in carried["gan"]
    assert "| flow (intentnav) | 1 † |" in (tmp_path / "res" / "eth_ucy.md").read_text()
    # a carried flow row merged before the table recorded neighbours does not claim single-agent
    saved = json.loads((tmp_path / "res" / "eth_ucy.json").read_text())
    del saved["scenes"]["eth"]["flow"]["neighbours"]
    write_json(saved, tmp_path / "res" / "eth_ucy.json")  # as an earlier intentnav wrote it
    eth_ucy.merge(tmp_path / "res")
    md = (tmp_path / "res" / "eth_ucy.md").read_text()
    assert "neighbours in its context not recorded" in md and "single-agent" not in md
    # baselines measured on more seeds than the pieces left on disk hold are carried too
    (tmp_path / "res/eth_ucy/runs/gan_eth_s1.json").unlink()
    fewer = eth_ucy.merge(tmp_path / "res")["scenes"]["eth"]
    assert fewer["gan"]["seeds"] == [0] and "carried" not in fewer["gan"]
    assert fewer["cv"] == {**eth["cv"], "carried": True}

    scene = eth_ucy_scene.scene_one(job)
    assert scene["with_scene"]["windows"] == 181
    assert 0 < scene["fusion"]["acceptance_rate_mean"] <= 1
    stable = eth_ucy_scene.merge(tmp_path / "res")
    assert stable["scenes"]["eth"]["gan"]["min_k_per_agent"]["change_pct"]["ade"]["n"] == 1
    assert "| eth | GAN, intentnav's settings | random |" in (tmp_path / "res" / "eth_ucy_scene.md").read_text()
    # the spread without and with the mask, on the same windows
    calib = stable["scenes"]["eth"]["gan"]["calibration"]
    assert scene["with_scene"]["calibration"]["windows"] == scene["no_scene"]["calibration"]["windows"] > 0
    assert calib["with_scene"]["kde_nll"]["n"] == 1 and 0 <= calib["with_scene"]["backwards_share"]["mean"] <= 1
    assert (
        "| eth | GAN, intentnav's settings | " + f"{calib['no_scene']['kde_nll']['mean']:.3f}"
        in (tmp_path / "res" / "eth_ucy_scene.md").read_text()
    )
    # the options ablation: every option on the same windows, paired, with the mask's violations
    opts = scene["options"]
    assert list(opts["rows"]) == list(eth_ucy_scene.options())
    paper, bare = opts["rows"]["paper"], opts["rows"]["no scene (beta 0)"]
    assert bare["acceptance_rate"] == 1.0 and 0 < paper["acceptance_rate"] < 1
    assert paper["violations"]["waypoints"] <= bare["violations"]["waypoints"]
    assert 0 <= opts["truth_violations"]["waypoints"] < 0.2 and 0 <= opts["out_of_view_windows"] <= 181
    md = (tmp_path / "res" / "eth_ucy_scene.md").read_text()
    assert "## Scene options beside the paper's rule" in md and "| all |" in md
    # a row whose pieces are gone is carried from the replaced table, marked
    (tmp_path / "res/eth_ucy_scene/runs/gan_eth_s0.json").unlink()
    kept = eth_ucy_scene.merge(tmp_path / "res")["scenes"]["eth"]["gan"]
    same = json.dumps({**stable["scenes"]["eth"]["gan"], "carried": True}, sort_keys=True)  # NaN-safe
    assert json.dumps(kept, sort_keys=True) == same
    assert "| eth | GAN, intentnav's settings † | random |" in (tmp_path / "res" / "eth_ucy_scene.md").read_text()


def test_piece_configs():
    job = {"model": "sgan", "seed": 3, "steps": None}
    cfg = eth_ucy.model_config(job, train_groups=2322)  # zara1's training sequences
    # 200 epochs of 64 sequences, one discriminator update each (the released models' args)
    assert cfg.loss == "sgan" and cfg.batch_unit == "windows" and cfg.steps == 7256 and cfg.seed == 3
    assert (cfg.g_lr, cfg.d_lr, cfg.d_steps, cfg.clip) == (1e-4, 1e-3, 1, 2.0)
    assert eth_ucy.model_config({**job, "steps": 10}, 2322).steps == 10
    flow = eth_ucy.model_config({**job, "model": "flow"}, 2322)
    assert flow.pred_len == 12 and flow.steps == eth_ucy.FLOW_STEPS == 50_000
    job = {**job, "runs": "r", "scene": "eth"}  # sgan scores its final generator, as its evaluate_model.py
    assert str(eth_ucy.checkpoint_path(job)) == "r/sgan/eth_s3/last.pt"
    assert str(eth_ucy.checkpoint_path({**job, "model": "flow"})) == "r/flow/eth_s3/best.pt"
    assert str(eth_ucy.checkpoint_path({**job, "model": "sgan-lr"})) == "r/sgan-lr/eth_s3/last.pt"


def test_ablation_rows_change_only_their_departure():
    """Each ablation row is the replica with its fields at GanConfig's defaults, nothing else."""
    from intentnav.model.config import GanConfig

    job = {"model": "sgan", "seed": 0, "steps": None}
    replica = eth_ucy.model_config(job, 2322).to_dict()
    gan = GanConfig().to_dict()
    for name, fields in eth_ucy.DEPARTURES.items():
        cfg = eth_ucy.model_config({**job, "model": f"sgan-{name}"}, 2322).to_dict()
        changed = {f for f in cfg if cfg[f] != replica[f]} - {"val_every"}
        assert changed == set(fields) and all(cfg[f] == gan[f] != replica[f] for f in fields), name
    steps = eth_ucy.model_config({**job, "model": "sgan-steps"}, 2322)
    assert steps.steps == GanConfig().steps == 4000 and steps.val_every == 500


def test_ablation_table_keeps_a_departure_only_if_better_on_every_validation_split():
    from intentnav.model.config import GanConfig

    def split(ade):
        metrics = {"min_k_joint_window": {"ade": ade, "fde": 2 * ade}, "min_k_per_agent": {"ade": ade / 2}}
        return {"metrics": metrics, "calibration": {"kde_nll": 10 * ade, "backwards_share": ade / 10}}

    def record(model, scene, seed, val_ade, test_ade):
        config = GanConfig().to_dict()
        return {
            "model": model,
            "scene": scene,
            "seed": seed,
            "config": config,
            "val": split(val_ade),
            "test": split(test_ade),
        }

    scenes = eth_ucy.SCENES
    records = [record("sgan", s, seed, 0.5, 0.6) for s in scenes for seed in (0, 1)]
    records += [record("sgan-lr", s, 0, 0.4 if s != "univ" else 0.55, 0.3) for s in scenes]
    records += [record("sgan-scale", s, 0, 0.4, 0.7) for s in scenes[:2]]
    table = eth_ucy.merge_ablation(records)
    lr = table["rows"]["sgan-lr"]
    assert lr["fields"] == {"g_lr": 5e-4} and lr["better_on_every_val"] is False  # worse on univ
    assert abs(lr["change_pct"]["eth"]["val"] + 20) < 1e-9 and abs(lr["change_pct"]["eth"]["test"] + 50) < 1e-9
    assert table["rows"]["sgan"]["scenes"]["eth"]["seeds"] == [0, 1]
    assert table["rows"]["sgan-scale"]["better_on_every_val"] is None  # two scenes: no verdict yet
    md = eth_ucy.ablation_markdown(table)
    assert "| sgan-lr | g_lr 0.0005 | val | 0.400 / 0.800 (1) |" in md and "| no |" in md and "| – |" in md
    # per agent on both splits, and the test scenes' calibration
    assert "| sgan-lr | val | 0.200 | 0.200 | 0.275 |" in md
    assert "|  | test | 0.150, NLL 3.00, 3.0 % |" in md
    # an improvement everywhere keeps it
    records += [record("sgan-batch", s, 0, 0.45, 0.6) for s in scenes]
    assert eth_ucy.merge_ablation(records)["rows"]["sgan-batch"]["better_on_every_val"] is True


def test_ablation_figure_draws_each_departure_against_the_replica_where_it_has_runs(tmp_path):
    from PIL import Image

    from intentnav.viz.figures import ablation_changes, ablation_figure

    def entry(ade, n):
        split = {"ade": {"mean": ade, "std": 0.01, "n": n}}
        return {"seeds": list(range(n)), "val": split, "test": {"ade": {"mean": 2 * ade, "std": 0.0, "n": n}}}

    table = {
        "rows": {
            "sgan": {"scenes": {s: entry(0.5, 3) for s in ("eth", "hotel")}},
            "sgan-lr": {"scenes": {"eth": entry(0.4, 3)}},  # a row still missing a scene
            "sgan-steps": {"scenes": {"eth": entry(0.55, 1), "hotel": entry(0.6, 1)}},  # one seed: no bar
        }
    }
    for row in list(table["rows"].values())[1:]:  # as merge_ablation computes it
        row["change_pct"] = {
            s: {
                sp: 100 * (e[sp]["ade"]["mean"] / table["rows"]["sgan"]["scenes"][s][sp]["ade"]["mean"] - 1)
                for sp in ("val", "test")
            }
            for s, e in row["scenes"].items()
        }
    val = ablation_changes(table, "val")
    assert val["sgan-lr"] == {"eth": pytest.approx((-20.0, 2.0))}
    assert val["sgan-steps"]["hotel"][0] == pytest.approx(20.0) and np.isnan(val["sgan-steps"]["hotel"][1])
    assert ablation_changes(table, "test")["sgan-lr"]["eth"] == pytest.approx((-20.0, 0.0))
    path = ablation_figure(table, tmp_path / "ablation.png")
    with Image.open(path) as im:
        assert im.size[0] > 1000 and len(np.unique(np.asarray(im.convert("L")))) > 10  # drawn, not blank


def test_the_options_ablation_fuses_whole_moments_evenly_spaced():
    # 6 moments (file, time) of 2, 1, 3, 1, 2, 1 windows, in shuffled order
    file = np.array([0, 0, 0, 0, 0, 0, 0, 1, 1, 1])
    time = np.array([1.0, 1.0, 2.0, 3.0, 3.0, 3.0, 4.0, 1.0, 1.0, 2.0])
    order = np.random.default_rng(0).permutation(10)
    file, time = file[order], time[order]
    ws = WindowSet(np.zeros((10, 2, 2)), np.zeros((10, 1, 2)), np.arange(10), 0.4, "t", {"file": file, "time": time})
    assert sorted(eth_ucy_scene.option_moments(ws, limit=10)) == list(range(10))
    half = eth_ucy_scene.option_moments(ws, limit=5)  # stride 2: moments 0, 2 and 4 of the six, whole
    picked = sorted(zip(file[half].tolist(), time[half].tolist(), strict=True))
    assert picked == [(0, 1.0), (0, 1.0), (0, 3.0), (0, 3.0), (0, 3.0), (1, 1.0), (1, 1.0)]
