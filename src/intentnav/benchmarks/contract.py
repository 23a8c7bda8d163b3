"""The contract every fuzzed input and hostile file is held to: it works, with finite,
in-range outputs, or it is refused with the project's own one-line error."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.errors import IntentNavError

Outcome = str  # "ok" or "refused" (a one-line IntentNavError); anything else raises


def outcome(fn: Callable[[], Any]) -> Outcome:
    """Run ``fn``: "ok", or "refused" for a one-line IntentNavError; re-raise anything else."""
    try:
        fn()
    except IntentNavError as exc:
        text = str(exc)
        if not text or "\n" in text:
            raise AssertionError(f"error message is not one line: {text!r}") from exc
        return "refused"
    return "ok"


def finite(a: Any, what: str, low: float = -math.inf, high: float = math.inf) -> None:
    a = np.asarray(a, dtype=np.float64)
    if not np.isfinite(a).all() or (a.size and (a.min() < low or a.max() > high)):
        raise AssertionError(f"{what}: non-finite or outside [{low}, {high}]")


def small_bag(folder: Path) -> bytes:
    """The bytes of a short, valid simulated bag (64 x 48, 6 s)."""
    from intentnav.sim.recorder import RecordConfig, record_bag
    from intentnav.sim.renderer import CameraConfig
    from intentnav.sim.world import WorldConfig

    path = folder / "valid.bag"
    world = WorldConfig(blocks_x=2, blocks_y=2, block_size=30.0, margin=10.0, seed=1)
    record_bag(path, RecordConfig(minutes=0.1, world=world, camera=CameraConfig(width=64, height=48)), 0)
    return path.read_bytes()
