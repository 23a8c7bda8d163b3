"""Evaluation runs: sample a trained motion model on a window set, score it, export it."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.data.windows import SceneInputs, WindowSet
from intentnav.estimator import IntentEstimator
from intentnav.fusion.rejection import FusionConfig, FusionResult
from intentnav.io import atomic_path
from intentnav.metrics import PROTOCOLS, evaluate_samples, kde_nll, min_k_curve, share_backwards
from intentnav.model.baselines import ConstantVelocity, fit_noisy_cv
from intentnav.model.motion import MotionModel, neighbour_features, sample_futures, sample_offsets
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


def evaluate_model(
    model: MotionModel, windows: WindowSet, k: int = 20, seed: int = 0, calibrate: bool = True
) -> tuple[dict[str, Any], np.ndarray]:
    """Sample ``k`` futures per window without scene information and score them (with the
    calibration measures unless ``calibrate`` is False)."""
    samples = sample_futures(model, windows.past, k, seed=seed, group=windows.group, kinematics=windows.kinematics)
    result = evaluate(samples, windows)
    if calibrate:
        result["calibration"] = calibration(model, windows, seed)
    return result, samples


CALIBRATION_SAMPLES = 1000  # draws per window for the KDE (Trajectron++ uses 2000)
CALIBRATION_WINDOWS = 300  # a fixed random subset of windows: 1000 draws of every window cost too much


def calibration(
    model: MotionModel,
    windows: WindowSet,
    seed: int = 0,
    samples: int | None = None,
    max_windows: int | None = None,
) -> dict[str, Any]:
    """How well the model's spread fits: Trajectron++'s KDE NLL of the truth (nats per
    waypoint; None for a deterministic model, which has no density) and the share of samples
    heading more than 90 degrees away from the last observed heading, both from ``samples``
    draws on at most ``max_windows`` windows (chosen with ``seed``); defaults
    CALIBRATION_SAMPLES and CALIBRATION_WINDOWS."""
    samples = CALIBRATION_SAMPLES if samples is None else samples
    pick, near = _calibration_windows(model, windows, seed, max_windows)
    sub = windows.subset(pick)
    n = 1 if model.deterministic else samples
    draws = sample_offsets(model, sub.past, n, seed=seed + 1, neighbours=near, kinematics=sub.kinematics)
    return _calibration_scores(model, draws + sub.past[:, -1][:, None, None], sub)


def scene_calibration(
    estimator: IntentEstimator,
    windows: WindowSet,
    scene: SceneInputs,
    seed: int = 0,
    samples: int | None = None,
    max_windows: int | None = None,
) -> dict[str, Any]:
    """``calibration`` of the scene-compliant samples P(X~ | X, I), on the same windows:
    ``samples`` draws per window from the estimator's rejection sampling (``fuse``'s inputs),
    its k and proposal cap scaled alike (so a window capped at k is capped here too, and its
    fallback fill counts, as in what the estimator returns). Adds ``capped_windows``."""
    samples = CALIBRATION_SAMPLES if samples is None else samples
    model = estimator.motion
    pick, near = _calibration_windows(model, windows, seed, max_windows)
    sub = windows.subset(pick)
    f = estimator.fusion
    scale = samples / f.k
    fusion = dataclasses.replace(
        f, k=samples, batch=math.ceil(f.batch * scale), max_proposals=math.ceil(f.max_proposals * scale), seed=seed + 1
    )
    est = IntentEstimator(model, estimator.segmenter, estimator.trav_cfg, fusion)
    res = est.estimate_batch(
        sub.past,
        scene.maps,
        [scene.cameras[i] for i in pick],
        scene.map_index[pick],
        group=sub.group,
        kinematics=sub.kinematics,
        neighbours=near,
    )
    return {**_calibration_scores(model, res.samples, sub), "capped_windows": int(res.capped.sum())}


def _calibration_windows(
    model: MotionModel, windows: WindowSet, seed: int, max_windows: int | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """The calibration's fixed random subset of at most ``max_windows`` windows (chosen with
    ``seed``), and their neighbours taken from the whole set (the subset would drop most)."""
    max_windows = CALIBRATION_WINDOWS if max_windows is None else max_windows
    pick = np.arange(len(windows))
    if len(windows) > max_windows:
        pick = np.sort(np.random.default_rng(seed).choice(len(windows), max_windows, replace=False))
    near = neighbour_features(windows.past, windows.group, model.neighbours)[pick] if model.neighbours else None
    return pick, near


def _calibration_scores(model: MotionModel, draws: np.ndarray, sub: WindowSet) -> dict[str, Any]:
    return {
        "kde_nll": None if model.deterministic else kde_nll(draws, sub.future),
        "backwards_share": share_backwards(draws, sub.past),
        "windows": len(sub),
        "samples": int(draws.shape[1]),
    }


def evaluate_baselines(windows: WindowSet, val: WindowSet, k: int = 20, seed: int = 0) -> dict[str, Any]:
    """Constant velocity (k = 1) and noisy constant velocity (k samples, its noise scales
    fitted on ``val``) scored on ``windows`` like a model."""
    cv = ConstantVelocity(windows.obs_len, windows.pred_len)
    ncv = fit_noisy_cv(val, k, seed)
    ncv_result, _ = evaluate_model(ncv, windows, k, seed)
    cv_result, _ = evaluate_model(cv, windows, 1, seed)
    return {"cv": cv_result, "noisy_cv": {**ncv_result, "fitted": ncv.to_dict(), "fitted_on": val.name}}


def format_table(result: dict[str, Any], title: str = "", baselines: dict[str, Any] | None = None) -> str:
    """A plain-text table of ADE/FDE (metres) per protocol, with the calibration and, when
    given, the baselines' columns beside the model's."""
    k = result["k"]
    cols = [("model", result)] + [(name, r) for name, r in (baselines or {}).items()]
    lines = [title] if title else []
    lines.append(f"{'selection':<24}" + "".join(f"{name + ' ADE/FDE (m)':>24}" for name, _ in cols))
    for proto in PROTOCOLS:
        label = proto.replace("min_k", f"min_{k}")
        cells = []
        for _, r in cols:
            m = r["metrics"][proto]
            cells.append(f"{m['ade']:>13.3f} /{m['fde']:>6.3f}   ")
        lines.append(f"{label:<24}" + "".join(f"{c:>24}" for c in cells))
    if all("calibration" in r for _, r in cols):
        nll = [r["calibration"]["kde_nll"] for _, r in cols]
        back = [r["calibration"]["backwards_share"] for _, r in cols]
        lines.append(f"{'KDE NLL (nats)':<24}" + "".join(f"{'-' if v is None else f'{v:.2f}':>21}   " for v in nll))
        lines.append(f"{'samples >90 deg off':<24}" + "".join(f"{100 * v:>20.1f}%   " for v in back))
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
    motion: MotionModel,
    scene: SceneInputs,
    k: int = 20,
    seed: int = 0,
    foot_radius: float = 0.5,
    max_proposals: int = 2000,
) -> IntentEstimator:
    """The estimator that fuses the motion model with a source's precomputed scene inputs
    (no segmenter: the maps are given); ``foot_radius`` in metres."""
    return IntentEstimator(
        motion,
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
    """The paper's Table 1: the same motion model without scene information, P(X~ | X), and
    with it, P(X~ | X, I) by rejection sampling; k = the estimator's ``fusion.k``.

    Returns the report, the scene-free samples and the fusion result.
    """
    k = estimator.fusion.k
    plain = estimator.propose(windows.past, k, seed, windows.group, windows.kinematics)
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
        windows.past,
        scene.maps,
        scene.cameras,
        scene.map_index,
        seed=seed,
        keep_rejected=keep_rejected,
        group=windows.group,
        kinematics=windows.kinematics,
    )
