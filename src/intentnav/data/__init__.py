"""Trajectory data: tracks, windows and the adapters that produce them."""

from intentnav.data.tracks import Track, resample, sliding_windows, to_absolute, to_relative
from intentnav.data.windows import SPLITS, SceneInputs, TrajectoryAdapter, WindowSet, require_nonempty

__all__ = [
    "SPLITS",
    "SceneInputs",
    "Track",
    "TrajectoryAdapter",
    "WindowSet",
    "require_nonempty",
    "resample",
    "sliding_windows",
    "to_absolute",
    "to_relative",
]
