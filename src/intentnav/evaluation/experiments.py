"""Evaluation runs: sample a trained generator on a window set, score it, export it."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.data.rosbag import BagDataset
from intentnav.data.windows import WindowSet
from intentnav.errors import DataError
from intentnav.estimator import IntentEstimator
from intentnav.evaluation.metrics import PROTOCOLS, evaluate_samples, min_k_curve
from intentnav.fusion.rejection import FusionResult
from intentnav.geometry.camera import ground_homographies
from intentnav.model.generator import Generator, sample_futures

PREDICTION_KEYS = {
    "past": "(W, M, 2) float64, metres, world frame: observed positions, past[:, -1] = now",
    "future": "(W, N, 2) float64, metres, world frame: ground-truth future positions",
    "samples": "(W, K, N, 2) float64, metres, world frame: K predicted futures per window",
    "group": "(W,) int64: windows observed over the same span share a value (joint protocol)",
    "dt": "() float64, seconds between consecutive positions",
    # with scene information (--with-scene):
    "samples_scene": "(W, K, N, 2) float64, metres: K scene-compliant (accepted) futures",
    "likelihood_scene": "(W, K) float64: scene likelihood of each of samples_scene",
    "accepted": "(W,) int64: genuinely accepted samples (K unless the proposal cap was hit)",
    "proposals": "(W,) int64: proposals drawn from the GAN",
    "acceptance_rate": "(W,) float64: accepted / proposals",
}


def evaluate(samples: np.ndarray, windows: WindowSet) -> dict[str, Any]:
    """Table-1 metrics and the min_k curve of ``samples`` (W, K, N, 2) against ``windows``."""
    return {
        "windows": len(windows),
        "groups": windows.num_groups,
        "k": int(samples.shape[1]),
        "obs_len": windows.obs_len,
        "pred_len": windows.pred_len,
        "dt": windows.dt,
        "metrics": evaluate_samples(samples, windows.future, windows.group),
        "curve": min_k_curve(samples, windows.future, windows.group),
    }


def evaluate_generator(
    model: Generator, windows: WindowSet, k: int = 20, seed: int = 0
) -> tuple[dict[str, Any], np.ndarray]:
    """Sample ``k`` futures per window without scene information and score them."""
    samples = sample_futures(model, windows.past, k, seed=seed)
    return evaluate(samples, windows), samples


def format_table(result: dict[str, Any], title: str = "") -> str:
    """A plain-text table of ADE/FDE (metres) per protocol."""
    k = result["k"]
    lines = [title] if title else []
    lines.append(f"{'selection':<24}{'ADE (m)':>10}{'FDE (m)':>10}")
    for proto in PROTOCOLS:
        m = result["metrics"][proto]
        label = proto.replace("min_k", f"min_{k}")
        lines.append(f"{label:<24}{m['ade']:>10.3f}{m['fde']:>10.3f}")
    lines.append(
        f"({result['windows']} windows in {result['groups']} groups, "
        f"{result['obs_len']} -> {result['pred_len']} steps of {result['dt']} s)"
    )
    return "\n".join(lines)


def write_json(obj: Any, path: str | Path) -> None:
    """Write JSON atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)


def export_predictions(
    path: str | Path, windows: WindowSet, samples: np.ndarray, fused: FusionResult | None = None
) -> None:
    """Save past, ground truth and samples (and the fused ones) to .npz: PREDICTION_KEYS."""
    extra = {}
    if fused is not None:
        extra = {
            "samples_scene": fused.samples,
            "likelihood_scene": fused.likelihood,
            "accepted": fused.accepted,
            "proposals": fused.proposals,
            "acceptance_rate": fused.acceptance_rate,
        }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.npz")
    np.savez_compressed(
        tmp,
        past=windows.past,
        future=windows.future,
        samples=samples,
        group=windows.group,
        dt=np.float64(windows.dt),
        **extra,
    )
    os.replace(tmp, path)


def evaluate_with_scene(
    estimator: IntentEstimator,
    windows: WindowSet,
    maps: np.ndarray,
    ground_to_pixel: np.ndarray,
    map_index: np.ndarray | None = None,
    seed: int = 0,
) -> tuple[dict[str, Any], np.ndarray, FusionResult]:
    """The paper's Table 1: the same generator without scene information, P(X~ | X), and
    with it, P(X~ | X, I) by rejection sampling; k = the estimator's ``fusion.k``.

    maps, ground_to_pixel, map_index: as IntentEstimator.estimate_batch.
    Returns the report, the scene-free samples and the fusion result.
    """
    k = estimator.fusion.k
    plain = estimator.propose(windows.past, k, seed)
    fused = estimator.estimate_batch(windows.past, maps, ground_to_pixel, map_index, seed=seed)
    without, with_scene = evaluate(plain, windows), evaluate(fused.samples, windows)
    change = {
        proto: {
            m: 100.0 * (with_scene["metrics"][proto][m] / without["metrics"][proto][m] - 1.0) for m in ("ade", "fde")
        }
        for proto in PROTOCOLS
    }
    report = {
        "no_scene": without,
        "with_scene": with_scene,
        "change_pct": change,
        "fusion": {
            "k": k,
            "acceptance_rate_mean": float(fused.acceptance_rate.mean()),
            "acceptance_rate_median": float(np.median(fused.acceptance_rate)),
            "proposals_mean": float(fused.proposals.mean()),
            "capped_windows": int(fused.capped.sum()),
            "max_proposals": estimator.fusion.max_proposals,
        },
    }
    return report, plain, fused


def format_scene_table(report: dict[str, Any], title: str = "") -> str:
    """Side-by-side ADE/FDE without and with scene information, and the change in %."""
    k = report["fusion"]["k"]
    lines = [title] if title else []
    lines.append(
        f"{'selection':<24}{'ADE no scene':>13}{'ADE scene':>11}{'change':>9}"
        f"{'FDE no scene':>14}{'FDE scene':>11}{'change':>9}"
    )
    for proto in PROTOCOLS:
        a, b = report["no_scene"]["metrics"][proto], report["with_scene"]["metrics"][proto]
        c = report["change_pct"][proto]
        lines.append(
            f"{proto.replace('min_k', f'min_{k}'):<24}{a['ade']:>13.3f}{b['ade']:>11.3f}"
            f"{c['ade']:>+8.1f}%{a['fde']:>14.3f}{b['fde']:>11.3f}{c['fde']:>+8.1f}%"
        )
    f = report["fusion"]
    lines.append(
        f"acceptance rate {f['acceptance_rate_mean']:.3f} (mean over windows), "
        f"{f['proposals_mean']:.1f} proposals per window, {f['capped_windows']} windows capped"
    )
    return "\n".join(lines)


def bag_scene_inputs(
    ds: BagDataset, split: str, windows: WindowSet, segmentation: str | Path
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Traversability maps (I, H, W) uint8 of a split (from ``intentnav segment``), and per
    window its ground homography (W, 3, 3) and map index (W,)."""
    path = Path(segmentation) / f"trav_{split}.npy"
    if not path.is_file():
        raise DataError(f"{path}: missing; run `intentnav segment --data {ds.cache} --split {split}`")
    maps = np.load(path)
    w, h = ds.image_size(split)
    if maps.shape != (ds.num_images(split), h, w):
        raise DataError(f"{path}: shape {maps.shape} does not match the cache's {split} images")
    e = windows.extras
    return maps, ground_homographies(e["K"], e["cam_R"], e["cam_t"]), e["image"]
