"""``intentnav benchmark eth-ucy``: the leave-one-out ETH/UCY splits with the standard protocol
(8 observed -> 12 predicted steps at 0.4 s, k = 20).

Each (model, scene, seed) piece trains in its own process and writes
``<results>/eth_ucy/runs/<model>_<scene>_s<seed>.json``; every invocation then merges all pieces
on disk into ``eth_ucy.json`` and ``eth_ucy.md``. Pieces with a result file are skipped unless
forced, so the long benchmark can be run a piece at a time, across sessions and machines (the
records are committed). A row none of whose pieces is on disk keeps the replaced table's
numbers, marked as carried.
"""

from __future__ import annotations

import json
import platform
import resource
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.benchmarks.runner import (
    Job,
    by_scene,
    fmt,
    load_pieces,
    one_thread,
    piece_path,
    run_pieces,
    stats,
    write_table,
)
from intentnav.data.eth_ucy import SCENES
from intentnav.io import replace_block
from intentnav.metrics import PROTOCOLS
from intentnav.model.config import GanConfig

SUITE = "eth_ucy"
# Social-GAN's released SGAN-20V-20 models (agrimgupta92/sgan@691231e MODEL_ZOO.md, joint
# per-window min_20), as listed in ../shared/data/eth_ucy/ANCHORS.md.
SGAN_20V_20 = {
    "eth": (0.71, 1.29),
    "hotel": (0.48, 1.02),
    "univ": (0.56, 1.18),
    "zara1": (0.34, 0.69),
    "zara2": (0.31, 0.64),
}
# The official sgan code on this machine (CPU, torch 2.13): seconds per generator step at
# batch 64, k = 20 (issue 2); its training script defaults to 10 000 iterations.
SGAN_SECONDS_PER_STEP = 0.47
SGAN_STEPS = 10_000
PROTOCOL: dict[str, Any] = {"obs_len": 8, "pred_len": 12, "dt": 0.4, "k": 20}


# The flow's training steps on ETH/UCY: 30 000 (FlowConfig's default) -> 50 000 lowered per-agent
# min_20 ADE by 1.8 / 2.2 % on eth's / zara1's validation splits within the 10 CPU-minute budget
# (DEVELOPERS.md); the default stays for the smaller wheelchair bags and reproduce's budget.
FLOW_STEPS = 50_000
# Its context holds the 4 nearest other agents of the window (FlowConfig.neighbours): per-agent
# min_20 ADE / FDE -1.3 / -4.0 % on eth's validation split, -1.6 / -3.5 % on zara1's, at 15 000
# steps and the same cost (DEVELOPERS.md). The wheelchair has no neighbours: its default is 0.
FLOW_NEIGHBOURS = 4
MODELS = ("gan", "flow", "sgan")  # sgan: GanConfig.sgan_20v_20, 200 epochs as sgan's train.py
BASELINES = ("noisy_cv", "cv")
ROWS = ("paper", "flow", "sgan", "gan", *BASELINES)  # a scene's rows, in the table's order
# The ablation of the replica (issue 12): each row is sgan_20v_20 with the GanConfig fields of one
# of intentnav's GAN's departures from it set to GanConfig's defaults (its values live there only).
DEPARTURES = {
    "rotation": ("augment_rotation",),
    "scale": ("augment_scale",),
    "lr": ("g_lr",),
    "batch": ("batch_unit", "batch_size"),
    "steps": ("steps",),
}
ABLATION = tuple(f"sgan-{name}" for name in DEPARTURES)
CHOICES = (*MODELS, *ABLATION)  # what --models takes


def paper_pieces() -> str | None:
    """The ablation row whose pieces are the paper's GAN as ``reproduce`` trains it
    (``GanConfig.paper``: the replica with the ``GanConfig.ADOPTED`` departures), or None when
    no single row is (more than one departure adopted: that model has no pieces yet)."""
    rows = [f"sgan-{n}" for n, f in DEPARTURES.items() if set(f) == set(GanConfig.ADOPTED)]
    return rows[0] if rows else None


# The table's rows in order, each read from the pieces of one --models value
SOURCES = {"paper": paper_pieces(), "flow": "flow", "sgan": "sgan", "gan": "gan"}


@dataclass(frozen=True)
class Pieces:
    """Which (model, scene, seed) pieces to run and where: the options of both ETH/UCY suites."""

    data: Path  # ETH/UCY root
    scenes: tuple[str, ...]  # held-out scenes
    seeds: tuple[int, ...]  # training seeds
    results: Path  # tables and piece records
    runs: Path  # checkpoints
    models: tuple[str, ...] = ("flow",)  # motion models to train and score
    steps: int | None = None  # training steps per run (None: the model's default)
    jobs: int = 1  # pieces in parallel, one thread each
    force: bool = False  # redo pieces that have a record
    rescore: bool = False  # re-evaluate recorded pieces from their checkpoints (no training)
    merge_only: bool = False  # only merge the piece records on disk into the table (nothing trained)

    def todo(self, suite: str) -> list[Job]:
        """The pieces of ``suite`` that still lack a result file (all if forced or rescored;
        none with ``merge_only``)."""
        if self.merge_only:
            return []
        return [
            {
                "data": str(self.data),
                "model": model,
                "scene": scene,
                "seed": seed,
                "results": str(self.results),
                "runs": str(self.runs),
                "steps": self.steps,
                "rescore": self.rescore,
            }
            for model in self.models
            for scene in self.scenes
            for seed in self.seeds
            if self.force
            or self.rescore
            or not piece_path(self.results, suite, piece_name(model, scene, seed)).exists()
        ]


def piece_name(model: str, scene: str, seed: int) -> str:
    return f"{model}_{scene}_s{seed}"


def run_suite(
    suite: str, worker: Callable[[Job], dict[str, Any]], merge: Callable[[Path], dict[str, Any]], pieces: Pieces
) -> dict[str, Any]:
    """Run the missing pieces of ``suite`` in ``pieces.jobs`` processes, then merge every
    piece on disk into the suite's table (and print it)."""
    todo = pieces.todo(suite)
    run_pieces(worker, todo, pieces.jobs, f"{suite} runs", lambda r: f"{r['model']} {r['scene']} seed {r['seed']}")
    table = merge(pieces.results)
    print((Path(pieces.results) / f"{suite}.md").read_text())
    return table


def checkpoint_path(job: Job) -> Path:
    """The checkpoint a piece is scored with: the best-validation one, but for ``sgan`` and its
    ablation the final one, as sgan's evaluate_model.py scores ``g_state`` (the last saved
    generator)."""
    name = "last.pt" if job["model"].startswith("sgan") else "best.pt"
    return Path(job["runs"]) / job["model"] / f"{job['scene']}_s{job['seed']}" / name


def model_config(job: Job, train_groups: int) -> Any:
    """The config of a piece: the model's defaults at the ETH/UCY protocol; for ``sgan``
    Social-GAN's configuration trained for its 200 epochs of ``train_groups`` sequences, and for
    ``sgan-<departure>`` the same with that departure's fields at GanConfig's defaults."""
    from intentnav.model.flow import FlowConfig

    common = {"obs_len": PROTOCOL["obs_len"], "pred_len": PROTOCOL["pred_len"], "k": PROTOCOL["k"], "seed": job["seed"]}
    if job["model"].startswith("sgan"):
        sgan = GanConfig.sgan_20v_20(**common)
        steps = sgan.epoch_steps(train_groups)
        if job["model"] != "sgan":
            departure = {f: getattr(GanConfig(), f) for f in DEPARTURES[job["model"].removeprefix("sgan-")]}
            sgan = sgan.replace(**departure)
            steps = departure.get("steps", steps)
        steps = job["steps"] or steps
        return sgan.replace(steps=steps, val_every=max(1, steps // 8))
    if job["model"] == "flow":
        return FlowConfig(**common, steps=job["steps"] or FLOW_STEPS, neighbours=FLOW_NEIGHBOURS)
    return GanConfig(**common, **({"steps": job["steps"]} if job["steps"] else {}))


def _progress(steps: int) -> Callable[[int], Callable[[int, dict[str, float]], None]]:
    """train_run's progress: training is about 95 % of a piece, scoring the rest."""
    from intentnav.process import report_fraction

    def start(first_step: int) -> Callable[[int, dict[str, float]], None]:
        report_fraction(0.95 * first_step / steps, resumed=True)
        return lambda step, _: report_fraction(0.95 * step / steps)

    return start


def run_one(job: Job) -> dict[str, Any]:
    """Train (unless rescoring a recorded piece) and evaluate one (model, scene, seed), with
    the baselines on the same test windows; runs in its own process."""
    import torch

    from intentnav.data.eth_ucy import EthUcy
    from intentnav.evaluation.experiments import evaluate_baselines, evaluate_model
    from intentnav.io import write_json
    from intentnav.model.training import load_model, train_run

    one_thread()
    adapter = EthUcy(job["data"], job["scene"], PROTOCOL["obs_len"], PROTOCOL["pred_len"])
    train, val, test = adapter.load("train"), adapter.load("val"), adapter.load("test")
    cfg = model_config(job, train.num_groups)
    path = piece_path(job["results"], SUITE, piece_name(job["model"], job["scene"], job["seed"]))
    if job.get("rescore") and path.exists() and checkpoint_path(job).exists():
        record = json.loads(path.read_text())  # training as recorded; only the scores are redone
    else:
        # An interrupted piece resumes from its last.pt (same config), so a stopped run loses nothing.
        run = train_run(cfg, train, val, checkpoint_path(job).parent, mode="auto", progress=_progress(cfg.steps))
        record = {
            "model": job["model"],
            "scene": job["scene"],
            "seed": job["seed"],
            "config": cfg.to_dict(),
            "train_windows": len(train),
            "best_step": run.best_step,
            "train_wall_s": run.state.wall_s,  # over every run that made it, resumes included
            "train_cpu_s": run.state.cpu_s,
            "seconds_per_step": run.state.wall_s / cfg.steps,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "torch": torch.__version__,
            "machine": platform.machine(),
        }
    model = load_model(checkpoint_path(job))
    result, _ = evaluate_model(model, test, PROTOCOL["k"], seed=job["seed"])
    result.pop("curve")
    record["test"] = result
    # The validation split too: where a departure of the ablation is chosen (never the test).
    record["val"] = evaluate_model(model, val, PROTOCOL["k"], seed=job["seed"], calibrate=False)[0]
    record["val"].pop("curve")
    # Noise of the baseline drawn with the piece's seed: its spread over seeds is sampling noise.
    baselines = evaluate_baselines(test, val, PROTOCOL["k"], seed=job["seed"])
    for b in baselines.values():
        b.pop("curve")
    record["baselines"] = baselines
    write_json(record, path)
    return record


def run(pieces: Pieces) -> dict[str, Any]:
    """Train and evaluate the missing pieces, then merge all of them into the table."""
    return run_suite(SUITE, run_one, merge, pieces)


COLUMNS = ("min_k_joint_window", "min_k_per_agent", "random", "mean")  # the table's order


def _scores(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean and spread over seeds of every protocol and the calibration of some results."""
    out: dict[str, Any] = {
        proto: {m: stats([r["metrics"][proto][m] for r in results]) for m in ("ade", "fde")} for proto in PROTOCOLS
    }
    nll = [r["calibration"]["kde_nll"] for r in results]
    out["kde_nll"] = stats(nll) if None not in nll else None
    out["backwards_share"] = stats([r["calibration"]["backwards_share"] for r in results])
    return out


def merge(results: Path) -> dict[str, Any]:
    """Aggregate every piece into eth_ucy.json and eth_ucy.md (mean and spread over seeds):
    per scene, each model trained, the two baselines and SGAN-20V-20's released numbers."""
    records = load_pieces(Path(results) / SUITE / "runs")
    previous = _previous_scenes(Path(results))
    per_scene: dict[str, Any] = {}
    recorded = by_scene(records, SCENES)
    for scene in SCENES:
        rs = recorded.get(scene, [])
        if not rs and scene not in previous:
            continue
        entry: dict[str, Any] = {}
        for model, source in SOURCES.items():
            mine = [r for r in rs if r.get("model", "gan") == source]
            if not mine:
                continue
            entry[model] = {"seeds": sorted(r["seed"] for r in mine), **_scores([r["test"] for r in mine])}
            for key in ("train_wall_s", "train_cpu_s", "seconds_per_step", "peak_rss_mb"):
                entry[model][key] = stats([r[key] for r in mine])
            entry[model]["steps"] = sorted({r["config"]["steps"] for r in mine})
            if model == "flow":
                entry[model]["neighbours"] = sorted({r["config"].get("neighbours", 0) for r in mine})
                entry[model]["basis"] = sorted({r["config"].get("basis", 0) for r in mine})
        # The baselines depend only on the seed: one per seed, whichever model's piece holds it.
        with_baselines = list({r["seed"]: r for r in rs if "baselines" in r}.values())
        for name in BASELINES:
            if with_baselines:
                entry[name] = {
                    "seeds": sorted(r["seed"] for r in with_baselines),
                    **_scores([r["baselines"][name] for r in with_baselines]),
                }
        if with_baselines:
            entry["noisy_cv"]["fitted"] = with_baselines[0]["baselines"]["noisy_cv"]["fitted"]
        # A row whose pieces are not on disk stays as the replaced table had it, marked so; so
        # does a baseline the replaced table had measured on more seeds than the pieces on disk.
        for name in ROWS:
            old = previous.get(scene, {}).get(name)
            fewer = name in BASELINES and old and set(entry.get(name, {}).get("seeds", [])) < set(old["seeds"])
            if old and (name not in entry or fewer):
                entry[name] = {**old, "carried": True}
        entry = {name: entry[name] for name in ROWS if name in entry}
        entry["sgan_20v_20"] = dict(zip(("ade", "fde"), SGAN_20V_20[scene], strict=True))
        per_scene[scene] = entry
    average: dict[str, Any] = {}
    for name in ROWS:
        if len(per_scene) == len(SCENES) and all(name in e for e in per_scene.values()):
            average[name] = {
                proto: {
                    m: float(np.mean([e[name][proto][m]["mean"] for e in per_scene.values()])) for m in ("ade", "fde")
                }
                for proto in PROTOCOLS
            }
    if len(per_scene) == len(SCENES):
        average["sgan_20v_20"] = {
            m: float(np.mean([SGAN_20V_20[s][i] for s in SCENES])) for i, m in enumerate(("ade", "fde"))
        }
    table = {
        "protocol": PROTOCOL,
        "sgan_cost_reference": {
            "seconds_per_step": SGAN_SECONDS_PER_STEP,
            "steps": SGAN_STEPS,
            "cpu_s": SGAN_SECONDS_PER_STEP * SGAN_STEPS,
        },
        "scenes": per_scene,
        "average": average,
    }
    write_table(results, SUITE, table, markdown(table))
    if Path(results).resolve() == Path("benchmarks/results").resolve() and average:
        replace_block(Path("docs/benchmarks.md"), "eth-ucy-results", readme_summary(table))
    if any(r.get("model") in ABLATION for r in records):
        from intentnav.viz.figures import ablation_figure

        ablation = merge_ablation(records)
        if "sgan" in ablation["rows"]:
            ablation_figure(ablation, Path(results) / f"{SUITE}_ablation.png")
        write_table(results, f"{SUITE}_ablation", ablation, ablation_markdown(ablation))
    return table


SPLITS = ("val", "test")


def merge_ablation(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The replica and each departure: joint min_20 ADE / FDE per scene and split (mean and
    spread over seeds), the five-scene averages, and whether a departure beats the replica on
    every scene's validation split, the rule for keeping it; beside them the per-agent min_20
    ADE and, on the test scenes, the KDE NLL and the share of samples > 90° off heading."""
    rows: dict[str, Any] = {}
    for model in ("sgan", *ABLATION):
        mine = [r for r in records if r.get("model") == model and "val" in r]
        if not mine:
            continue
        scenes: dict[str, Any] = {}
        for scene, rs in by_scene(mine, SCENES).items():
            scenes[scene] = {"seeds": sorted(r["seed"] for r in rs)}
            for split in SPLITS:
                scenes[scene][split] = {
                    m: stats([r[split]["metrics"]["min_k_joint_window"][m] for r in rs]) for m in ("ade", "fde")
                }
                scenes[scene][split]["per_agent_ade"] = stats(
                    [r[split]["metrics"]["min_k_per_agent"]["ade"] for r in rs]
                )
            # Calibration is scored on the test scenes only (1000 samples per window).
            scenes[scene]["test"].update(
                {c: stats([r["test"]["calibration"][c] for r in rs]) for c in ("kde_nll", "backwards_share")}
            )
        row: dict[str, Any] = {"scenes": scenes}
        if len(scenes) == len(SCENES):
            row["average"] = {
                split: {m: float(np.mean([e[split][m]["mean"] for e in scenes.values()])) for m in ("ade", "fde")}
                for split in SPLITS
            }
        rows[model] = row
    base = rows.get("sgan", {"scenes": {}})
    for model in ABLATION:
        if model not in rows:
            continue
        row = rows[model]
        config = next(r["config"] for r in records if r.get("model") == model)
        row["fields"] = {f: config[f] for f in DEPARTURES[model.removeprefix("sgan-")]}
        shared = [s for s in SCENES if s in row["scenes"] and s in base["scenes"]]
        row["change_pct"] = {
            s: {
                split: 100 * (row["scenes"][s][split]["ade"]["mean"] / base["scenes"][s][split]["ade"]["mean"] - 1)
                for split in SPLITS
            }
            for s in shared
        }
        # None until both have all five scenes: the rule needs every validation split.
        row["better_on_every_val"] = (
            all(c["val"] < 0 for c in row["change_pct"].values()) if len(shared) == len(SCENES) else None
        )
    return {"protocol": PROTOCOL, "rows": rows}


def ablation_markdown(table: dict[str, Any]) -> str:
    rows = table["rows"]
    lines = [
        "# The SGAN-20V-20 replica, one departure at a time",
        "",
        "Each row is `GanConfig.sgan_20v_20` with the fields of one of intentnav's GAN's departures from "
        "it set to `GanConfig`'s defaults. Joint min_20 ADE / FDE (Social-GAN's protocol) in metres, "
        "mean ± std of the ADE over seeds (n), the final generator, k = 20. *val*: each leave-one-out "
        "training's validation split, where a departure is chosen: kept only if it beats the replica on "
        "all five. *test*: the held-out scene, reported only. Generated by `intentnav benchmark eth-ucy "
        "--models sgan " + " ".join(ABLATION) + "`; do not edit by hand.",
        "",
        *([f"![each departure against the replica, per scene]({SUITE}_ablation.png)", ""] if "sgan" in rows else []),
        "| row | fields | split | " + " | ".join(SCENES) + " | average | average ADE vs replica "
        "| better on every val split |",
        "|---|---|---|" + "---|" * len(SCENES) + "---|---|---|",
    ]
    for model, row in rows.items():
        fields = ", ".join(f"{k} {v}" for k, v in row.get("fields", {}).items()) or "the replica"
        for split in SPLITS:
            cells = []
            for scene in SCENES:
                e = row["scenes"].get(scene)
                cells.append(f"{fmt(e[split]['ade'])} / {e[split]['fde']['mean']:.3f} ({len(e['seeds'])})" if e else "")
            av = row.get("average", {}).get(split)
            average = f"{av['ade']:.3f} / {av['fde']:.3f}" if av else ""
            base = rows.get("sgan", {}).get("average", {}).get(split)
            change = f"{100 * (av['ade'] / base['ade'] - 1):+.1f} %" if av and base and model != "sgan" else ""
            rule = row.get("better_on_every_val")
            verdict = "" if split == "test" or model == "sgan" else {None: "–", True: "yes", False: "no"}[rule]
            first = split == SPLITS[0]
            lines.append(
                f"| {model if first else ''} | {fields if first else ''} | {split} | "
                + " | ".join(cells)
                + f" | {average} | {change} | {verdict} |"
            )
    lines += [
        "",
        "The same runs under the per-agent protocol (min_20 ADE, each agent's best sample on its own, "
        "mean ± std over seeds) and, on the test scenes, their calibration: Trajectron++'s KDE negative "
        "log-likelihood of the ground truth (nats, 1000 samples per window) and the share of samples "
        "heading more than 90° away from the last observed heading.",
        "",
        "| row | split | " + " | ".join(SCENES) + " |",
        "|---|---|" + "---|" * len(SCENES),
    ]
    for model, row in rows.items():
        for split in SPLITS:
            cells = []
            for scene in SCENES:
                e = row["scenes"].get(scene)
                cell = fmt(e[split]["per_agent_ade"]) if e else ""
                if e and split == "test":
                    cell += (
                        f", NLL {e[split]['kde_nll']['mean']:.2f}, {100 * e[split]['backwards_share']['mean']:.1f} %"
                    )
                cells.append(cell)
            lines.append(f"| {model if split == SPLITS[0] else ''} | {split} | " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def _previous_scenes(results: Path) -> dict[str, Any]:
    """The per-scene rows of the table a merge replaces (none if there is none)."""
    path = results / f"{SUITE}.json"
    return json.loads(path.read_text())["scenes"] if path.exists() else {}


def readme_summary(table: dict[str, Any]) -> str:
    """The README's ETH/UCY block: the five-scene averages of every model and baseline."""
    av = table["average"]
    lines = [
        "Five-scene averages of `benchmarks/results/eth_ucy.md` (ADE / FDE in metres, k = 20; "
        "generated by `intentnav benchmark eth-ucy`, not typed):",
        "",
        "| model | joint min_20 (SGAN's protocol) | per-agent min_20 | random sample | mean of samples |",
        "|---|---|---|---|---|",
    ]
    for name, e in av.items():
        if name == "sgan_20v_20":
            lines.append(f"| SGAN-20V-20 (released models) | {e['ade']:.2f} / {e['fde']:.2f} | | | |")
        else:
            cells = " | ".join(f"{e[p]['ade']:.3f} / {e[p]['fde']:.3f}" for p in COLUMNS)
            lines.append(f"| {LABELS[name]} | {cells} |")
    return "\n".join(lines)


LABELS = {
    "paper": "the paper's GAN (the replica, "
    + ", ".join(f"{f} {getattr(GanConfig, f)}" for f in GanConfig.ADOPTED)
    + ")",
    "gan": "GAN, intentnav's settings",
    "flow": "flow (intentnav)",
    "sgan": "SGAN-20V-20 replica",
    "noisy_cv": "noisy CV",
    "cv": "CV (k = 1)",
}


def _pair(e: dict[str, Any], proto: str) -> str:
    return f"{fmt(e[proto]['ade'])} / {fmt(e[proto]['fde'])}"


def markdown(table: dict[str, Any]) -> str:
    ref = table["sgan_cost_reference"]
    lines = [
        "# ETH/UCY leave-one-out benchmark",
        "",
        "8 observed → 12 predicted steps at 0.4 s, k = 20, ADE / FDE in metres, mean ± std over "
        "seeds (baselines: over the pieces' sampling seeds). Generated by `intentnav benchmark "
        "eth-ucy`; do not edit by hand.",
        "",
        "| scene | model | seeds | joint min_20 (SGAN's protocol) | per-agent min_20 | random sample "
        "| mean of samples | KDE NLL (nats) | samples > 90° off heading | train CPU (s) | CPU vs sgan |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scene, entry in table["scenes"].items():
        first = True
        for name in ROWS:
            if name not in entry:
                continue
            e = entry[name]
            nll = "–" if e["kde_nll"] is None else fmt(e["kde_nll"])
            cpu = f"{e['train_cpu_s']['mean']:.0f}" if "train_cpu_s" in e else ""
            ratio = f"{e['train_cpu_s']['mean'] / ref['cpu_s']:.3f}" if "train_cpu_s" in e else ""
            carried = " †" if e.get("carried") else ""
            lines.append(
                f"| {scene if first else ''} | {LABELS[name]} | {len(e['seeds'])}{carried} "
                f"| {_pair(e, 'min_k_joint_window')} | {_pair(e, 'min_k_per_agent')} | {_pair(e, 'random')} "
                f"| {_pair(e, 'mean')} | {nll} | {100 * e['backwards_share']['mean']:.1f} % | {cpu} | {ratio} |"
            )
            first = False
        s = entry["sgan_20v_20"]
        lines.append(f"| | SGAN-20V-20 (released) | | {s['ade']:.2f} / {s['fde']:.2f} | | | | | | | |")
    av = table["average"]
    for name, e in av.items():
        if name == "sgan_20v_20":
            lines.append(f"| **average** | SGAN-20V-20 (released) | | {e['ade']:.2f} / {e['fde']:.2f} | | | | | | | |")
            continue
        cells = " | ".join(f"{e[p]['ade']:.3f} / {e[p]['fde']:.3f}" for p in COLUMNS)
        lines.append(f"| **average** | {LABELS[name]} | | {cells} | | | | |")
    flow = [e["flow"] for e in table["scenes"].values() if "flow" in e]
    if flow:
        steps = sorted({x for e in flow for x in e["steps"]})
        # A row merged before the table recorded them says nothing: not "single-agent".
        near = sorted({x for e in flow for x in e["neighbours"]}) if all("neighbours" in e for e in flow) else None
        basis = sorted({x for e in flow for x in e.get("basis", [0])})
        lines += [
            "",
            f"intentnav's flow: {' / '.join(f'{x:,}' for x in steps)} training steps; "
            + ("neighbours in its context not recorded" if near is None else "single-agent" if near == [0]
               else f"the {' / '.join(map(str, near))} nearest other agents of its window in its context "
               "(`FlowConfig.neighbours`)")
            + ("" if basis == [0] else f"; sampled on the training futures' top {' / '.join(map(str, basis))} "
               "principal components (`FlowConfig.basis`)")
            + ".",
        ]  # fmt: skip
    lines += [
        "",
        "The paper's GAN is `reproduce`'s (`GanConfig.paper`): the SGAN-20V-20 replica with the "
        "departures its ablation adopted (`eth_ucy_ablation.md`), so its pieces are that ablation "
        "row's. intentnav's settings are `GanConfig`'s defaults, the GAN before the replica.",
        "",
        "Joint min_20 is Social-GAN's protocol (errors summed over a window's agents per sample, best "
        "sample per window); per-agent min_20 picks the best sample per agent. CV predicts one "
        "trajectory, so all its columns are that one. Noisy CV: the last displacement rotated by "
        "N(0, σ_θ) and scaled by exp(N(0, σ_s)), σ fitted on the validation split (per-agent min_20 "
        "ADE + FDE). KDE NLL: Trajectron++'s, from 1000 samples on 300 test windows (lower is better); "
        "the share of samples heading more than 90° from the last observed heading shows "
        "over-dispersion. "
        f"CPU vs sgan: training CPU time over sgan's {ref['steps']} steps × {ref['seconds_per_step']} s/step "
        f"= {ref['cpu_s']:.0f} s (sgan's official code measured on this machine).",
        "",
    ]
    if any(e.get("carried") for entry in table["scenes"].values() for e in entry.values()):
        lines[-1:-1] = [
            "† Carried from the table this one replaced: that row's piece records "
            "(`eth_ucy/runs/`) were not on the machine that merged this one.",
            "",
        ]
    return "\n".join(lines)
