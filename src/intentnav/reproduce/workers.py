"""The pieces reproduce's stages run in worker processes (a training run, a segmented chunk, a
part of the evaluation), and the small helpers they share."""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from intentnav import __version__
from intentnav.errors import IntentNavError

if TYPE_CHECKING:
    from intentnav.data.bags.cache import BagDataset
from intentnav.layout import ReproduceLayout
from intentnav.reproduce.config import MIOU_IMAGES, MODELS, STEP_SECONDS


def ablation_options() -> dict[str, Any]:
    """The scene options the report's ablation compares (evaluation.ablation.options)."""
    from intentnav.evaluation.ablation import options

    return options("test")


def cache_ok(cache: Path) -> bool:
    from intentnav.data.bags.cache import BagDataset

    try:
        ds = BagDataset(cache)
        for split in ("train", "val", "test"):
            ds.arrays(split)
        return True
    except IntentNavError:
        return False


def train_model(job: tuple[str, str, str, dict[str, Any]]) -> dict[str, Any]:
    """One training run (``kind`` gan or flow) in its own process; resumes from last.pt when
    the config matches."""
    import torch

    from intentnav.data.bags.cache import BagDataset
    from intentnav.model.training import CONFIGS, train_run
    from intentnav.process import report_progress

    torch.set_num_threads(1)
    cache, out, kind, cfg_d = job
    ds = BagDataset(cache)
    weight = STEP_SECONDS[kind]  # the progress bar counts estimated CPU seconds

    def progress(first_step: int) -> Callable[[int, dict[str, float]], None]:
        report_progress(first_step * weight, resumed=True)
        return lambda step, values: report_progress(weight)

    run = train_run(CONFIGS[kind].from_dict(cfg_d), ds.load("train"), ds.load("val"), out, "auto", progress)
    return {"best_val_ade": run.state.best_val_ade, "cpu_s": run.cpu_s, "steps": run.state.step}


def segment_part(job: tuple[str, str, str, str, tuple[int, int]]) -> dict[str, Any]:
    """In a worker (one thread), for the test bag, ``task``: ``network``, the reproduce output's
    network segmenter on the chunks ``part`` into ``folder``; ``oracle``, every chunk of the
    ground-truth labels; ``miou``, the network's mIoU on the first ``MIOU_IMAGES`` images.
    Returns the seconds it took (and the metrics)."""
    import torch

    from intentnav.data.bags.cache import BagDataset
    from intentnav.process import report_progress
    from intentnav.scene.network import NetworkSegmenter
    from intentnav.scene.segment import segment_chunks
    from intentnav.scene.segmenters import OracleSegmenter
    from intentnav.scene.training import evaluate_segmenter, load_split

    torch.set_num_threads(1)
    cache, out, task, folder, part = job
    ds = BagDataset(cache)
    t0 = time.perf_counter()
    result: dict[str, Any] = {}
    if task == "oracle":
        segment_chunks(ds, "test", OracleSegmenter(), folder, oracle=True, progress=report_progress)
    else:
        net = NetworkSegmenter(ReproduceLayout(Path(out)).segmenter_weights())
        if task == "miou":
            images, labels = load_split(ds, "test", limit=MIOU_IMAGES)
            result = evaluate_segmenter(net.model, images, labels)
            report_progress(MIOU_IMAGES)
        else:
            segment_chunks(ds, "test", net, folder, progress=report_progress, part=part)
    return {**result, "seconds": time.perf_counter() - t0}


SCENE_SOURCES = ("builtin", "oracle")
EVAL_PARTS = (*SCENE_SOURCES, "calibration", "scene_calibration")  # of every run of ``evaluate_seeds``
# Single-thread seconds of those parts per model (measured on the bags: DEVELOPERS.md): only
# their ratios matter, they order the pool longest first and weigh the ETA.
EVAL_SECONDS = {
    "flow": {"scene_calibration": 44.0, "calibration": 13.4, "builtin": 4.6, "oracle": 6.0},
    "gan": {"scene_calibration": 5.0, "calibration": 2.0, "builtin": 0.8, "oracle": 0.8},
    "noisy_cv": {"scene_calibration": 0.9, "calibration": 0.4, "builtin": 0.6, "oracle": 0.5},
    "cv": {"scene_calibration": 0.0, "calibration": 0.05, "builtin": 0.4, "oracle": 0.5},
}


def evaluate_seeds(
    ds: BagDataset, out: Path, seeds: tuple[int, ...], k: int, calibration_windows: int = 300, jobs: int = 1
) -> dict[str, Any]:
    """Table 1 and min_k curves, without scene, with the built-in segmenter and with the
    oracle labels: per model and seed, and for the two baselines (noisy constant velocity
    fitted on the validation bag, its noise drawn with each seed; constant velocity once).
    Each also gets the calibration measures of its scene-free proposals and (a sampler) of its
    scene-compliant samples with the built-in segmentation, and both its sample
    sets the shares of waypoints and segments on ground the simulated world calls not
    traversable (``metrics.scene_violations``). The parts of every run go to ``jobs``
    processes, longest first; each draws from its own seed, so the numbers do not depend on
    ``jobs`` or the order."""
    from intentnav.evaluation.ablation import reproduce_world
    from intentnav.metrics import scene_violations
    from intentnav.model.baselines import fit_noisy_cv
    from intentnav.process import map_with_progress

    val = ds.load("val")
    ncv = fit_noisy_cv(val, k)
    runs: list[tuple[str, int, int]] = [(kind, seed, k) for kind in (*MODELS, "noisy_cv") for seed in seeds]
    runs.append(("cv", seeds[0], 1))
    parts = sorted(
        ((name, seed, kk, part) for name, seed, kk in runs for part in EVAL_PARTS),
        key=lambda r: -EVAL_SECONDS[r[0]][r[3]],
    )
    jobs_ = [
        (str(ds.cache), str(out), name, seed, kk, part, calibration_windows, ncv.to_dict())
        for name, seed, kk, part in parts
    ]
    total = sum(EVAL_SECONDS[name][part] for name, _, _, part in parts)
    results = map_with_progress(evaluate_part, jobs_, jobs, total, "fuse and evaluate (estimated CPU s)", "cpu-s")
    done = {(name, seed, part): r for (name, seed, _, part), r in zip(parts, results, strict=True)}
    models: dict[str, Any] = {}
    for name, seed, _ in runs:
        entry = {source: done[name, seed, source] for source in SCENE_SOURCES}
        entry["calibration"] = done[name, seed, "calibration"]
        if done[name, seed, "scene_calibration"] is not None:
            entry["builtin"]["with_scene"]["calibration"] = done[name, seed, "scene_calibration"]
        models.setdefault(name, {"seeds": {}})["seeds"][str(seed)] = entry
    models["noisy_cv"]["fitted"] = {**ncv.to_dict(), "on": val.name}
    test = ds.load("test")
    truth = scene_violations(test.future[:, None], test.past[:, -1], reproduce_world(out).blocked)
    return {"k": k, "windows": len(test), "models": models, "truth_violations": truth}


_EVAL_INPUTS: dict[tuple[str, str], Any] = {}  # per worker: the test windows and scenes, loaded once


def evaluate_part(job: tuple[str, str, str, int, int, str, int, dict[str, Any]]) -> dict[str, Any] | None:
    """One part (``EVAL_PARTS``) of one model's (or baseline's) seed in ``evaluate_seeds``, in
    a worker process: its report with one scene source (``builtin``, ``oracle``), the
    calibration of its proposals, or that of its samples with the built-in segmentation
    (None for a deterministic model, which has no spread to calibrate)."""
    import torch

    from intentnav.data.bags.cache import BagDataset
    from intentnav.evaluation.ablation import reproduce_world
    from intentnav.evaluation.experiments import (
        calibration,
        evaluate_with_scene,
        scene_calibration,
        scene_estimator,
    )
    from intentnav.metrics import scene_violations
    from intentnav.model.baselines import ConstantVelocity, NoisyConstantVelocity
    from intentnav.model.motion import MotionModel
    from intentnav.model.training import load_model
    from intentnav.process import report_progress

    torch.set_num_threads(1)
    cache, out, name, seed, k, part, calibration_windows, ncv = job
    if (cache, out) not in _EVAL_INPUTS:
        ds = BagDataset(Path(cache))
        test = ds.load("test")
        scenes = {
            src: ds.scene_inputs("test", test, ReproduceLayout(Path(out)).segmentation(src)) for src in SCENE_SOURCES
        }
        _EVAL_INPUTS[cache, out] = (test, scenes, reproduce_world(Path(out)).blocked)
    test, scenes, blocked = _EVAL_INPUTS[cache, out]
    model: MotionModel
    if name in MODELS:
        model = load_model(ReproduceLayout(Path(out)).checkpoint(name, seed))
    elif name == "noisy_cv":
        model = NoisyConstantVelocity(test.obs_len, test.pred_len, **ncv)
    else:
        model = ConstantVelocity(test.obs_len, test.pred_len)
    result: dict[str, Any] | None = None
    if part == "calibration":
        result = calibration(model, test, seed, max_windows=calibration_windows)
    elif part == "scene_calibration":
        if not model.deterministic:  # the shipped segmentation's, Table 1's headline source
            est = scene_estimator(model, scenes["builtin"], k=k, seed=seed)
            result = scene_calibration(est, test, scenes["builtin"], seed, max_windows=calibration_windows)
    else:
        est = scene_estimator(model, scenes[part], k=k, seed=seed)
        result, plain, fused = evaluate_with_scene(est, test, scenes[part], seed=seed)
        # Where the samples go against the simulated world (the ground truth of traversability)
        for key, samples in (("no_scene", plain), ("with_scene", fused.samples)):
            result[key]["violations"] = scene_violations(samples, test.past[:, -1], blocked)
    report_progress(EVAL_SECONDS[name][part])
    return result


def versions() -> dict[str, str]:
    import numpy
    import torch

    return {
        "intentnav": __version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "machine": platform.machine(),
    }


def fmt_seconds(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min"
