"""Benchmarks whose numbers are committed under ``benchmarks/results/``.

``eth-ucy``: trains and evaluates the leave-one-out ETH/UCY splits with the standard protocol
(8 observed -> 12 predicted steps at 0.4 s, k = 20). Each (scene, seed) run is a separate
process (so its peak memory is its own) and writes ``eth_ucy/runs/<scene>_s<seed>.json``;
every invocation then merges all run files into ``eth_ucy.json`` and ``eth_ucy.md``. Runs with
a result file are skipped unless forced, so a long benchmark can be done a piece at a time.

``eth-ucy-scene``: the paper's Table 1 on each ETH/UCY test scene, with the scene's walkable
mask as the segmentation and its homography as the camera, for the checkpoints of the
``eth-ucy`` runs (trained first where missing); ``eth_ucy_scene/runs/`` + merged table.

``inference``: median latencies on one thread: k = 20 samples for 1 and 64 windows, one
``estimate`` call (segmentation excluded), and the traversability lookup of 10^6 waypoints.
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
SCENE_FOOT_RADIUS = 0.5  # metres
PROTOCOL = {"obs_len": 8, "pred_len": 12, "dt": 0.4, "k": 20}


def _run_path(results: Path, suite: str, scene: str, seed: int) -> Path:
    return Path(results) / suite / "runs" / f"{scene}_s{seed}.json"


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
        seed=job["seed"],
        **({"steps": job["steps"]} if job["steps"] else {}),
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
    write_json(record, _run_path(job["results"], "eth_ucy", job["scene"], job["seed"]))
    return record


def _scene_one(job: dict[str, Any]) -> dict[str, Any]:
    """Table 1 with and without the walkable mask for one (scene, seed) checkpoint."""
    from intentnav.data.eth_ucy import EthUcy, load_scene_map
    from intentnav.estimator import IntentEstimator
    from intentnav.evaluation.experiments import evaluate_with_scene
    from intentnav.fusion.rejection import FusionConfig
    from intentnav.model.training import load_generator, set_threads
    from intentnav.scene.segmenters import OracleSegmenter
    from intentnav.scene.traversability import TraversabilityConfig

    set_threads(1)
    ckpt = Path(job["runs"]) / f"{job['scene']}_s{job['seed']}" / "best.pt"
    if not ckpt.exists():
        _run_one(job)
    test = EthUcy(job["data"], job["scene"], PROTOCOL["obs_len"], PROTOCOL["pred_len"]).load("test")
    mask, camera = load_scene_map(job["data"], job["scene"])
    est = IntentEstimator(
        load_generator(ckpt),
        OracleSegmenter.binary(),
        TraversabilityConfig(("walkable",), foot_radius=SCENE_FOOT_RADIUS, blind_zone=False),
        FusionConfig(k=PROTOCOL["k"], seed=0),
    )
    w0 = time.perf_counter()
    report, _, _ = evaluate_with_scene(
        est, test, mask[None], camera.ground_to_pixel, np.zeros(len(test), dtype=int), seed=0
    )
    for part in ("no_scene", "with_scene"):
        report[part].pop("curve")
    record = {
        "scene": job["scene"],
        "seed": job["seed"],
        "checkpoint": str(ckpt),
        "foot_radius": SCENE_FOOT_RADIUS,
        "wall_s": time.perf_counter() - w0,
        **report,
    }
    write_json(record, _run_path(job["results"], "eth_ucy_scene", job["scene"], job["seed"]))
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
    suite: str = "eth_ucy",
) -> dict[str, Any]:
    """Run the missing (scene, seed) pieces of ``suite`` ("eth_ucy" or "eth_ucy_scene") in
    ``jobs`` processes, then merge every piece on disk into the suite's table."""
    from tqdm import tqdm

    worker, merge = {
        "eth_ucy": (_run_one, merge_eth_ucy),
        "eth_ucy_scene": (_scene_one, merge_scene),
    }[suite]
    todo = [
        {
            "data": str(data),
            "scene": scene,
            "seed": seed,
            "results": str(results),
            "runs": str(runs),
            "steps": steps,
        }
        for scene in scenes
        for seed in seeds
        if force or not _run_path(results, suite, scene, seed).exists()
    ]
    if todo:
        ctx = mp.get_context("spawn")
        with (
            ctx.Pool(max(1, jobs), maxtasksperchild=1) as pool,
            tqdm(total=len(todo), desc=f"{suite} runs", unit="run") as bar,
        ):
            for rec in pool.imap_unordered(worker, todo):
                bar.write(f"{rec['scene']} seed {rec['seed']} done")
                bar.update(1)
    table = merge(results)
    print((results / f"{suite}.md").read_text())
    return table


def _runs_by_scene(folder: Path) -> dict[str, list[dict[str, Any]]]:
    """The run records in ``folder``, grouped by scene in ETH/UCY order (scenes with runs)."""
    from intentnav.data.eth_ucy import SCENES

    runs = [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]
    grouped = {scene: [r for r in runs if r["scene"] == scene] for scene in SCENES}
    return {scene: rs for scene, rs in grouped.items() if rs}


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

    per_scene: dict[str, Any] = {}
    for scene, rs in _runs_by_scene(results / "eth_ucy" / "runs").items():
        entry: dict[str, Any] = {"seeds": sorted(r["seed"] for r in rs)}
        for proto in PROTOCOLS:
            entry[proto] = {m: _stats([r["test"]["metrics"][proto][m] for r in rs]) for m in ("ade", "fde")}
        for key in ("train_wall_s", "train_cpu_s", "seconds_per_step", "peak_rss_mb"):
            entry[key] = _stats([r[key] for r in rs])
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
    write_json(table, results / "eth_ucy.json")
    (results / "eth_ucy.md").write_text(_markdown(table))
    return table


def _markdown(table: dict[str, Any]) -> str:
    f = _fmt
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


def merge_scene(results: Path) -> dict[str, Any]:
    """Aggregate the eth_ucy_scene run files into eth_ucy_scene.json and .md."""
    from intentnav.evaluation.metrics import PROTOCOLS

    per_scene: dict[str, Any] = {}
    for scene, rs in _runs_by_scene(results / "eth_ucy_scene" / "runs").items():
        entry: dict[str, Any] = {"seeds": sorted(r["seed"] for r in rs)}
        for proto in PROTOCOLS:
            entry[proto] = {
                part: {m: _stats([r[part]["metrics"][proto][m] for r in rs]) for m in ("ade", "fde")}
                for part in ("no_scene", "with_scene")
            }
            entry[proto]["change_pct"] = {m: _stats([r["change_pct"][proto][m] for r in rs]) for m in ("ade", "fde")}
        for key in ("acceptance_rate_mean", "proposals_mean", "capped_windows"):
            entry[key] = _stats([r["fusion"][key] for r in rs])
        entry["windows"] = rs[0]["with_scene"]["windows"]
        per_scene[scene] = entry
    table = {"protocol": PROTOCOL, "foot_radius": SCENE_FOOT_RADIUS, "scenes": per_scene}
    write_json(table, results / "eth_ucy_scene.json")
    lines = [
        "# ETH/UCY: the paper's Table 1 with real walkable maps",
        "",
        "Without scene information P(X~|X) vs with it P(X~|X,I): rejection sampling with the "
        "scene's walkable mask (oracle.png) as the segmentation and its homography as the camera. "
        "8 → 12 steps at 0.4 s, k = 20, ADE/FDE in metres, mean ± std over seeds (change: mean "
        "of the per-seed changes). Generated by `intentnav benchmark eth-ucy-scene`.",
        "",
        "| scene | selection | ADE no scene | ADE scene | ADE change | FDE no scene | FDE scene "
        "| FDE change | acceptance rate | proposals / window |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scene, e in per_scene.items():
        for i, proto in enumerate(PROTOCOLS):
            p_ = e[proto]
            acc = f"{e['acceptance_rate_mean']['mean']:.3f}" if i == 0 else ""
            props = f"{e['proposals_mean']['mean']:.1f}" if i == 0 else ""
            lines.append(
                f"| {scene if i == 0 else ''} | {proto.replace('min_k', 'min_20')} "
                f"| {_fmt(p_['no_scene']['ade'])} | {_fmt(p_['with_scene']['ade'])} "
                f"| {p_['change_pct']['ade']['mean']:+.1f}% "
                f"| {_fmt(p_['no_scene']['fde'])} | {_fmt(p_['with_scene']['fde'])} "
                f"| {p_['change_pct']['fde']['mean']:+.1f}% | {acc} | {props} |"
            )
    lines.append("")
    (results / "eth_ucy_scene.md").write_text("\n".join(lines))
    return table


def _fmt(stat: dict[str, float]) -> str:
    return f"{stat['mean']:.3f} ± {stat['std']:.3f}" if stat["n"] > 1 else f"{stat['mean']:.3f}"


def _median_ms(fn: Any, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def run_inference(results: Path, data: Path, checkpoint: Path, repeats: int = 300) -> dict[str, Any]:
    """Median latencies (ms, one thread); see the module docstring."""
    from intentnav.estimator import IntentEstimator
    from intentnav.fusion.rejection import FusionConfig
    from intentnav.geometry.camera import Camera, look_at
    from intentnav.model.config import GanConfig
    from intentnav.model.generator import Generator, sample_futures
    from intentnav.scene.segmenters import OracleSegmenter
    from intentnav.scene.traversability import waypoint_likelihood

    waypoint_likelihood(np.zeros((1, 1, 1, 2)), np.zeros((1, 2)), np.eye(3), np.ones((1, 1, 1)))

    torch.set_num_threads(1)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {"threads": 1, "k": 20, "repeats": repeats, "torch": torch.__version__}
    model = Generator(GanConfig(obs_len=8, pred_len=12)).eval()
    for w in (1, 64):
        past = np.cumsum(rng.normal(0, 0.3, (w, 8, 2)), axis=1)
        out[f"sample_median_ms_{w}_windows"] = _median_ms(lambda p=past: sample_futures(model, p, 20, seed=0), repeats)
    # One estimate per call, segmentation excluded (a precomputed map): the zara1 model of
    # the eth-ucy benchmark on zara1's test windows with its walkable mask and homography.
    from intentnav.data.eth_ucy import EthUcy, load_scene_map
    from intentnav.errors import ConfigError
    from intentnav.model.training import load_generator
    from intentnav.scene.traversability import TraversabilityConfig

    if not checkpoint.exists():
        raise ConfigError(f"{checkpoint}: missing; run `intentnav benchmark eth-ucy --scenes zara1 --seeds 0`")
    test = EthUcy(data, "zara1").load("test")
    mask, scene_cam = load_scene_map(data, "zara1")
    est = IntentEstimator(
        load_generator(checkpoint),
        OracleSegmenter.binary(),
        TraversabilityConfig(("walkable",), foot_radius=SCENE_FOOT_RADIUS, blind_zone=False),
        FusionConfig(k=20),
    )
    pick = rng.choice(len(test), repeats, replace=False)
    times, proposals = [], []
    for i in pick:
        t0 = time.perf_counter()
        e = est.estimate(test.past[i], None, scene_cam, traversability=mask)
        times.append((time.perf_counter() - t0) * 1e3)
        proposals.append(e.proposals)
    out["estimate_median_ms"] = statistics.median(times)
    out["estimate_p90_ms"] = float(np.percentile(times, 90))
    out["estimate_mean_proposals"] = float(np.mean(proposals))
    out["estimate_setting"] = f"{checkpoint}, zara1 test windows, walkable mask, k = 20"
    camera = Camera.from_matrices(
        np.array([[160.0, 0, 160], [0, 160, 120], [0, 0, 1]]),
        *look_at([0, 0, 1.2], 0.0, 0.25),
        320,
        240,
    )
    trav = rng.random((240, 320)).astype(np.float32)
    pts = rng.uniform(-2, 10, (1000, 50, 20, 2))  # 10^6 waypoints, 320 x 240 vehicle camera
    cur = np.zeros((1000, 2))
    out["lookup_median_ms_1e6_waypoints"] = _median_ms(
        lambda: waypoint_likelihood(pts, cur, camera.ground_to_pixel, trav[None], np.zeros(1000, int)),
        max(5, repeats // 30),
    )
    # The shipped segmenter at 320 x 240 (torch and ONNX), on a rendered frame.
    from intentnav.scene.network import NetworkSegmenter
    from intentnav.scene.segmenters import OnnxSegmenter
    from intentnav.scene.weights import default_onnx
    from intentnav.sim.renderer import render
    from intentnav.sim.world import build_world

    world = build_world()
    R, t = look_at([*world.nodes[5], 1.2], 1.9, np.radians(8))
    frame = render(world, R, t).rgb
    torch_seg, onnx_seg = NetworkSegmenter(), OnnxSegmenter(default_onnx())
    n = max(10, repeats // 6)
    out["segment_torch_median_ms_320x240"] = _median_ms(lambda: torch_seg(frame), n)
    out["segment_onnx_median_ms_320x240"] = _median_ms(lambda: onnx_seg(frame), n)
    out["segment_torch_onnx_max_abs_diff"] = float(np.abs(torch_seg(frame) - onnx_seg(frame)).max())
    write_json(out, results / "inference.json")
    print(json.dumps(out, indent=2))
    return out


def run_simulation(
    results: Path,
    runs: Path,
    bags: int = 6,
    minutes: float = 10.0,
    jobs: int = 2,
) -> dict[str, Any]:
    """Simulate and record the paper's dataset shape, build the dataset, and report the wall
    times, the disk use, the split counts and how multi-modal the windows are. Always records
    anew: old bags may come from other simulator defaults, and the recording is what is timed."""
    from intentnav.data.rosbag import build_dataset
    from intentnav.sim.recorder import RecordConfig
    from intentnav.sim.simulate import simulate

    bag_dir = runs / "simulation" / "bags"
    cfg = RecordConfig(minutes=minutes)
    sim = simulate(bag_dir, bags, cfg, seed=0, jobs=jobs, force=True)
    w0 = time.perf_counter()
    meta = build_dataset([Path(p) for p in sim["bags"]], runs / "simulation" / "cache")
    build_s = time.perf_counter() - w0
    out = {
        "bags": bags,
        "minutes_per_bag": minutes,
        "jobs": jobs,
        "simulate_wall_s": sim["wall_s"],
        "images": sim["images"],
        "disk_mb": sim["bytes"] / 1e6,
        "dataset_build_wall_s": build_s,
        "splits": {split: {"windows": info["windows"], **info["difficulty"]} for split, info in meta["splits"].items()},
        "paper_windows": {"train": 5252, "val": 1308, "test": 1261},
    }
    write_json(out, results / "simulation.json")
    lines = [
        "# Embedded simulator: the paper's dataset shape",
        "",
        f"{bags} bags × {minutes:g} min, default settings (320 × 240, 2 Hz images, compressed), "
        f"{jobs} processes. Generated by `intentnav benchmark simulation`.",
        "",
        f"- simulate + record: {sim['wall_s']:.0f} s wall, {sim['images']} frames, {out['disk_mb']:.0f} MB on disk",
        f"- dataset build: {build_s:.1f} s wall",
        "",
        "| split | windows (paper) | moving | turn > 30° | constant-velocity ADE / FDE (m) |",
        "|---|---|---|---|---|",
    ]
    for split, s in out["splits"].items():
        cv = s["constant_velocity"]
        lines.append(
            f"| {split} | {s['windows']} ({out['paper_windows'][split]}) "
            f"| {s['moving_fraction']:.1%} | {s['turn_over_30deg_fraction']:.1%} "
            f"| {cv['ade']:.3f} / {cv['fde']:.3f} |"
        )
    (results / "simulation.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return out
