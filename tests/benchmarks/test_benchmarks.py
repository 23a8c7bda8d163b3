import json

from intentnav.benchmarks import eth_ucy, eth_ucy_scene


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
    monkeypatch.setattr(eth_ucy, "PROTOCOL", {**eth_ucy.PROTOCOL, "k": 3})
    rec = eth_ucy.run_one(job)
    assert rec["test"]["windows"] == 181 and rec["peak_rss_mb"] > 0
    job2 = {**job, "seed": 1}
    eth_ucy.run_one(job2)
    table = eth_ucy.merge(tmp_path / "res")
    eth = table["scenes"]["eth"]
    runs = [json.loads((tmp_path / "res/eth_ucy/runs" / f"eth_s{s}.json").read_text()) for s in (0, 1)]
    ade = [r["test"]["metrics"]["min_k_joint_window"]["ade"] for r in runs]
    assert eth["min_k_joint_window"]["ade"]["mean"] == sum(ade) / 2
    assert eth["seeds"] == [0, 1] and table["average"] == {}  # average needs every scene
    md = (tmp_path / "res" / "eth_ucy.md").read_text()
    assert "| eth | 2 |" in md and "0.71/1.29" in md

    scene = eth_ucy_scene.scene_one(job)
    assert scene["with_scene"]["windows"] == 181
    assert 0 < scene["fusion"]["acceptance_rate_mean"] <= 1
    stable = eth_ucy_scene.merge(tmp_path / "res")
    assert stable["scenes"]["eth"]["min_k_per_agent"]["change_pct"]["ade"]["n"] == 1
    assert "| eth | random |" in (tmp_path / "res" / "eth_ucy_scene.md").read_text()
