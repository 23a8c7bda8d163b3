"""The reproduction report: report.md, report.html and the paper's figures."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from intentnav.io import claim_folder, copy_file, remove_file, replace_block, write_text
from intentnav.io.arrays import load_npz

if TYPE_CHECKING:
    from intentnav.data.bags.cache import BagDataset

# The paper's Table 1 (Katuwandeniya et al.), CARLA wheelchair data: (no scene, scene).
PAPER_TABLE = {
    "random": {"ade": (1.8844, 1.6094), "fde": (4.0259, 3.3507)},
    "mean": {"ade": (1.6020, 1.3617), "fde": (3.3489, 2.7988)},
    "min_k": {"ade": (0.5406, 0.5079), "fde": (0.7416, 0.6700)},
}
SELECTIONS = (("random", "random"), ("mean", "mean"), ("min_k", "min_k_per_agent"))
README_BLOCK = "reproduce-results"
README_START, README_END = f"<!-- {README_BLOCK}:start -->", f"<!-- {README_BLOCK}:end -->"


# Two-sided 95 % Student t quantiles by degrees of freedom (1.96 beyond the table).
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}


def interval(values: np.ndarray) -> list[float]:
    """[mean, half-width] of the 95 % prediction interval for the mean of as many seeds
    rerun elsewhere: t(n-1) x s x sqrt(2/n). Runs are bit-identical only on one machine; on
    another, training drifts like a fresh draw of seeds, so a rerun's mean is a new sample of
    the same distribution (one seed: no interval, half-width NaN)."""
    n = len(values)
    if n < 2:
        return [float(np.mean(values)), float("nan")]
    half = T95.get(n - 1, 1.96) * float(np.std(values, ddof=1)) * float(np.sqrt(2.0 / n))
    return [float(np.mean(values)), half]


def _violations(summary: dict[str, Any], truth: dict[str, float] | None) -> str:
    """The sentence on a Table 1's violation rates (empty for results without them)."""
    v = summary["violations"]
    if len(v) < 2 or truth is None:
        return ""
    return (
        f" Waypoints on ground the simulated world calls not traversable: {v['no_scene']:.2%} of the "
        f"scene-free samples, {v['with_scene']:.2%} of the accepted ones (the true futures: "
        f"{truth['waypoints']:.2%})."
    )


def summarise(model: dict[str, Any], source: str = "builtin") -> dict[str, Any]:
    """Mean and 95 % interval (``interval``) over seeds of Table 1 (per-agent protocols) for
    one model's results (``results["models"][name]``) and one scene source."""
    seeds = list(model["seeds"].values())
    table: dict[str, Any] = {}
    for name, proto in SELECTIONS:
        row: dict[str, Any] = {}
        for m in ("ade", "fde"):
            a = np.array([s[source]["no_scene"]["metrics"][proto][m] for s in seeds])
            b = np.array([s[source]["with_scene"]["metrics"][proto][m] for s in seeds])
            row[m] = {
                "no_scene": interval(a),
                "scene": interval(b),
                "change_pct": interval(100 * (b / a - 1)),
            }
        table[name] = row
    acc = [s[source]["fusion"]["acceptance_rate_mean"] for s in seeds]
    props = [s[source]["fusion"]["proposals_mean"] for s in seeds]
    capped = [s[source]["fusion"]["capped_windows"] for s in seeds]
    calib = [s["calibration"] for s in seeds if "calibration" in s]
    # the scene-compliant samples' calibration (reproduce scores the built-in source's; older results have none)
    calib_scene = [s[source]["with_scene"]["calibration"] for s in seeds if "calibration" in s[source]["with_scene"]]
    # results from before the violations were measured have none
    violations = {
        key: float(np.mean([s[source][key]["violations"]["waypoints"] for s in seeds]))
        for key in ("no_scene", "with_scene")
        if all("violations" in s[source][key] for s in seeds)
    }

    def spread(values: list[float | None]) -> list[float] | None:
        kept = [v for v in values if v is not None]
        return interval(np.array(kept)) if kept else None

    return {
        "table": table,
        "acceptance_rate": float(np.mean(acc)),
        "proposals": float(np.mean(props)),
        "capped_windows": float(np.mean(capped)),
        "violations": violations,
        "seeds": len(seeds),
        "calibration": {
            part: {
                "kde_nll": spread([c["kde_nll"] for c in cs]),
                "backwards_share": spread([c["backwards_share"] for c in cs]),
            }
            for part, cs in (("no_scene", calib), ("scene", calib_scene))
        },
    }


def _pm(v: list[float], pct: bool = False) -> str:
    unit = "%" if pct else ""
    sign = "+" if pct else ""
    digits = 1 if pct else 3
    if not np.isfinite(v[1]):
        return f"{v[0]:{sign}.{digits}f}{unit}"
    return f"{v[0]:{sign}.{digits}f}{unit} ± {v[1]:.{digits}f}{unit}"


NAMES = {
    "gan": "the paper's GAN",
    "flow": "intentnav's flow",
    "noisy_cv": "noisy constant velocity",
    "cv": "constant velocity (k = 1)",
}


def table1_markdown(results: dict[str, Any], model: str = "gan") -> str:
    """Table 1 for one proposal: ours (built-in segmenter), the oracle ablation and the
    paper's numbers."""
    m_res = results["models"][model]
    ours, oracle = summarise(m_res, "builtin"), summarise(m_res, "oracle")
    lines = [
        "| | selection | no scene P(X̃\\|X) | scene P(X̃\\|X,I) | improvement | oracle-segmentation "
        "improvement | paper: no scene | paper: scene | paper: improvement |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m in ("ade", "fde"):
        for i, (name, _) in enumerate(SELECTIONS):
            r, o = ours["table"][name][m], oracle["table"][name][m]
            pa, pb = PAPER_TABLE[name][m]
            label = {"min_k": f"min_{results['k']}"}.get(name, name)
            lines.append(
                f"| {m.upper() + ' (m)' if i == 0 else ''} | {label} | {_pm(r['no_scene'])} | {_pm(r['scene'])} "
                f"| {_pm(r['change_pct'], True)} | {o['change_pct'][0]:+.1f}% | {pa:.3f} | {pb:.3f} "
                f"| {100 * (pb / pa - 1):+.1f}% |"
            )
    return "\n".join(lines)


def headline_markdown(results: dict[str, Any]) -> str:
    """Every proposal side by side on the test bag (built-in segmenter): ADE / FDE per
    selection without and with scene information, and the calibration of the proposals."""
    lines = [
        f"| proposal | seeds | scene | random ADE / FDE (m) | mean ADE / FDE (m) | min_{results['k']} ADE / FDE (m) "
        "| KDE NLL (nats) | samples > 90° off heading |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in NAMES:
        if name not in results["models"]:
            continue
        s = summarise(results["models"][name], "builtin")
        for part, label in (("no_scene", "no"), ("scene", "yes")):
            cells = " | ".join(
                f"{_pm(s['table'][sel]['ade'][part])} / {_pm(s['table'][sel]['fde'][part])}" for sel, _ in SELECTIONS
            )
            c = s["calibration"][part]
            first = part == "no_scene"
            # a deterministic model has no density; with scene, results from before it was measured
            nll = _pm(c["kde_nll"]) if c["kde_nll"] is not None else ("–" if first else "")
            back = "" if c["backwards_share"] is None else f"{100 * c['backwards_share'][0]:.1f} %"
            lines.append(
                f"| {NAMES[name] if first else ''} | {s['seeds'] if first else ''} | {label} | {cells} "
                f"| {nll} | {back} |"
            )
    return "\n".join(lines)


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
    from intentnav.evaluation.experiments import fuse, reproduce_checkpoint, reproduce_segmenter, scene_estimator
    from intentnav.labels import CITYSCAPES_PALETTE
    from intentnav.model.training import load_model
    from intentnav.scene.network import NetworkSegmenter

    test = ds.load("test")
    scene = ds.scene_inputs("test", test, out / "segment" / "builtin")
    est = scene_estimator(load_model(reproduce_checkpoint(out, model, seed)), scene, k=k, seed=seed)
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
    seg = NetworkSegmenter(reproduce_segmenter(out))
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
    from intentnav.evaluation.experiments import reproduce_segmenter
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
    seg = NetworkSegmenter(reproduce_segmenter(out))
    frame = ds.num_images("test") // 2
    image = ds.image("test", frame)
    probs = seg(image)
    trav = traversability_map(probs, traversable_indices(tuple(seg.labels), ("road", "sidewalk")))
    scene_figure(image, probs, tuple(seg.labels), trav, folder / "fig3_scene.png")

    abl = json.loads((out / "ablation" / "ablation.json").read_text())
    cases = load_npz(out / "ablation" / "cases.npz")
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


def markdown_to_html(md: str) -> str:
    """The small subset of Markdown the report uses: headings, tables, images, paragraphs."""
    out = [
        "<!doctype html><html><head><meta charset='utf-8'><title>intentnav report</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:3px 6px;font-size:90%}img{max-width:100%}</style></head><body>",
    ]

    def inline(t: str) -> str:
        t = html.escape(t).replace("\\|", "|")
        t = re.sub(r"`([^`]*)`", r"<code>\1</code>", t)
        return re.sub(r"\*([^*]+)\*", r"<em>\1</em>", t)

    rows: list[str] = []
    for line in md.splitlines() + [""]:
        if line.startswith("|"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            if not all(set(c) <= {"-"} for c in cells):
                tag = "th" if not rows else "td"
                rows.append("<tr>" + "".join(f"<{tag}>{inline(c)}</{tag}>" for c in cells) + "</tr>")
            continue
        if rows:
            out.append("<table>" + "".join(rows) + "</table>")
            rows = []
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            out.append(f"<h{level}>{inline(line.lstrip('#').strip())}</h{level}>")
        elif m := re.match(r"!\[([^\]]*)\]\(([^)]+)\)", line):
            out.append(f"<p><img alt='{html.escape(m.group(1))}' src='{html.escape(m.group(2))}'></p>")
        elif line.strip():
            out.append(f"<p>{inline(line)}</p>")
    out.append("</body></html>")
    return "\n".join(out)


def update_readme(readme: Path, results: dict[str, Any], report_link: str) -> None:
    """Replace the README's results block with Table 1 generated from ``results``."""
    content = (
        f"{headline_markdown(results)}\n\nTable 1 with the paper's GAN as the proposal (the reproduction):\n\n"
        f"{table1_markdown(results, 'gan')}\n\nThe same with intentnav's flow:\n\n{table1_markdown(results, 'flow')}"
        f"\n\nFull report: [{report_link}]({report_link}) (generated by `intentnav reproduce --publish`; "
        "± is the 95 % interval for a rerun's mean on another machine)."
    )
    replace_block(readme, README_BLOCK, content)


def publish(report: Path, results: Path, dest: Path, readme: Path = Path("README.md")) -> None:
    """Copy a reproduce report folder and its results.json to ``dest`` (replacing an earlier
    copy) and regenerate the README's results block from them."""
    claim_folder(dest, "published report")  # refuses, before anything, a folder holding files of someone else's
    report, dest = Path(report), Path(dest)
    keep = {"results.json"}
    for src in sorted(report.rglob("*")):
        rel = src.relative_to(report)
        ours = src.is_file() and not src.is_symlink() and not rel.name.startswith(".intentnav")
        if ours and src.name != "stage.json":
            copy_file(src, dest / rel)
            keep.add(rel.as_posix())
    copy_file(results, dest / "results.json")
    for old in sorted(dest.rglob("*")):  # an earlier publication's files this one no longer has
        if old.is_file() and old.relative_to(dest).as_posix() not in keep and not old.name.startswith(".intentnav"):
            remove_file(old)
    update_readme(readme, json.loads(Path(results).read_text()), f"{dest}/report.md")
