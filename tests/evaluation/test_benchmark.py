import json

from intentnav.evaluation import benchmark


def test_runs_merge_into_tables(tmp_path, eth_ucy_root, monkeypatch):
    """One tiny (scene, seed) piece of each suite, run in-process, merged into the tables."""
    job = {
        "data": str(eth_ucy_root),
        "scene": "eth",
        "seed": 0,
        "results": str(tmp_path / "res"),
        "runs": str(tmp_path / "runs"),
        "steps": 3,
    }
    monkeypatch.setattr(benchmark, "PROTOCOL", {**benchmark.PROTOCOL, "k": 3})
    rec = benchmark._run_one(job)
    assert rec["test"]["windows"] == 181 and rec["peak_rss_mb"] > 0
    job2 = {**job, "seed": 1}
    benchmark._run_one(job2)
    table = benchmark.merge_eth_ucy(tmp_path / "res")
    eth = table["scenes"]["eth"]
    runs = [json.loads((tmp_path / "res/eth_ucy/runs" / f"eth_s{s}.json").read_text()) for s in (0, 1)]
    ade = [r["test"]["metrics"]["min_k_joint_window"]["ade"] for r in runs]
    assert eth["min_k_joint_window"]["ade"]["mean"] == sum(ade) / 2
    assert eth["seeds"] == [0, 1] and table["average"] == {}  # average needs every scene
    md = (tmp_path / "res" / "eth_ucy.md").read_text()
    assert "| eth | 2 |" in md and "0.71/1.29" in md

    scene = benchmark._scene_one(job)
    assert scene["with_scene"]["windows"] == 181
    assert 0 < scene["fusion"]["acceptance_rate_mean"] <= 1
    stable = benchmark.merge_scene(tmp_path / "res")
    assert stable["scenes"]["eth"]["min_k_per_agent"]["change_pct"]["ade"]["n"] == 1
    assert "| eth | random |" in (tmp_path / "res" / "eth_ucy_scene.md").read_text()
