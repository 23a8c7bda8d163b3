"""The reproduction report: report.md, report.html and the paper's figures."""

from __future__ import annotations

import html
import json
import re
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from intentnav.io import MARKER, remove_owned, replace_block, write_text

if TYPE_CHECKING:
    from intentnav.data.rosbag import BagDataset
    from intentnav.model.config import GanConfig

# The paper's Table 1 (Katuwandeniya et al.), CARLA wheelchair data: (no scene, scene).
PAPER_TABLE = {
    "random": {"ade": (1.8844, 1.6094), "fde": (4.0259, 3.3507)},
    "mean": {"ade": (1.6020, 1.3617), "fde": (3.3489, 2.7988)},
    "min_k": {"ade": (0.5406, 0.5079), "fde": (0.7416, 0.6700)},
}
SELECTIONS = (("random", "random"), ("mean", "mean"), ("min_k", "min_k_per_agent"))
README_BLOCK = "reproduce-results"
README_START, README_END = f"<!-- {README_BLOCK}:start -->", f"<!-- {README_BLOCK}:end -->"


def summarise(results: dict[str, Any], source: str = "builtin") -> dict[str, Any]:
    """Mean and spread over seeds of Table 1 (per-agent protocols) for one scene source."""
    seeds = list(results["seeds"].values())
    table: dict[str, Any] = {}
    for name, proto in SELECTIONS:
        row: dict[str, Any] = {}
        for m in ("ade", "fde"):
            a = np.array([s[source]["no_scene"]["metrics"][proto][m] for s in seeds])
            b = np.array([s[source]["with_scene"]["metrics"][proto][m] for s in seeds])
            ch = 100 * (b / a - 1)
            row[m] = {
                "no_scene": [float(a.mean()), float(a.std())],
                "scene": [float(b.mean()), float(b.std())],
                "change_pct": [float(ch.mean()), float(ch.std())],
            }
        table[name] = row
    acc = [s[source]["fusion"]["acceptance_rate_mean"] for s in seeds]
    props = [s[source]["fusion"]["proposals_mean"] for s in seeds]
    capped = [s[source]["fusion"]["capped_windows"] for s in seeds]
    return {
        "table": table,
        "acceptance_rate": float(np.mean(acc)),
        "proposals": float(np.mean(props)),
        "capped_windows": float(np.mean(capped)),
        "seeds": len(seeds),
    }


def _pm(v: list[float], pct: bool = False) -> str:
    unit = "%" if pct else ""
    sign = "+" if pct else ""
    return f"{v[0]:{sign}.{1 if pct else 3}f}{unit} ± {v[1]:.{1 if pct else 3}f}{unit}"


def table1_markdown(results: dict[str, Any]) -> str:
    """Table 1: ours (built-in segmenter), the oracle ablation and the paper's numbers."""
    ours, oracle = summarise(results, "builtin"), summarise(results, "oracle")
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


def _mean_curves(results: dict[str, Any]) -> dict[str, dict[str, list[float]]]:
    seeds = list(results["seeds"].values())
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


def _pick_examples(ds: BagDataset, out: Path, seed: int, k: int, n: int) -> list[dict[str, Any]]:
    """Test windows where the scene visibly matters: many rejections, and fusion moves the
    mean closer to the ground truth."""
    from intentnav.evaluation.experiments import fuse, scene_estimator
    from intentnav.labels import CITYSCAPES_PALETTE
    from intentnav.model.training import load_model
    from intentnav.scene.network import NetworkSegmenter

    test = ds.load("test")
    scene = ds.scene_inputs("test", test, out / "segment" / "builtin")
    est = scene_estimator(load_model(out / "gan" / f"seed{seed}" / "best.pt"), scene, k=k, seed=seed)
    res = fuse(est, test, scene, seed=seed, keep_rejected=True)
    assert res.rejected is not None
    plain = est.propose(test.past, k, seed)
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
    seg = NetworkSegmenter(est_weights(out))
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


def est_weights(out: Path) -> str:
    return json.loads((out / "segmenter" / "stage.json").read_text())["outputs"]["weights"]


def write_report(
    folder: Path,
    ds: BagDataset,
    out: Path,
    cfgs: dict[int, GanConfig],
    results: dict[str, Any],
    info: dict[str, Any],
    examples: int,
) -> Path:
    from intentnav.scene.network import NetworkSegmenter
    from intentnav.scene.traversability import traversability_map, traversable_indices
    from intentnav.viz.figures import (
        examples_figure,
        first_person_figure,
        min_k_figure,
        scene_figure,
    )

    folder.mkdir(parents=True, exist_ok=True)
    k = results["k"]
    seed0 = next(iter(cfgs))
    min_k_figure(_mean_curves(results), folder / "fig4_min_k.png")
    ex = _pick_examples(ds, out, seed0, k, examples)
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
    seg = NetworkSegmenter(est_weights(out))
    frame = ds.num_images("test") // 2
    image = ds.image("test", frame)
    probs = seg(image)
    trav = traversability_map(probs, traversable_indices(tuple(seg.labels), ("road", "sidewalk")))
    scene_figure(image, probs, tuple(seg.labels), trav, folder / "fig3_scene.png")

    ours = summarise(results, "builtin")
    oracle = summarise(results, "oracle")
    d = info["dataset"]
    s = info["segment"]
    paper = {"train": 5252, "val": 1308, "test": 1261}
    origin = "trained in this run" if info["segmenter"].get("trained") else "shipped weights"
    road, walk = (s["test_iou"].get(c, float("nan")) for c in ("road", "sidewalk"))
    lines = [
        "# intentnav: reproduction of Katuwandeniya et al., multi-modal scene-compliant intention estimation",
        "",
        "Generated by `intentnav reproduce`; every number below is computed by this run.",
        "",
        "## Table 1: prediction errors against the ground truth (test bag)",
        "",
        f"{ours['seeds']} seeds (mean ± std), k = {k}, one agent per window (min_k is per agent), 8 → 8 steps "
        f"at 0.5 s. *Scene* uses the built-in segmentation network on the RGB image; the oracle column "
        f"uses the simulator's ground-truth labels instead. The paper's numbers are on its own CARLA data: a "
        f"different dataset, shown for scale only.",
        "",
        table1_markdown(results),
        "",
        f"Rejection sampling: acceptance rate {ours['acceptance_rate']:.3f} (mean over windows), "
        f"{ours['proposals']:.1f} proposals per window, {ours['capped_windows']:.1f} windows per seed hit the "
        f"proposal cap (oracle: acceptance {oracle['acceptance_rate']:.3f}).",
        "",
        "## Fig. 4: min_k against k",
        "",
        "![min_k](fig4_min_k.png)",
        "",
    ]
    if ex:
        lines += [
            "## Fig. 5: examples",
            "",
            "Left: world frame, past (black), ground truth (green), accepted (red) and rejected (blue) samples, "
            "means in bold. Middle: projected onto the segmentation. Right: onto the camera image.",
            "",
            "![examples](fig5_examples.png)",
            "",
            "## Fig. 1: first-person view",
            "",
            "![first person](fig1_first_person.png)",
            "",
        ]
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
        "| stage | wall time | |",
        "|---|---|---|",
    ]
    for st in info["stages"]:
        lines.append(f"| {st['name']} | {st['wall_s']:.1f} s | {'cached' if st['cached'] else ''} |")
    lines += [
        "",
        "Configuration: `" + ", ".join(f"{a}={b}" for a, b in info["config"].items()) + "`",
        "",
        "Versions: `" + ", ".join(f"{a} {b}" for a, b in info["versions"].items()) + "`",
        "",
    ]
    md = "\n".join(lines)
    write_text(md, folder / "report.md")
    write_text(markdown_to_html(md), folder / "report.html")
    return folder / "report.md"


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
        f"{table1_markdown(results)}\n\nFull report: [{report_link}]({report_link}) "
        "(generated by `intentnav reproduce --publish`)."
    )
    replace_block(readme, README_BLOCK, content)


def publish(report: Path, results: Path, dest: Path, readme: Path = Path("README.md")) -> None:
    """Copy a reproduce report folder and its results.json to ``dest`` (replacing an earlier
    copy) and regenerate the README's results block from them."""
    remove_owned(dest, legacy=("report.md", "results.json"))
    shutil.copytree(report, dest, ignore=shutil.ignore_patterns("stage.json"))
    shutil.copy(results, dest / "results.json")
    (dest / MARKER).touch()
    update_readme(readme, json.loads(Path(results).read_text()), f"{dest}/report.md")
