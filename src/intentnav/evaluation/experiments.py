"""Evaluation runs: sample a trained generator on a window set, score it, export it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from intentnav.data.windows import SceneInputs, WindowSet
from intentnav.estimator import IntentEstimator
from intentnav.fusion.rejection import FusionConfig, FusionResult
from intentnav.io import atomic_path
from intentnav.metrics import PROTOCOLS, evaluate_samples, min_k_curve
from intentnav.model.generator import Generator, sample_futures
from intentnav.scene.traversability import TraversabilityConfig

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
    "acceptance_rate": "(W,) float64: acceptances / proposals drawn (estimates E[L]; may exceed accepted / proposals)",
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


def export_predictions(
    path: str | Path, windows: WindowSet, samples: np.ndarray, fused: FusionResult | None = None
) -> None:
    """Save past, ground truth and samples (and the fused ones) to .npz: PREDICTION_KEYS."""
    extra: dict[str, Any] = {}
    if fused is not None:
        extra = {
            "samples_scene": fused.samples,
            "likelihood_scene": fused.likelihood,
            "accepted": fused.accepted,
            "proposals": fused.proposals,
            "acceptance_rate": fused.acceptance_rate,
        }
    with atomic_path(path) as tmp:
        np.savez_compressed(
            tmp,
            past=windows.past,
            future=windows.future,
            samples=samples,
            group=windows.group,
            dt=np.float64(windows.dt),
            **extra,
        )


def scene_estimator(
    generator: Generator,
    scene: SceneInputs,
    k: int = 20,
    seed: int = 0,
    foot_radius: float = 0.5,
    max_proposals: int = 2000,
) -> IntentEstimator:
    """The estimator that fuses ``generator`` with a source's precomputed scene inputs
    (no segmenter: the maps are given); ``foot_radius`` in metres."""
    return IntentEstimator(
        generator,
        None,
        TraversabilityConfig(foot_radius=foot_radius, blind_zone=scene.blind_zone),
        FusionConfig(k=k, max_proposals=max_proposals, seed=seed),
    )


def evaluate_with_scene(
    estimator: IntentEstimator,
    windows: WindowSet,
    scene: SceneInputs,
    seed: int = 0,
) -> tuple[dict[str, Any], np.ndarray, FusionResult]:
    """The paper's Table 1: the same generator without scene information, P(X~ | X), and
    with it, P(X~ | X, I) by rejection sampling; k = the estimator's ``fusion.k``.

    Returns the report, the scene-free samples and the fusion result.
    """
    k = estimator.fusion.k
    plain = estimator.propose(windows.past, k, seed)
    fused = fuse(estimator, windows, scene, seed)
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



def fuse(
    estimator: IntentEstimator, windows: WindowSet, scene: SceneInputs, seed: int = 0, keep_rejected: bool = False
) -> FusionResult:
    """Rejection sampling for every window of ``windows`` with its scene inputs."""
    return estimator.estimate_batch(
        windows.past, scene.maps, scene.cameras, scene.map_index, seed=seed, keep_rejected=keep_rejected
    )
