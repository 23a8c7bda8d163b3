"""``intentnav benchmark eth-ucy``: the leave-one-out ETH/UCY splits with the standard protocol
(8 observed -> 12 predicted steps at 0.4 s, k = 20).

Each (scene, seed) piece trains in its own process and writes
``<results>/eth_ucy/runs/<scene>_s<seed>.json``; every invocation then merges all pieces on
disk into ``eth_ucy.json`` and ``eth_ucy.md``. Pieces with a result file are skipped unless
forced, so the long benchmark can be run a piece at a time.
"""

from __future__ import annotations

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
from intentnav.metrics import PROTOCOLS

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


@dataclass(frozen=True)
class Pieces:
    """Which (scene, seed) pieces to run and where: the options of both ETH/UCY suites."""

    data: Path  # ETH/UCY root
    scenes: tuple[str, ...]  # held-out scenes
    seeds: tuple[int, ...]  # training seeds
    results: Path  # tables and piece records
    runs: Path  # checkpoints
    steps: int | None = None  # training steps per run (None: GanConfig's)
    jobs: int = 1  # pieces in parallel, one thread each
    force: bool = False  # redo pieces that have a record

    def todo(self, suite: str) -> list[Job]:
        """The pieces of ``suite`` that still lack a result file (all if forced)."""
        return [
            {
                "data": str(self.data),
                "scene": scene,
                "seed": seed,
                "results": str(self.results),
                "runs": str(self.runs),
                "steps": self.steps,
            }
            for scene in self.scenes
            for seed in self.seeds
            if self.force or not piece_path(self.results, suite, f"{scene}_s{seed}").exists()
        ]


def run_suite(
    suite: str, worker: Callable[[Job], dict[str, Any]], merge: Callable[[Path], dict[str, Any]], pieces: Pieces
) -> dict[str, Any]:
    """Run the missing pieces of ``suite`` in ``pieces.jobs`` processes, then merge every
    piece on disk into the suite's table (and print it)."""
    todo = pieces.todo(suite)
    run_pieces(worker, todo, pieces.jobs, f"{suite} runs", lambda r: f"{r['scene']} seed {r['seed']}")
    table = merge(pieces.results)
    print((Path(pieces.results) / f"{suite}.md").read_text())
    return table


def checkpoint_path(job: Job) -> Path:
    return Path(job["runs"]) / f"{job['scene']}_s{job['seed']}" / "best.pt"


def run_one(job: Job) -> dict[str, Any]:
    """Train and evaluate one (scene, seed); runs in its own process."""
    import torch

    from intentnav.data.eth_ucy import EthUcy
    from intentnav.evaluation.experiments import evaluate_generator
    from intentnav.io import write_json
    from intentnav.model.config import GanConfig
    from intentnav.model.training import load_generator, train_run

    one_thread()
    adapter = EthUcy(job["data"], job["scene"], PROTOCOL["obs_len"], PROTOCOL["pred_len"])
    train, val, test = adapter.load("train"), adapter.load("val"), adapter.load("test")
    cfg = GanConfig(
        obs_len=PROTOCOL["obs_len"],
        pred_len=PROTOCOL["pred_len"],
        k=PROTOCOL["k"],
        seed=job["seed"],
        **({"steps": job["steps"]} if job["steps"] else {}),
    )
    run = train_run(cfg, train, val, checkpoint_path(job).parent, mode="overwrite")
    result, _ = evaluate_generator(load_generator(checkpoint_path(job)), test, PROTOCOL["k"], seed=0)
    result.pop("curve")
    record = {
        "scene": job["scene"],
        "seed": job["seed"],
        "config": cfg.to_dict(),
        "train_windows": len(train),
        "best_step": run.best_step,
        "train_wall_s": run.wall_s,
        "train_cpu_s": run.cpu_s,
        "seconds_per_step": run.wall_s / cfg.steps,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "test": result,
        "torch": torch.__version__,
        "machine": platform.machine(),
    }
    write_json(record, piece_path(job["results"], SUITE, f"{job['scene']}_s{job['seed']}"))
    return record


def run(pieces: Pieces) -> dict[str, Any]:
    """Train and evaluate the missing pieces, then merge all of them into the table."""
    return run_suite(SUITE, run_one, merge, pieces)


def merge(results: Path) -> dict[str, Any]:
    """Aggregate every piece into eth_ucy.json and eth_ucy.md (mean and spread over seeds)."""
    per_scene: dict[str, Any] = {}
    for scene, rs in by_scene(load_pieces(Path(results) / SUITE / "runs"), SCENES).items():
        entry: dict[str, Any] = {"seeds": sorted(r["seed"] for r in rs)}
        for proto in PROTOCOLS:
            entry[proto] = {m: stats([r["test"]["metrics"][proto][m] for r in rs]) for m in ("ade", "fde")}
        for key in ("train_wall_s", "train_cpu_s", "seconds_per_step", "peak_rss_mb"):
            entry[key] = stats([r[key] for r in rs])
        entry["steps"] = sorted({r["config"]["steps"] for r in rs})
        entry["sgan_20v_20"] = dict(zip(("ade", "fde"), SGAN_20V_20[scene], strict=True))
        per_scene[scene] = entry
    average: dict[str, Any] = {}
    if len(per_scene) == len(SCENES):
        for proto in PROTOCOLS:
            average[proto] = {
                m: float(np.mean([per_scene[s][proto][m]["mean"] for s in SCENES])) for m in ("ade", "fde")
            }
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
    return table


def markdown(table: dict[str, Any]) -> str:
    ref = table["sgan_cost_reference"]
    lines = [
        "# ETH/UCY leave-one-out benchmark",
        "",
        "8 observed → 12 predicted steps at 0.4 s, k = 20, ADE/FDE in metres, mean ± std over "
        "seeds. Generated by `intentnav benchmark eth-ucy`; do not edit by hand.",
        "",
        "| scene | seeds | joint min_20 ADE | joint min_20 FDE | SGAN-20V-20 (released) "
        "| per-agent min_20 ADE/FDE | random ADE/FDE | mean ADE/FDE | train wall (s) "
        "| train CPU (s) | CPU vs sgan | peak RSS (MB) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scene, e in table["scenes"].items():
        j, a = e["min_k_joint_window"], e["min_k_per_agent"]
        lines.append(
            f"| {scene} | {len(e['seeds'])} | {fmt(j['ade'])} | {fmt(j['fde'])} "
            f"| {e['sgan_20v_20']['ade']:.2f}/{e['sgan_20v_20']['fde']:.2f} "
            f"| {a['ade']['mean']:.3f}/{a['fde']['mean']:.3f} "
            f"| {e['random']['ade']['mean']:.3f}/{e['random']['fde']['mean']:.3f} "
            f"| {e['mean']['ade']['mean']:.3f}/{e['mean']['fde']['mean']:.3f} "
            f"| {e['train_wall_s']['mean']:.0f} | {e['train_cpu_s']['mean']:.0f} "
            f"| {e['train_cpu_s']['mean'] / ref['cpu_s']:.3f} | {e['peak_rss_mb']['max']:.0f} |"
        )
    av = table["average"]
    if av:
        j, a = av["min_k_joint_window"], av["min_k_per_agent"]
        lines.append(
            f"| **average** | | {j['ade']:.3f} | {j['fde']:.3f} "
            f"| {av['sgan_20v_20']['ade']:.2f}/{av['sgan_20v_20']['fde']:.2f} "
            f"| {a['ade']:.3f}/{a['fde']:.3f} "
            f"| {av['random']['ade']:.3f}/{av['random']['fde']:.3f} "
            f"| {av['mean']['ade']:.3f}/{av['mean']['fde']:.3f} | | | | |"
        )
    lines += [
        "",
        f"CPU vs sgan: our training CPU time over sgan's {ref['steps']} steps × "
        f"{ref['seconds_per_step']} s/step = {ref['cpu_s']:.0f} s (sgan's official code measured "
        "on this machine). Joint min_20 is Social-GAN's protocol (errors summed over a window's "
        "agents per sample, best sample per window); per-agent min_20 picks the best sample per "
        "agent.",
        "",
    ]
    return "\n".join(lines)
