"""One interface over every motion model P(X~ | X): the GAN, the flow, the baselines.

A motion model draws i.i.d. future trajectories given the past; everything above this layer
(fusion, estimator, evaluation) sees only ``MotionModel`` and the two sampling functions here.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from intentnav import checks
from intentnav.data.tracks import KINEMATICS_FEATURES
from intentnav.errors import ConfigError, DataError


@contextmanager
def evaluating(module: torch.nn.Module) -> Iterator[None]:
    """Run a block with ``module`` in eval mode, restoring training mode after. A module that
    is in eval mode already is left alone: walking its tree costs a millisecond a call online."""
    if not module.training:
        yield
        return
    module.eval()
    try:
        yield
    finally:
        module.train()


@runtime_checkable
class MotionModel(Protocol):
    """What the estimator needs of a motion model.

    ``kind`` names the model (``gan``, ``flow``, ``cv``, ``noisy_cv``); ``deterministic``
    models return k identical samples (no density to score). A sample is a deterministic
    function (``offsets``) of a noise draw (``noise``), so every sample is an i.i.d. draw,
    equally probable, and rejection sampling on them stays exact. ``noise_mix`` says whether
    agents observed together (one window group) share their k noise draws (``window``,
    Social-GAN's ``noise_mix_type='global'``) or each draws its own (``agent``): a coupling of
    the agents' samples that leaves every agent's own k draws i.i.d. ``neighbours`` is how many
    other agents of the window's group (``neighbour_features``) ``offsets`` takes, 0 for a
    single-agent model, which then gets None. ``kinematics`` says whether ``offsets`` needs the
    vehicle's odometry at the current step (``WindowSet.kinematics``).
    """

    kind: str
    deterministic: bool

    @property
    def neighbours(self) -> int: ...

    @property
    def kinematics(self) -> bool: ...

    @property
    def noise_mix(self) -> str: ...

    @property
    def obs_len(self) -> int: ...

    @property
    def pred_len(self) -> int: ...

    def noise(self, count: int, k: int, generator: torch.Generator) -> torch.Tensor:
        """(count, k, ...) noise for k samples of ``count`` windows, drawn from ``generator``."""
        ...

    def offsets(
        self,
        past: np.ndarray,
        noise: torch.Tensor,
        neighbours: np.ndarray | None = None,
        kinematics: np.ndarray | None = None,
    ) -> np.ndarray:
        """past (B, M, 2) float64 metres, world frame, noise (B, k, ...) from ``noise``,
        neighbours (B, J, 5) from ``neighbour_features`` (J = ``self.neighbours``) or None,
        kinematics (B, 3) (yaw, yaw rate, forward speed; given when ``self.kinematics``) ->
        (B, k, N, 2) float64 metres, the future positions minus ``past[:, -1]`` (world axes)."""
        ...


NEIGHBOUR_FEATURES = 5  # relative position (2), last displacement (2), present (1)


def window_blocks(windows: int, k: int, rows: int) -> Iterator[slice]:
    """Slices of whole windows, at most ``rows`` samples each (but at least one window; one
    empty slice when there are no windows), over ``windows`` windows of ``k`` samples: what a
    model samples at once to stay in the CPU's caches. The numbers equal one block's up to
    float32 rounding (a matrix product's kernel depends on its number of rows)."""
    step = max(1, rows // max(1, k))
    return (slice(a, a + step) for a in range(0, max(1, windows), step))


def neighbour_features(past: np.ndarray, group: np.ndarray | None, count: int) -> np.ndarray:
    """The ``count`` nearest other agents of each window's group at its current step.

    past: (W, M, 2) float64 metres, world frame (windows of one group share their time steps);
    group: (W,) or None (no window has neighbours). Returns (W, count, 5) float64: per
    neighbour, nearest first, its current position minus the window's (metres, world axes), its
    last displacement (metres per step, world axes) and 1; rows of zeros where the group has
    fewer.
    """
    w = past.shape[0]
    out = np.zeros((w, count, NEIGHBOUR_FEATURES))
    if group is None or count == 0 or w < 2:
        return out
    pos, step = past[:, -1], past[:, -1] - past[:, -2]
    order = np.argsort(np.asarray(group), kind="stable")
    g = np.asarray(group)[order]
    bounds = np.flatnonzero(np.r_[True, g[1:] != g[:-1], True])
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if b - a < 2:
            continue
        idx = order[a:b]
        rel = pos[idx][None, :] - pos[idx][:, None]  # (n, n, 2): agent j seen from agent i
        dist = np.sqrt((rel**2).sum(-1))
        np.fill_diagonal(dist, np.inf)
        near = np.argsort(dist, axis=1, kind="stable")[:, : min(count, b - a - 1)]  # (n, c)
        rows = np.arange(b - a)[:, None]
        c = near.shape[1]
        out[idx, :c, :2] = rel[rows, near]
        out[idx, :c, 2:4] = step[idx][near]
        out[idx, :c, 4] = 1.0
    return out


def sample_futures(
    model: MotionModel,
    past: np.ndarray,
    k: int,
    seed: int | torch.Generator | None = 0,
    batch_size: int = 4096,
    group: np.ndarray | None = None,
    kinematics: np.ndarray | None = None,
) -> np.ndarray:
    """k future trajectories for every window: the proposal distribution P(X~ | X).

    past: (W, M, 2) float64, metres, world frame. group: optional (W,) integers, windows
    observed together (``WindowSet.group``); a model whose ``noise_mix`` is ``window`` gives
    the windows of one group the same k noise draws, and one with ``neighbours`` sees the
    group's other agents. kinematics: (W, 3) ``WindowSet.kinematics``, needed by a model
    whose ``kinematics`` is set (ignored by the others).
    Returns (W, k, N, 2) float64, metres, world frame. Repeatable for a given seed; a
    ``torch.Generator`` continues its stream.
    """
    past = checks.positions(past, (None, model.obs_len, 2))
    out = sample_offsets(model, past, k, seed, batch_size, group, kinematics=kinematics)
    return out + past[:, -1][:, None, None, :]


def require_kinematics(
    model: MotionModel, kinematics: np.ndarray | None, windows: int, where: str = "these windows"
) -> np.ndarray | None:
    """The (W, 3) kinematics a model needs, checked (None for a model that takes none)."""
    if not model.kinematics:
        return None
    if kinematics is None:
        raise DataError(
            f"this {model.kind} model reads the vehicle's odometry kinematics (yaw, yaw rate, speed) "
            f"and {where} have none (ETH/UCY has no odometry); use a model without --kinematics"
        )
    kin = np.asarray(kinematics, dtype=np.float64)
    if kin.shape != (windows, KINEMATICS_FEATURES):
        raise DataError(f"kinematics must be ({windows}, {KINEMATICS_FEATURES}) like the windows, got {kin.shape}")
    if not np.isfinite(kin).all():
        raise DataError("the odometry has no usable orientation (non-finite kinematics); this model needs it")
    return kin


def sample_offsets(
    model: MotionModel,
    past: np.ndarray,
    k: int,
    seed: int | torch.Generator | None = 0,
    batch_size: int = 4096,
    group: np.ndarray | None = None,
    neighbours: np.ndarray | None = None,
    kinematics: np.ndarray | None = None,
) -> np.ndarray:
    """As ``sample_futures``, relative to each window's current position ``past[:, -1]``:
    (W, k, N, 2) float64 metres. Models see the past relative to its current position (taken
    in float64), so samples do not depend on where the world frame's origin lies.
    ``neighbours`` (W, J, 5): the windows' ``neighbour_features`` when they were taken from a
    larger set than ``past`` (default: from ``past`` and ``group``)."""
    past = checks.positions(past, (None, model.obs_len, 2))
    k = checks.whole(k, "k")
    kin = require_kinematics(model, kinematics, past.shape[0])
    need = 4 * past.shape[0] * k * model.pred_len * 2 * 8  # bytes: the output and torch's copies
    if need > memory_bytes() / 2:
        raise ConfigError(
            f"k = {k} for {past.shape[0]} windows needs about {need / 2**30:.1f} GiB, more than half of this "
            f"machine's {memory_bytes() / 2**30:.1f} GiB; use a smaller k or fewer windows"
        )
    gen = seed if isinstance(seed, torch.Generator) else torch.Generator().manual_seed(checks.seed(seed or 0))
    out = np.empty((past.shape[0], k, model.pred_len, 2))
    local = past - past[:, -1:]
    shared: tuple[np.ndarray, torch.Tensor] | None = None
    if group is not None and model.noise_mix == "window":
        group = np.asarray(group)
        if group.shape != (past.shape[0],):
            raise DataError(f"group must be ({past.shape[0]},) like the windows, got {group.shape}")
        _, inverse = np.unique(group, return_inverse=True)
        if inverse.max(initial=-1) + 1 < len(group):  # else nothing to share: draw as without groups
            shared = (inverse, model.noise(int(inverse.max()) + 1, k, gen))
    feats = neighbours
    if feats is None and model.neighbours:
        feats = neighbour_features(past, group, model.neighbours)
    with torch.inference_mode():
        for a in range(0, past.shape[0], batch_size):
            b = min(a + batch_size, past.shape[0])
            noise = model.noise(b - a, k, gen) if shared is None else shared[1][torch.as_tensor(shared[0][a:b])]
            out[a:b] = model.offsets(
                local[a:b], noise, None if feats is None else feats[a:b], None if kin is None else kin[a:b]
            )
    return out


def memory_bytes() -> int:
    """This machine's physical memory in bytes."""
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
