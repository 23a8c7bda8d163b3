"""ADE and FDE (metres) under the selection strategies of the paper's Table 1.

Shapes: samples (W, K, N, 2) and truth (W, N, 2), metres, same frame; W windows (one agent
each), K samples, N future steps. ``group`` (W,) ties windows observed over the same span.

Protocols:
- ``random``: one sample per agent. Samples are i.i.d., so the first one is a random draw.
- ``mean``: the mean of the K samples, a single deterministic prediction.
- ``min_k_per_agent``: the best of K samples per agent, ADE and FDE minimised separately
  (the usual best-of-K of Social-STGCNN, AgentFormer, ...; the paper's min_k).
- ``min_k_joint_window``: Social-GAN's ``evaluate_model.py``: per window group, errors are
  summed over its agents per sample and the best *sample index* is chosen per group,
  separately for ADE and FDE; totals are divided by the number of agents.
"""

from __future__ import annotations

import numpy as np

PROTOCOLS = ("random", "mean", "min_k_per_agent", "min_k_joint_window")


def _check(samples: np.ndarray, truth: np.ndarray) -> None:
    if samples.ndim != 4 or samples.shape[-1] != 2:
        raise ValueError(f"samples must be (W, K, N, 2), got {samples.shape}")
    if truth.shape != (samples.shape[0], samples.shape[2], 2):
        raise ValueError(f"truth must be (W, N, 2) = {(samples.shape[0], samples.shape[2], 2)}")


def sample_errors(samples: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample ADE and FDE, each (W, K) metres."""
    _check(samples, truth)
    dist = np.linalg.norm(samples - truth[:, None], axis=-1)  # (W, K, N)
    return dist.mean(axis=-1), dist[..., -1]


def joint_min(err: np.ndarray, group: np.ndarray) -> float:
    """Social-GAN's joint per-window min: sum over a group's agents, min over samples.

    err: (W, K) per-agent per-sample errors; group: (W,) ids. Returns the mean per agent.
    """
    _, inv = np.unique(group, return_inverse=True)
    summed = np.zeros((inv.max() + 1, err.shape[1]))
    np.add.at(summed, inv, err)
    return float(summed.min(axis=1).sum() / err.shape[0])


def evaluate_samples(
    samples: np.ndarray, truth: np.ndarray, group: np.ndarray | None = None
) -> dict[str, dict[str, float]]:
    """ADE/FDE for every protocol in PROTOCOLS; ``group`` defaults to one window per agent."""
    ade, fde = sample_errors(samples, truth)
    if group is None:
        group = np.arange(samples.shape[0])
    mean_traj = samples.mean(axis=1, keepdims=True)
    mean_ade, mean_fde = sample_errors(mean_traj, truth)
    return {
        "random": {"ade": float(ade[:, 0].mean()), "fde": float(fde[:, 0].mean())},
        "mean": {"ade": float(mean_ade.mean()), "fde": float(mean_fde.mean())},
        "min_k_per_agent": {"ade": float(ade.min(1).mean()), "fde": float(fde.min(1).mean())},
        "min_k_joint_window": {"ade": joint_min(ade, group), "fde": joint_min(fde, group)},
    }


def min_k_curve(samples: np.ndarray, truth: np.ndarray, group: np.ndarray | None = None) -> dict[str, list[float]]:
    """min_k ADE/FDE for k = 1..K (the first k samples), both protocols (the paper's Fig. 4)."""
    ade, fde = sample_errors(samples, truth)
    if group is None:
        group = np.arange(samples.shape[0])
    ks = range(1, samples.shape[1] + 1)
    return {
        "k": list(ks),
        "ade_per_agent": [float(np.minimum.accumulate(ade, 1)[:, k - 1].mean()) for k in ks],
        "fde_per_agent": [float(np.minimum.accumulate(fde, 1)[:, k - 1].mean()) for k in ks],
        "ade_joint_window": [joint_min(ade[:, :k], group) for k in ks],
        "fde_joint_window": [joint_min(fde[:, :k], group) for k in ks],
    }
