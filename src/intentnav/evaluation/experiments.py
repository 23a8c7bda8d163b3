"""Evaluation runs: sample a trained generator on a window set, score it, export it."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.data.windows import WindowSet
from intentnav.evaluation.metrics import PROTOCOLS, evaluate_samples, min_k_curve
from intentnav.model.generator import Generator, sample_futures

PREDICTION_KEYS = {
    "past": "(W, M, 2) float64, metres, world frame: observed positions, past[:, -1] = now",
    "future": "(W, N, 2) float64, metres, world frame: ground-truth future positions",
    "samples": "(W, K, N, 2) float64, metres, world frame: K predicted futures per window",
    "group": "(W,) int64: windows observed over the same span share a value (joint protocol)",
    "dt": "() float64, seconds between consecutive positions",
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


def export_predictions(path: str | Path, windows: WindowSet, samples: np.ndarray) -> None:
    """Save past, ground truth and samples to .npz with the keys of PREDICTION_KEYS."""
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
    )
    os.replace(tmp, path)
