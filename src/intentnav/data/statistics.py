"""Dataset statistics that say how hard a split is, with the constant-velocity reference."""

from __future__ import annotations

from typing import Any

import numpy as np

from intentnav.data.windows import WindowSet
from intentnav.metrics import sample_errors


def constant_velocity(past: np.ndarray, pred_len: int) -> np.ndarray:
    """Extrapolate the last observed displacement: past (W, M, 2) -> (W, N, 2) metres."""
    step = past[:, -1] - past[:, -2]
    return past[:, -1, None] + step[:, None] * np.arange(1, pred_len + 1)[None, :, None]


def constant_velocity_errors(windows: WindowSet) -> dict[str, float]:
    """ADE and FDE (metres) of the constant-velocity prediction."""
    pred = constant_velocity(windows.past, windows.pred_len)[:, None]
    ade, fde = sample_errors(pred, windows.future)
    return {"ade": float(ade.mean()), "fde": float(fde.mean())}


def turn_angles(windows: WindowSet, min_step: float = 0.05) -> np.ndarray:
    """|heading change| (degrees) between the last observed and the last future displacement,
    for windows where both move at least ``min_step`` metres per step; NaN elsewhere."""
    a = windows.past[:, -1] - windows.past[:, -2]
    b = windows.future[:, -1] - windows.future[:, -2]
    ok = (np.linalg.norm(a, axis=1) >= min_step) & (np.linalg.norm(b, axis=1) >= min_step)
    d = np.arctan2(b[:, 1], b[:, 0]) - np.arctan2(a[:, 1], a[:, 0])
    d = np.abs((d + np.pi) % (2 * np.pi) - np.pi)
    return np.where(ok, np.degrees(d), np.nan)


def difficulty(windows: WindowSet, turn_deg: float = 30.0) -> dict[str, Any]:
    """How multi-modal a split is: share of moving windows turning by more than ``turn_deg``,
    share of windows that stop or start, and the constant-velocity baseline."""
    ang = turn_angles(windows)
    moving = np.isfinite(ang)
    return {
        "windows": len(windows),
        "moving_fraction": float(moving.mean()),
        f"turn_over_{turn_deg:g}deg_fraction": float((ang[moving] > turn_deg).mean()) if moving.any() else 0.0,
        "constant_velocity": constant_velocity_errors(windows),
    }
