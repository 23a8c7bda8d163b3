"""Benchmarks whose numbers are committed under ``benchmarks/results/``.

``eth-ucy``: trains and evaluates the leave-one-out ETH/UCY splits with the standard protocol
(8 observed -> 12 predicted steps at 0.4 s, k = 20). Each (scene, seed) run is a separate
process (so its peak memory is its own) and writes ``eth_ucy/runs/<scene>_s<seed>.json``;
every invocation then merges all run files into ``eth_ucy.json`` and ``eth_ucy.md``. Runs with
a result file are skipped unless forced, so a long benchmark can be done a piece at a time.

``inference``: median latency of sampling k = 20 futures for 1 and for 64 windows.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import platform
import resource
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from intentnav.evaluation.experiments import evaluate_generator, write_json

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
DEFAULT_STEPS = 8000
PROTOCOL = {"obs_len": 8, "pred_len": 12, "dt": 0.4, "k": 20}


def _run_one(job: dict[str, Any]) -> dict[str, Any]:
    """Train and evaluate one (scene, seed); runs in its own process."""
    from intentnav.data.eth_ucy import EthUcy
    from intentnav.model.config import GanConfig
    from intentnav.model.training import Trainer, load_generator, set_threads

    set_threads(1)
    adapter = EthUcy(job["data"], job["scene"], PROTOCOL["obs_len"], PROTOCOL["pred_len"])
    train, val, test = adapter.load("train"), adapter.load("val"), adapter.load("test")
    cfg = GanConfig(
        obs_len=PROTOCOL["obs_len"],
        pred_len=PROTOCOL["pred_len"],
        k=PROTOCOL["k"],
        steps=job["steps"],
        seed=job["seed"],
    )
    out = Path(job["runs"]) / f"{job['scene']}_s{job['seed']}"
    for name in ("last.pt", "best.pt"):
        (out / name).unlink(missing_ok=True)
    trainer = Trainer(cfg, train, val, out)
    w0, c0 = time.perf_counter(), time.process_time()
    trainer.train()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    model = load_generator(out / "best.pt")
    result, _ = evaluate_generator(model, test, PROTOCOL["k"], seed=0)
    result.pop("curve")
    record = {
        "scene": job["scene"],
        "seed": job["seed"],
        "config": cfg.to_dict(),
        "train_windows": len(train),
        "best_step": min(trainer.state.history, key=lambda h: h["val_ade"])["step"],
        "train_wall_s": wall,
        "train_cpu_s": cpu,
        "seconds_per_step": wall / cfg.steps,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "test": result,
        "torch": torch.__version__,
        "machine": platform.machine(),
    }
    write_json(
        record, Path(job["results"]) / "eth_ucy" / "runs" / f"{job['scene']}_s{job['seed']}.json"
    )
    return record


def run_eth_ucy(
    data: Path,
    scenes: list[str],
    seeds: list[int],
    steps: int | None,
    results: Path,
    runs: Path,
    jobs: int = 1,
    force: bool = False,
) -> dict[str, Any]:
    from tqdm import tqdm

    todo = []
    for scene in scenes:
        for seed in seeds:
            path = results / "eth_ucy" / "runs" / f"{scene}_s{seed}.json"
            if force or not path.exists():
                todo.append(
                    {"data": str(data), "scene": scene, "seed": seed, "results": str(results),
                     "runs": str(runs), "steps": steps or DEFAULT_STEPS}
                )  # fmt: skip
    if todo:
        ctx = mp.get_context("spawn")
        with (
            ctx.Pool(max(1, jobs), maxtasksperchild=1) as pool,
            tqdm(total=len(todo), desc="eth-ucy runs", unit="run") as bar,
        ):
            for rec in pool.imap_unordered(_run_one, todo):
                m = rec["test"]["metrics"]["min_k_joint_window"]
                bar.write(
                    f"{rec['scene']} seed {rec['seed']}: joint min_20 "
                    f"{m['ade']:.3f}/{m['fde']:.3f}, {rec['train_wall_s']:.0f} s"
                )
                bar.update(1)
    table = merge_eth_ucy(results)
    print((results / "eth_ucy.md").read_text())
    return table


def _stats(values: list[float]) -> dict[str, float]:
    return {
        "mean": float(np.mean(values)),
        "std": float(np.std(values)),
        "min": float(np.min(values)),
        "max": float(np.max(values)),
        "n": len(values),
    }


def merge_eth_ucy(results: Path) -> dict[str, Any]:
    """Aggregate every run file into eth_ucy.json and eth_ucy.md (mean and spread over seeds)."""
    from intentnav.data.eth_ucy import SCENES
    from intentnav.evaluation.metrics import PROTOCOLS

    runs = [
        json.loads(p.read_text()) for p in sorted((results / "eth_ucy" / "runs").glob("*.json"))
    ]
    per_scene: dict[str, Any] = {}
    for scene in SCENES:
        rs = [r for r in runs if r["scene"] == scene]
        if not rs:
            continue
        entry: dict[str, Any] = {"seeds": sorted(r["seed"] for r in rs)}
        for proto in PROTOCOLS:
            entry[proto] = {
                m: _stats([r["test"]["metrics"][proto][m] for r in rs]) for m in ("ade", "fde")
            }
        for key in ("train_wall_s", "train_cpu_s", "seconds_per_step", "peak_rss_mb"):
            entry[key] = _stats([r[key] for r in rs])
        entry["steps"] = sorted({r["config"]["steps"] for r in rs})
        entry["sgan_20v_20"] = dict(zip(("ade", "fde"), SGAN_20V_20[scene], strict=True))
        per_scene[scene] = entry
    average: dict[str, Any] = {}
    if len(per_scene) == len(SCENES):
        for proto in PROTOCOLS:
            average[proto] = {
                m: float(np.mean([per_scene[s][proto][m]["mean"] for s in SCENES]))
                for m in ("ade", "fde")
            }
        average["sgan_20v_20"] = {
            m: float(np.mean([SGAN_20V_20[s][i] for s in SCENES]))
            for i, m in enumerate(("ade", "fde"))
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
    write_json(table, results / "eth_ucy.json")
    (results / "eth_ucy.md").write_text(_markdown(table))
    return table


def _markdown(table: dict[str, Any]) -> str:
    def f(stat: dict[str, float]) -> str:
        return f"{stat['mean']:.3f} ± {stat['std']:.3f}" if stat["n"] > 1 else f"{stat['mean']:.3f}"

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
            f"| {scene} | {len(e['seeds'])} | {f(j['ade'])} | {f(j['fde'])} "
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


def _median_ms(fn: Any, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def run_inference(results: Path, repeats: int = 300) -> dict[str, Any]:
    """Median latency (ms, one thread) of k = 20 samples for 1 and 64 windows, 8 -> 12 steps."""
    from intentnav.model.config import GanConfig
    from intentnav.model.generator import Generator, sample_futures

    torch.set_num_threads(1)
    model = Generator(GanConfig(obs_len=8, pred_len=12)).eval()
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {"threads": 1, "k": 20, "repeats": repeats, "torch": torch.__version__}
    for w in (1, 64):
        past = np.cumsum(rng.normal(0, 0.3, (w, 8, 2)), axis=1)
        out[f"median_ms_{w}_window{'s' if w > 1 else ''}"] = _median_ms(
            lambda p=past: sample_futures(model, p, 20, seed=0), repeats
        )
    write_json(out, results / "inference.json")
    print(json.dumps(out, indent=2))
    return out
