"""The reproduction report: report.md, report.html and the paper's figures, one function per
section."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from intentnav.io import write_text
from intentnav.io.arrays import load_npz
from intentnav.layout import ReproduceLayout
from intentnav.report.html import markdown_to_html
from intentnav.report.tables import _violations, headline_markdown, summarise, table1_markdown

if TYPE_CHECKING:
    from intentnav.data.bags.cache import BagDataset


def _mean_curves(results: dict[str, Any], model: str = "gan") -> dict[str, dict[str, list[float]]]:
    seeds = list(results["models"][model]["seeds"].values())
    out = {}
    for name, source, part in (
        ("no scene", "builtin", "no_scene"),
        ("scene", "builtin", "with_scene"),
        ("oracle scene", "oracle", "with_scene"),
    ):
        c: dict[str, list[float]] = {"k": seeds[0][source][part]["curve"]["k"]}
        for m in ("ade", "fde"):
            arr = np.array([s[source][part]["curve"][f"{m}_per_agent"] for s in seeds])
            c[m], c[f"{m}_std"] = arr.mean(0).tolist(), arr.std(0).tolist()
        out[name] = c
    return out


def _pick_examples(ds: BagDataset, out: Path, model: str, seed: int, k: int, n: int) -> list[dict[str, Any]]:
    """Test windows where the scene visibly matters: many rejections, and fusion moves the
    mean closer to the ground truth."""
    from intentnav.evaluation.experiments import fuse, scene_estimator
    from intentnav.labels import CITYSCAPES_PALETTE
    from intentnav.model.training import load_model
    from intentnav.scene.network import NetworkSegmenter

    test = ds.load("test")
    scene = ds.scene_inputs("test", test, ReproduceLayout(out).segmentation("builtin"))
    est = scene_estimator(load_model(ReproduceLayout(out).checkpoint(model, seed)), scene, k=k, seed=seed)
    res = fuse(est, test, scene, seed=seed, keep_rejected=True)
    assert res.rejected is not None
    plain = est.propose(test.past, k, seed, kinematics=test.kinematics)
    gain = np.linalg.norm(plain.mean(1) - test.future, axis=-1).mean(-1) - np.linalg.norm(
        res.samples.mean(1) - test.future, axis=-1
    ).mean(-1)
    rejected_n = np.array([len(r) for r in res.rejected])
    score = np.where(rejected_n >= k // 2, gain, -np.inf)
    order = [int(i) for i in np.argsort(-score) if np.isfinite(score[i])]
    chosen: list[int] = []
    for i in order:  # different moments of the drive
        if all(abs(float(test.extras["time"][i]) - float(test.extras["time"][j])) > 20 for j in chosen):
            chosen.append(i)
        if len(chosen) == n:
            break
    seg = NetworkSegmenter(ReproduceLayout(out).segmenter_weights())
    examples = []
    for i in chosen:
        cam = ds.camera("test", test, i)
        image = ds.image("test", int(test.extras["image"][i]))
        examples.append(
            {
                "past": test.past[i],
                "truth": test.future[i],
                "accepted": res.samples[i],
                "rejected": res.rejected[i][: 3 * k],
                "image": image,
                "camera": cam,
                "segmentation": CITYSCAPES_PALETTE[seg(image).argmax(0)],
                "title": f"test window {i}: {int(res.accepted[i])} accepted of {int(res.proposals[i])} proposals",
            }
        )
    return examples


def write_report(
    folder: Path,
    ds: BagDataset,
    out: Path,
    results: dict[str, Any],
    info: dict[str, Any],
    examples: int,
) -> Path:
    """report.md and report.html in ``folder`` with their figures, from a reproduce run's
    results and stage records (``info``); one function per section."""
    folder.mkdir(parents=True, exist_ok=True)
    figs = _figures(folder, ds, out, results, examples)
    lines = [
        *_proposal_sections(results, info),
        *_example_sections(figs["examples"]),
        *_ablation_section(figs["ablation"], results["k"], figs["recovered"], figs["cases"]),
        *_data_sections(info),
        *_run_section(info),
    ]
    md = "\n".join(lines)
    write_text(md, folder / "report.md")
    write_text(markdown_to_html(md), folder / "report.html")
    return folder / "report.md"


def _figures(folder: Path, ds: BagDataset, out: Path, results: dict[str, Any], examples: int) -> dict[str, Any]:
    """Every figure of the report; returns what the sections need of them."""
    from intentnav.evaluation import ablation
    from intentnav.scene.network import NetworkSegmenter
    from intentnav.scene.traversability import traversability_map, traversable_indices
    from intentnav.viz.figures import (
        beta_figure,
        examples_figure,
        first_person_figure,
        min_k_figure,
        recovered_figure,
        scene_figure,
    )

    k = results["k"]
    seed0 = int(next(iter(results["models"]["gan"]["seeds"])))
    min_k_figure(_mean_curves(results, "gan"), folder / "fig4_min_k.png")
    min_k_figure(_mean_curves(results, "flow"), folder / "fig4_min_k_flow.png")
    ex = _pick_examples(ds, out, "gan", seed0, k, examples)
    ex_flow = _pick_examples(ds, out, "flow", seed0, k, examples)
    if ex_flow:
        examples_figure(ex_flow, folder / "fig5_examples_flow.png")
    if ex:
        examples_figure(ex, folder / "fig5_examples.png")
        e = ex[0]
        first_person_figure(
            e["image"],
            e["camera"],
            e["past"],
            e["truth"],
            e["accepted"],
            folder / "fig1_first_person.png",
        )
    seg = NetworkSegmenter(ReproduceLayout(out).segmenter_weights())
    frame = ds.num_images("test") // 2
    image = ds.image("test", frame)
    probs = seg(image)
    trav = traversability_map(probs, traversable_indices(tuple(seg.labels), ("road", "sidewalk")))
    scene_figure(image, probs, tuple(seg.labels), trav, folder / "fig3_scene.png")

    abl = json.loads(ReproduceLayout(out).ablation.read_text())
    cases = load_npz(ReproduceLayout(out).ablation_cases)
    test = ds.load("test")
    recovered = [
        {
            "past": test.past[i],
            "truth": test.future[i],
            "paper": cases["paper"][j],
            "options": cases["all"][j],
            "image": ds.image("test", int(test.extras["image"][i])),
            "camera": ds.camera("test", test, int(i)),
            "title": f"test window {int(i)}: {ablation.RECOVERED_KINDS[int(kind)]}",
        }
        for j, (i, kind) in enumerate(zip(cases["index"], cases["kind"], strict=True))
    ]
    if recovered:
        recovered_figure(recovered, folder / "fig_recovered.png")
    beta_figure(ablation.beta_sweep(abl["options"]), folder / "fig_beta.png")

    return {"examples": ex, "recovered": recovered, "cases": cases, "ablation": abl}


def _proposal_sections(results: dict[str, Any], info: dict[str, Any]) -> list[str]:
    """Every proposal on the test bag, both Table 1s and Fig. 4."""
    k = results["k"]
    ours = summarise(results["models"]["gan"], "builtin")
    oracle = summarise(results["models"]["gan"], "oracle")
    flow = summarise(results["models"]["flow"], "builtin")
    ncv = results["models"]["noisy_cv"]["fitted"]
    truth = results.get("truth_violations")  # older results files have none
    lines = [
        "# intentnav: reproduction of Katuwandeniya et al., multi-modal scene-compliant intention estimation",
        "",
        "Generated by `intentnav reproduce`; every number below is computed by this run.",
        "",
        "## Every proposal on the test bag",
        "",
        f"k = {k}, one agent per window (min_k is per agent), 8 → 8 steps at 0.5 s, built-in segmentation. "
        f"Mean over {ours['seeds']} seeds ± the half-width of the 95 % prediction interval for the mean of "
        f"{ours['seeds']} seeds rerun on another machine (t × s × √(2/n)): runs are bit-identical on one "
        "machine only, and elsewhere training drifts like a fresh draw of seeds. Noisy constant velocity: "
        f"heading noise {ncv['angle_std_deg']:g}°, log-speed noise {ncv['log_speed_std']:g}, fitted on "
        f"{ncv['on']} (per-agent min_{k}); its spread is its sampling noise. KDE NLL: Trajectron++'s, from "
        "1000 samples per window on up to 300 test windows: the proposals without scene, and with it 1000 "
        "accepted by rejection sampling (the same rule, its proposal cap scaled alike), so it shows whether "
        "the scene sharpens P(X̃|X) where the truth goes or only narrows it.",
        "",
        headline_markdown(results),
        "",
        "## Table 1 with the paper's GAN as the proposal (the reproduction)",
        "",
        "*Scene* uses the built-in segmentation network on the RGB image; the oracle column uses the "
        "simulator's ground-truth labels instead. The paper's numbers are on its own CARLA data: a "
        "different dataset, shown for scale only.",
        "",
        table1_markdown(results, "gan"),
        "",
        f"Rejection sampling: acceptance rate {ours['acceptance_rate']:.3f} (mean over windows), "
        f"{ours['proposals']:.1f} proposals per window, {ours['capped_windows']:.1f} windows per seed hit the "
        f"proposal cap (oracle: acceptance {oracle['acceptance_rate']:.3f}).{_violations(ours, truth)}",
        "",
        "## Table 1 with intentnav's flow as the proposal",
        "",
        table1_markdown(results, "flow"),
        "",
        f"Rejection sampling: acceptance rate {flow['acceptance_rate']:.3f}, {flow['proposals']:.1f} proposals "
        f"per window, {flow['capped_windows']:.1f} windows per seed capped.{_violations(flow, truth)}",
        "",
        "## Fig. 4: min_k against k",
        "",
        "The paper's GAN, then intentnav's flow.",
        "",
        "![min_k](fig4_min_k.png)",
        "",
        "![min_k, flow](fig4_min_k_flow.png)",
        "",
    ]
    return lines


def _example_sections(ex: list[dict[str, Any]]) -> list[str]:
    """Figs. 5 and 1, when there are examples."""
    lines: list[str] = []
    if ex:
        lines += [
            "## Fig. 5: examples",
            "",
            "Left: world frame, past (black), ground truth (green), accepted (red) and rejected (blue) samples, "
            "means in bold. Middle: projected onto the segmentation. Right: onto the camera image. The paper's "
            "GAN first, then intentnav's flow (each on the windows where its scene fusion helps most).",
            "",
            "![examples](fig5_examples.png)",
            "",
            "![examples, flow](fig5_examples_flow.png)",
            "",
            "## Fig. 1: first-person view",
            "",
            "![first person](fig1_first_person.png)",
            "",
        ]
    return lines


def _ablation_section(abl: dict[str, Any], k: int, recovered: list[dict[str, Any]], cases: dict[str, Any]) -> list[str]:
    """The scene options beyond the paper's rule, one by one, and the failures they recover."""
    from intentnav.evaluation import ablation
    from intentnav.evaluation.ablation import table_markdown as ablation_table

    lines: list[str] = []
    lines += [
        "## Beyond the paper's scene model: the options, one by one",
        "",
        f"intentnav's flow (seed {abl['seed']}) on the {abl['windows']} test windows, fused one by one in time "
        f"order with seeds shared by every row (paired), k = {k}, min_k per agent; {abl['out_of_view_windows']} "
        "windows' true futures leave the camera's view. Options: the whole path checked every 0.25 m, the "
        f"vehicle's footprint (a {ablation.FOOTPRINT:g} m circle checked around each waypoint), the ground "
        "memory of earlier frames for waypoints out of view, occlusion awareness (waypoints behind the "
        "free-space boundary are unseen, not blocked), the prior of where the training bags' rider went, unseen "
        f"ground (out of view or occluded, and not remembered) scored {ablation.ALL.unseen:g} instead of the "
        "paper's 0.5, soft "
        f"acceptance L^beta; *all*: the combination the validation bag picks ({ablation.ALL.describe()}; "
        "the footprint left out, it reads the walkers beside the path, and the prior, whose place unseen "
        f"{ablation.ALL.unseen:g} takes) by the rule no selection worse than the "
        "paper's rule, then the best min_k (`intentnav benchmark scene-options --split val`); *all + footprint "
        f"{ablation.FOOTPRINT:g} m of structures*: that combination with a footprint whose circle reads only "
        "buildings, walls, fences and the ground, not the walkers and poles one passes (the row for fewer "
        "violations). "
        "Violations: accepted waypoints / segments on ground the simulated world calls not traversable. Truth "
        "scored 0: true waypoints the option scores 0; recovered: of those the paper's rule scores 0, the share "
        "now above 0 (all / behind an occluder). The simulated rider's true "
        f"waypoints lie hidden behind something {abl['hidden_truth_waypoints']:.2%} of the time, in "
        f"{abl['hidden_truth_windows']:.1%} of windows. `intentnav benchmark scene-options --seeds 0 1 2 3 4` "
        "repeats this over five seeds (`benchmarks/results/scene_options.md`).",
        "",
        *ablation_table(abl["options"], k),
        "",
        "Soft acceptance's trade-off, from the rows above that change only beta (0: no scene, 1: the paper's "
        "rule): a larger beta rejects more, which keeps fewer violating samples and costs acceptance.",
        "",
        "![soft acceptance](fig_beta.png)",
        "",
    ]
    if recovered:
        lines += [
            ("Two failures" if len(recovered) == 2 else "A failure")
            + " of the paper's rule that the options recover: the paper's accepted samples (blue) "
            "and those with every option on (red), ground truth green."
            + "".join(
                f" No window where {kind} gains with every option on."
                for k, kind in enumerate(ablation.RECOVERED_KINDS)
                if k not in cases["kind"]
            ),
            "",
            "![recovered failures](fig_recovered.png)",
            "",
        ]
    return lines


def _data_sections(info: dict[str, Any]) -> list[str]:
    """Fig. 3, the data's splits and the segmenter."""
    d = info["dataset"]
    s = info["segment"]
    paper = {"train": 5252, "val": 1308, "test": 1261}
    origin = "trained in this run" if info["segmenter"].get("trained") else "shipped weights"
    road, walk = (s["test_iou"].get(c, float("nan")) for c in ("road", "sidewalk"))
    lines: list[str] = []
    lines += [
        "## Fig. 3: scene information",
        "",
        "![scene](fig3_scene.png)",
        "",
        "## Data",
        "",
        "| split | windows | paper | moving | turn > 30° | constant velocity ADE / FDE (m) |",
        "|---|---|---|---|---|---|",
    ]
    for split, v in d.items():
        diff = v["difficulty"]
        cv = diff["constant_velocity"]
        lines.append(
            f"| {split} | {v['windows']} | {paper[split]} | {diff['moving_fraction']:.1%} "
            f"| {diff['turn_over_30deg_fraction']:.1%} | {cv['ade']:.3f} / {cv['fde']:.3f} |"
        )
    lines += [
        "",
        f"Segmenter ({origin}): test mIoU {s['test_miou']:.3f} (road {road:.3f}, sidewalk {walk:.3f}), "
        f"{1000 * s['builtin_s_per_image']:.1f} ms per image including decoding.",
        "",
        "## Run",
        "",
    ]
    return lines


def _run_section(info: dict[str, Any]) -> list[str]:
    """How long each stage took, the configuration and the versions."""
    lines: list[str] = []
    lines += run_table(info["stages"])
    lines += [
        "",
        "Configuration: `" + ", ".join(f"{a}={b}" for a, b in info["config"].items()) + "`",
        "",
        "Versions: `" + ", ".join(f"{a} {b}" for a, b in info["versions"].items()) + "`",
        "",
    ]
    return lines


def run_table(stages: list[dict[str, Any]]) -> list[str]:
    """The report's Run table: each stage's wall time and whether this invocation ran it. A
    stage that continued an interrupted attempt says so: its time misses that attempt's."""
    lines = ["| stage | wall time (when it ran) | this invocation |", "|---|---|---|"]
    for st in stages:
        note = " (resumed: the interrupted part not counted)" if st.get("resumed") else ""
        lines.append(f"| {st['name']} | {st['wall_s']:.1f} s{note} | {'reused' if st['cached'] else 'ran'} |")
    total = sum(st["wall_s"] for st in stages)
    partial = " (without the interrupted parts of resumed stages)" if any(st.get("resumed") for st in stages) else ""
    lines.append(f"| **total** (before this report){partial} | {total:.1f} s = {total / 60:.1f} min | |")
    return lines
