"""One interface over every motion model P(X~ | X): the GAN, the flow, the baselines.

A motion model draws i.i.d. future trajectories given the past; everything above this layer
(fusion, estimator, evaluation) sees only ``MotionModel`` and the two sampling functions here.
"""

from __future__ import annotations

import os
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from intentnav import checks
from intentnav.errors import ConfigError


@runtime_checkable
class MotionModel(Protocol):
    """What the estimator needs of a motion model.

    ``kind`` names the model (``gan``, ``flow``, ``cv``, ``noisy_cv``); ``deterministic``
    models return k identical samples (no density to score). ``offsets`` returns i.i.d.
    draws: every sample equally probable, so rejection sampling on them stays exact.
    """

    kind: str
    deterministic: bool

    @property
    def obs_len(self) -> int: ...

    @property
    def pred_len(self) -> int: ...

    def offsets(self, past: np.ndarray, k: int, generator: torch.Generator) -> np.ndarray:
        """past (B, M, 2) float64 metres, world frame -> (B, k, N, 2) float64 metres, the
        future positions minus ``past[:, -1]`` (world axes). Draws only from ``generator``."""
        ...


def sample_futures(
    model: MotionModel,
    past: np.ndarray,
    k: int,
    seed: int | torch.Generator | None = 0,
    batch_size: int = 4096,
) -> np.ndarray:
    """k future trajectories for every window: the proposal distribution P(X~ | X).

    past: (W, M, 2) float64, metres, world frame.
    Returns (W, k, N, 2) float64, metres, world frame. Repeatable for a given seed; a
    ``torch.Generator`` continues its stream.
    """
    past = checks.positions(past, (None, model.obs_len, 2))
    return sample_offsets(model, past, k, seed, batch_size) + past[:, -1][:, None, None, :]


def sample_offsets(
    model: MotionModel,
    past: np.ndarray,
    k: int,
    seed: int | torch.Generator | None = 0,
    batch_size: int = 4096,
) -> np.ndarray:
    """As ``sample_futures``, relative to each window's current position ``past[:, -1]``:
    (W, k, N, 2) float64 metres. Models see the past relative to its current position (taken
    in float64), so samples do not depend on where the world frame's origin lies."""
    past = checks.positions(past, (None, model.obs_len, 2))
    k = checks.whole(k, "k")
    need = 4 * past.shape[0] * k * model.pred_len * 2 * 8  # bytes: the output and torch's copies
    if need > memory_bytes() / 2:
        raise ConfigError(
            f"k = {k} for {past.shape[0]} windows needs about {need / 2**30:.1f} GiB, more than half of this "
            f"machine's {memory_bytes() / 2**30:.1f} GiB; use a smaller k or fewer windows"
        )
    gen = seed if isinstance(seed, torch.Generator) else torch.Generator().manual_seed(checks.seed(seed or 0))
    out = np.empty((past.shape[0], k, model.pred_len, 2))
    local = past - past[:, -1:]
    with torch.inference_mode():
        for a in range(0, past.shape[0], batch_size):
            out[a : a + batch_size] = model.offsets(local[a : a + batch_size], k, gen)
    return out


def memory_bytes() -> int:
    """This machine's physical memory in bytes."""
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
