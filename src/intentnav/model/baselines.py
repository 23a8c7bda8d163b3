"""The baselines every model is compared with: constant velocity and noisy constant velocity.

Both are MotionModels, so they run wherever the GAN or the flow does (evaluation, fusion, the
estimator). The noisy one rotates the last observed displacement by N(0, sigma_angle) and
scales it by exp(N(0, sigma_speed)), one draw per sample, held for the whole future; its two
noise scales are fitted on a validation split (``fit_noisy_cv``), never on test data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from intentnav.data.statistics import constant_velocity
from intentnav.data.windows import WindowSet
from intentnav.metrics import sample_errors
from intentnav.model.motion import sample_offsets


@dataclass(frozen=True)
class ConstantVelocity:
    """The last observed displacement repeated: k identical samples (k = 1 is the baseline)."""

    obs_len: int
    pred_len: int
    kind = "cv"
    deterministic = True
    noise_mix = "agent"
    neighbours = 0
    kinematics = False

    def noise(self, count: int, k: int, generator: torch.Generator) -> torch.Tensor:
        return torch.zeros(count, k, 0)

    def offsets(
        self,
        past: np.ndarray,
        noise: torch.Tensor,
        neighbours: np.ndarray | None = None,
        kinematics: np.ndarray | None = None,
    ) -> np.ndarray:
        one = constant_velocity(past - past[:, -1:], self.pred_len)
        return np.repeat(one[:, None], noise.shape[1], axis=1)


@dataclass(frozen=True)
class NoisyConstantVelocity:
    """Constant velocity with a random heading change and speed factor per sample.

    angle_std_deg: std of the rotation of the last displacement, degrees.
    log_speed_std: std of the log of its speed factor.
    noise_mix: ``window`` (agents observed together share their draws, as the flow's) or
    ``agent``.
    """

    obs_len: int
    pred_len: int
    angle_std_deg: float = 15.0
    log_speed_std: float = 0.3
    noise_mix: str = "window"
    kind = "noisy_cv"
    deterministic = False
    neighbours = 0
    kinematics = False

    def noise(self, count: int, k: int, generator: torch.Generator) -> torch.Tensor:
        return torch.randn(count, k, 2, generator=generator, dtype=torch.float64)

    def offsets(
        self,
        past: np.ndarray,
        noise: torch.Tensor,
        neighbours: np.ndarray | None = None,
        kinematics: np.ndarray | None = None,
    ) -> np.ndarray:
        z = noise.numpy()
        theta = math.radians(self.angle_std_deg) * z[..., 0]
        speed = np.exp(self.log_speed_std * z[..., 1])
        step = past[:, -1] - past[:, -2]
        c, s = np.cos(theta), np.sin(theta)
        v = np.stack([c * step[:, None, 0] - s * step[:, None, 1], s * step[:, None, 0] + c * step[:, None, 1]], -1)
        v = v * speed[..., None]  # (B, k, 2)
        return v[:, :, None] * np.arange(1, self.pred_len + 1)[None, None, :, None]

    def to_dict(self) -> dict[str, Any]:
        return {"angle_std_deg": self.angle_std_deg, "log_speed_std": self.log_speed_std, "noise_mix": self.noise_mix}


ANGLE_GRID_DEG = (2.0, 5.0, 8.0, 12.0, 16.0, 20.0, 25.0, 30.0, 40.0)
SPEED_GRID = (0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5)


def fit_noisy_cv(val: WindowSet, k: int = 20, seed: int = 0, max_windows: int = 5000) -> NoisyConstantVelocity:
    """Noise scales minimising per-agent min_k ADE + FDE on ``val`` (a grid search over
    ANGLE_GRID_DEG x SPEED_GRID on at most ``max_windows`` windows, one fixed noise seed):
    the strongest noisy constant velocity at the headline metric, chosen without test data."""
    if len(val) > max_windows:
        val = val.subset(np.random.default_rng(seed).choice(len(val), max_windows, replace=False))
    best: tuple[float, NoisyConstantVelocity] | None = None
    for angle in ANGLE_GRID_DEG:
        for speed in SPEED_GRID:
            model = NoisyConstantVelocity(val.obs_len, val.pred_len, angle, speed)
            samples = sample_offsets(model, val.past, k, seed) + val.past[:, -1, None, None]
            ade, fde = sample_errors(samples, val.future)
            score = float(ade.min(1).mean() + fde.min(1).mean())
            if best is None or score < best[0]:
                best = (score, model)
    assert best is not None
    return best[1]
