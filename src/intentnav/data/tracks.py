"""Tracks (timestamped 2-D positions) and their resampling to a fixed time step.

A track is the ground-plane path of one agent: positions ``(T, 2)`` float64 in metres in a
world frame, timestamps ``(T,)`` float64 in seconds, strictly increasing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from intentnav.errors import DataError


@dataclass(frozen=True)
class Track:
    """One agent's path.

    positions: (T, 2) float64, metres, world frame.
    times: (T,) float64, seconds, strictly increasing.
    agent_id: free-form identifier, used in error messages.
    """

    positions: np.ndarray
    times: np.ndarray
    agent_id: str = ""

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float64)
        t = np.asarray(self.times, dtype=np.float64)
        where = f"track {self.agent_id!r}" if self.agent_id else "track"
        if pos.ndim != 2 or pos.shape[1] != 2:
            raise DataError(f"{where}: positions must have shape (T, 2), got {pos.shape}")
        if t.shape != (pos.shape[0],):
            raise DataError(f"{where}: times must have shape ({pos.shape[0]},), got {t.shape}")
        if not (np.isfinite(pos).all() and np.isfinite(t).all()):
            bad = int(np.flatnonzero(~(np.isfinite(pos).all(1) & np.isfinite(t)))[0])
            raise DataError(f"{where}: non-finite position or time at sample {bad}")
        if t.size > 1 and not (np.diff(t) > 0).all():
            bad = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise DataError(f"{where}: timestamps not strictly increasing at sample {bad}")
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "times", t)

    def __len__(self) -> int:
        return int(self.positions.shape[0])


def resample(track: Track, dt: float, max_gap: float | None = None) -> list[Track]:
    """Resample a track to a fixed step by linear interpolation.

    The track is first split wherever two consecutive samples are more than ``max_gap``
    seconds apart (default: ``dt``), so no position is ever interpolated across a gap;
    each piece is then sampled at ``t0, t0 + dt, ...`` up to its last timestamp.

    Returns the pieces as tracks on the regular grid (each with at least one sample).
    """
    if dt <= 0:
        raise DataError(f"resample: dt must be positive, got {dt}")
    gap = dt if max_gap is None else max_gap
    # A tolerance of 1e-9 s keeps exact-dt spacing from counting as a gap.
    breaks = np.flatnonzero(np.diff(track.times) > gap + 1e-9) + 1
    pieces = []
    for k, (a, b) in enumerate(zip(np.r_[0, breaks], np.r_[breaks, len(track)], strict=True)):
        t = track.times[a:b]
        n = int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
        grid = t[0] + dt * np.arange(n)
        pos = np.stack([np.interp(grid, t, track.positions[a:b, i]) for i in range(2)], axis=1)
        suffix = f"#{k}" if len(breaks) else ""
        pieces.append(Track(pos, grid, f"{track.agent_id}{suffix}"))
    return pieces


def sliding_windows(
    positions: np.ndarray, obs_len: int, pred_len: int, stride: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """All windows of ``obs_len`` past and ``pred_len`` future positions of one regular track.

    positions: (T, 2) metres, sampled at a fixed step.
    Returns past (W, obs_len, 2) and future (W, pred_len, 2); the current position is
    ``past[:, -1]`` and the future starts one step after it. W = 0 when T < obs_len + pred_len.
    """
    seq = obs_len + pred_len
    n = positions.shape[0]
    if n < seq:
        empty = np.zeros((0, 0, 2))
        return empty.reshape(0, obs_len, 2), empty.reshape(0, pred_len, 2)
    starts = np.arange(0, n - seq + 1, stride)
    idx = starts[:, None] + np.arange(seq)[None, :]
    win = positions[idx]
    return win[:, :obs_len].copy(), win[:, obs_len:].copy()


def to_relative(past: np.ndarray) -> np.ndarray:
    """Displacements between consecutive positions, first entry zero (as Social-GAN).

    past: (..., M, 2) metres -> (..., M, 2) metres per step.
    """
    rel = np.zeros_like(past)
    rel[..., 1:, :] = np.diff(past, axis=-2)
    return rel


def to_absolute(rel: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Accumulate displacements from a start position.

    rel: (..., N, 2) metres per step; start: (..., 2) metres (the last observed position).
    Returns (..., N, 2) positions, metres.
    """
    return np.cumsum(rel, axis=-2) + start[..., None, :]


KINEMATICS_SPAN = 0.1  # seconds of odometry over which yaw rate and speed are measured
KINEMATICS_FEATURES = 3  # yaw (rad), yaw rate (rad/s), forward speed (m/s)


def odometry_kinematics(
    times: np.ndarray, xy: np.ndarray, yaw: np.ndarray, at: np.ndarray, span: float = KINEMATICS_SPAN
) -> np.ndarray:
    """The vehicle's kinematic state at each time ``at``, from its odometry.

    times: (T,) s, strictly increasing; xy: (T, 2) metres, world frame; yaw: (T,) radians,
    counter-clockwise from the world's +x; at: (W,) s. Returns (W, 3) float64: the yaw at
    ``at`` (radians, wrapped to [-pi, pi)), the yaw rate (rad/s, counter-clockwise positive)
    and the forward speed (m/s along that yaw, negative when reversing), the last two from the
    pose change over the ``span`` seconds before ``at``. Positions and the unwrapped yaw are
    interpolated linearly (held at the odometry's ends), so the dataset and the stream, which
    both call this, agree whatever the odometry's rate.
    """
    times, at = np.asarray(times, dtype=np.float64), np.asarray(at, dtype=np.float64)
    xy, yaw = np.asarray(xy, dtype=np.float64), np.unwrap(np.asarray(yaw, dtype=np.float64))
    if xy.shape != (times.size, 2) or yaw.shape != times.shape:
        raise DataError(f"odometry of {times.size} stamps has positions {xy.shape} and yaws {yaw.shape}")

    def pose(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.stack([np.interp(t, times, xy[:, 0]), np.interp(t, times, xy[:, 1])], -1)
        return p, np.interp(t, times, yaw)

    (p1, y1), (p0, y0) = pose(at), pose(at - span)
    heading = np.stack([np.cos(y1), np.sin(y1)], -1)
    speed = ((p1 - p0) * heading).sum(-1) / span
    return np.stack([(y1 + np.pi) % (2 * np.pi) - np.pi, (y1 - y0) / span, speed], -1)
