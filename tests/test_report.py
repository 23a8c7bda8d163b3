import copy

import numpy as np

from intentnav.report import README_END, README_START, markdown_to_html, summarise, table1_markdown, update_readme


def _results():
    def rep(a, b):
        proto = {"ade": a, "fde": 2 * a}
        scene = {"ade": b, "fde": 2 * b}
        metrics = lambda m: {p: dict(m) for p in ("random", "mean", "min_k_per_agent", "min_k_joint_window")}  # noqa: E731
        return {
            "no_scene": {"metrics": metrics(proto)},
            "with_scene": {"metrics": metrics(scene)},
            "fusion": {"acceptance_rate_mean": 0.5, "proposals_mean": 40.0, "capped_windows": 0},
        }

    seeds = {
        "0": {"builtin": rep(1.0, 0.9), "oracle": rep(1.0, 0.8)},
        "1": {"builtin": rep(1.2, 1.2), "oracle": rep(1.2, 1.0)},
    }
    return {"k": 20, "models": {"gan": {"seeds": seeds}, "flow": {"seeds": seeds}}}


def test_summary_means_and_changes():
    s = summarise(_results()["models"]["gan"])
    ade = s["table"]["random"]["ade"]
    # 95 % prediction interval of another 2-seed mean: t(1) x s x sqrt(2/2), s with ddof 1
    half = 12.706 * np.std([1.0, 1.2], ddof=1)
    assert np.allclose(ade["no_scene"], [1.1, half]) and np.allclose(ade["scene"][0], 1.05)
    assert np.allclose(ade["change_pct"], [-5.0, 12.706 * np.std([-10.0, 0.0], ddof=1)])
    assert s["acceptance_rate"] == 0.5 and s["seeds"] == 2
    assert s["violations"] == {}  # results from before they were measured


def test_violation_rates_are_averaged_over_seeds_and_said_beside_the_truths():
    from intentnav.report.tables import _violations

    results = _results()
    for i, seed in enumerate(results["models"]["gan"]["seeds"].values()):
        for key, share in (("no_scene", 0.1), ("with_scene", 0.02 + 0.02 * i)):
            seed["builtin"][key]["violations"] = {"waypoints": share, "segments": share}
    s = summarise(results["models"]["gan"])
    assert np.allclose([s["violations"]["no_scene"], s["violations"]["with_scene"]], [0.1, 0.03])
    said = _violations(s, {"waypoints": 0.0, "segments": 0.0})
    assert "10.00% of the scene-free samples, 3.00% of the accepted ones (the true futures: 0.00%)" in said
    assert _violations(s, None) == "" and _violations(summarise(_results()["models"]["gan"]), {"waypoints": 0}) == ""


def test_table_html_and_readme_block(tmp_path):
    md = table1_markdown(_results())  # oracle: (-20% - 16.7%) / 2
    assert (
        "| ADE (m) | random | 1.100 ± 1.797 | 1.050 ± 2.695 | -5.0% ± 89.8% | -18.3% | 1.884 | 1.609 | -14.6% |" in md
    )
    page = markdown_to_html("# T\n\n" + md + "\n\n![f](fig.png)\n")
    assert "<h1>T</h1>" in page and page.count("<tr>") == 7 and "<img alt='f' src='fig.png'>" in page
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{README_START}\nold\n{README_END}\nrest\n")
    update_readme(readme, _results(), "benchmarks/results/reproduce/report.md")
    text = readme.read_text()
    assert "old" not in text and "| FDE (m) |" in text and text.startswith("intro") and text.endswith("rest\n")
    assert "| the paper's GAN | 2 | no |" in text and "| intentnav's flow | 2 | no |" in text


def test_a_resumed_stage_says_its_time_misses_the_interrupted_part(tmp_path):
    import json

    from intentnav.report import run_table
    from intentnav.reproduce import Pipeline, ReproduceConfig

    pipe = Pipeline(ReproduceConfig(out=str(tmp_path)), log=lambda _: None)
    (tmp_path / "train").mkdir()
    (tmp_path / "train" / "last.pt").write_bytes(b"x")  # what an interrupted attempt left
    resumed = pipe._run("train", {"a": 1}, lambda folder: {})
    fresh = pipe._run("evaluate", {"a": 1}, lambda folder: {})
    assert resumed.resumed and not fresh.resumed
    assert json.loads((tmp_path / "train" / "stage.json").read_text())["resumed"] is True
    again = Pipeline(ReproduceConfig(out=str(tmp_path)), log=lambda _: None)._run("train", {"a": 1}, lambda f: {})
    assert again.cached and again.resumed  # reused: the marker keeps it
    rows = run_table(
        [{"name": s.name, "wall_s": 1.0, "cached": s.cached, "resumed": s.resumed} for s in (again, fresh)]
    )
    assert "resumed: the interrupted part not counted" in rows[2] and "reused" in rows[2]
    assert "resumed" not in rows[3] and "without the interrupted parts" in rows[4]
    assert "without" not in run_table([{"name": "x", "wall_s": 1.0, "cached": False}])[-1]


def test_headline_gives_the_calibration_without_and_with_scene():
    from intentnav.report import headline_markdown

    results = _results()
    results["models"]["flow"] = copy.deepcopy(results["models"]["flow"])  # its own seeds, not the GAN's
    for i, seed in enumerate(results["models"]["flow"]["seeds"].values()):
        seed["calibration"] = {"kde_nll": 1.0 + i, "backwards_share": 0.02}
        seed["builtin"]["with_scene"]["calibration"] = {"kde_nll": 0.5, "backwards_share": 0.01}
    s = summarise(results["models"]["flow"])["calibration"]
    assert np.allclose(s["no_scene"]["kde_nll"][0], 1.5) and np.allclose(s["scene"]["kde_nll"], [0.5, 0.0])
    md = headline_markdown(results)
    flow = md.split("| intentnav's flow |", 1)[1].splitlines()
    assert flow[0].endswith("| 1.500 ± 8.984 | 2.0 % |") and flow[1].endswith("| 0.500 ± 0.000 | 1.0 % |")
    # the GAN's seeds have no calibration in these results: its cells stay empty, its rows intact
    gan = md.split("| the paper's GAN |", 1)[1].splitlines()
    assert gan[0].endswith("| – |  |") and gan[1].endswith("|  |  |")
