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

from collections.abc import Callable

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


# Calibration: how well the samples' spread matches where the truth lies.
KDE_LOG_PDF_FLOOR = -20.0  # Trajectron++'s lower bound on a waypoint's log density
KDE_MIN_STD = 0.01  # metres: isotropic floor on the kernel's spread, for samples that coincide


def kde_nll(samples: np.ndarray, truth: np.ndarray) -> float:
    """Trajectron++'s KDE negative log-likelihood of the ground truth (nats per waypoint).

    At every window and future step a Gaussian kernel density is fitted to the K samples'
    positions (bandwidth by Scott's rule, kernel covariance = sample covariance x K^(-1/3),
    plus ``KDE_MIN_STD``^2 I so coinciding samples still give a density) and evaluated at
    the true position; log densities are floored at ``KDE_LOG_PDF_FLOOR`` and averaged over
    windows and steps. Needs K >= 2 (Trajectron++ uses 2000 samples; use >= 1000).
    samples (W, K, N, 2) and truth (W, N, 2) in metres. Lower is better.
    """
    _check(samples, truth)
    w, k, n, _ = samples.shape
    if k < 2:
        raise ValueError("the KDE NLL needs at least 2 samples per window")
    s = np.moveaxis(samples, 1, 2)  # (W, N, K, 2)
    d = s - s.mean(axis=2, keepdims=True)
    cov = np.einsum("wnki,wnkj->wnij", d, d) / (k - 1)
    cov = cov * k ** (-1.0 / 3.0) + KDE_MIN_STD**2 * np.eye(2)
    inv = np.linalg.inv(cov)
    _, logdet = np.linalg.slogdet(cov)
    r = truth[:, :, None, :] - s  # (W, N, K, 2)
    maha = np.einsum("wnki,wnij,wnkj->wnk", r, inv, r)
    top = (-0.5 * maha).max(axis=2)
    lse = top + np.log(np.exp(-0.5 * maha - top[..., None]).sum(axis=2))
    log_pdf = lse - np.log(k) - np.log(2 * np.pi) - 0.5 * logdet
    return float(-np.maximum(log_pdf, KDE_LOG_PDF_FLOOR).mean())


def share_backwards(samples: np.ndarray, past: np.ndarray, min_step: float = 0.05) -> float:
    """Share of samples heading more than 90 degrees away from the last observed heading.

    A sample's heading is the direction from the current position ``past[:, -1]`` to its
    last waypoint; the observed heading is the last displacement ``past[:, -1] - past[:, -2]``.
    Only windows moving at least ``min_step`` metres per step, and samples ending at least
    that far away, count. samples (W, K, N, 2), past (W, M, 2), metres. NaN when none count.
    """
    if samples.ndim != 4 or past.ndim != 3 or past.shape[0] != samples.shape[0]:
        raise ValueError(f"samples (W, K, N, 2) and past (W, M, 2) expected, got {samples.shape}, {past.shape}")
    h = past[:, -1] - past[:, -2]
    v = samples[:, :, -1] - past[:, -1, None]
    ok = (np.linalg.norm(h, axis=-1) >= min_step)[:, None] & (np.linalg.norm(v, axis=-1) >= min_step)
    if not ok.any():
        return float("nan")
    return float(((v * h[:, None]).sum(-1) < 0)[ok].mean())


def scene_violations(
    samples: np.ndarray,
    current: np.ndarray,
    violates: Callable[[np.ndarray], np.ndarray],
    spacing: float = 0.25,
) -> dict[str, float]:
    """How often samples go where they cannot: where the true world is known (the
    simulator), the share of waypoints, and of segments (the straight path to each waypoint
    from the previous one, from ``current`` for the first, checked every ``spacing`` metres),
    on ground that ``violates`` (points (..., 2) metres -> bool) says is not traversable.

    samples: (W, K, N, 2) metres, world frame; current: (W, 2) metres. Windows are checked a
    block at a time, so a long segment among 20 000 windows does not fill the memory.
    """
    s = np.asarray(samples, dtype=np.float64)
    cur = np.asarray(current, dtype=np.float64)
    start = np.concatenate([cur[:, None, None].repeat(s.shape[1], 1), s[:, :, :-1]], 2)
    seg = s - start
    longest = float(np.sqrt((seg**2).sum(-1)).max()) if s.size else 0.0
    m = max(1, int(np.ceil(longest / spacing)))
    frac = np.arange(1, m + 1) / m  # ends at the waypoint
    block = max(1, 2_000_000 // max(1, s.shape[1] * s.shape[2] * m))  # windows of ~2 M points
    waypoints = segments = 0
    for a in range(0, len(s), block):
        pts = start[a : a + block, ..., None, :] + frac[:, None] * seg[a : a + block, ..., None, :]  # (w, K, N, m, 2)
        bad = np.asarray(violates(pts), dtype=bool)
        waypoints += int(bad[..., -1].sum())
        segments += int(bad.any(-1).sum())
    n = s.shape[0] * s.shape[1] * s.shape[2]
    return {"waypoints": waypoints / n if n else float("nan"), "segments": segments / n if n else float("nan")}
