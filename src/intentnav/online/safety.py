"""Safety-layer queries on k intentions.

The k intentions of an estimate are equally probable draws of the rider's future, so the
probability of an event is the share of intentions in which it happens (a Monte Carlo
estimate with standard error sqrt(p (1 - p) / k)).

Frames and units: everything is in the intentions' frame (the world frame of the
estimate), metres and seconds. An intention is a path: it starts at ``current`` (time 0)
and goes straight from waypoint to waypoint, waypoint i (0-based) reached at (i + 1) dt.
A query with horizon T looks at the path up to time T (the last segment cut where T falls,
nothing beyond the last waypoint). Segments are tested exactly (not sampled), so a path
cutting through a polygon's corner between two waypoints counts as entering it; touching
an edge counts too.

Every query function is vectorised over Q queries: their arguments carry a leading Q axis
and the result is (Q,) probabilities.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from intentnav.checks import MAX_COORDINATE
from intentnav.errors import DataError

MAX_HORIZON = 3600.0  # seconds


def _intentions(trajectories: np.ndarray, current: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    try:
        traj = np.asarray(trajectories, dtype=np.float64)
        cur = np.asarray(current, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"intentions must be (k, N, 2) metres and the current position (2,) ({exc})") from exc
    if traj.ndim != 3 or traj.shape[2] != 2 or traj.shape[0] < 1 or traj.shape[1] < 1:
        raise DataError(f"intentions must be (k, N, 2) metres, got {traj.shape}")
    if cur.shape != (2,):
        raise DataError(f"the current position must be (2,) metres, got {cur.shape}")
    if not (np.isfinite(traj).all() and np.isfinite(cur).all()):
        raise DataError("intentions or the current position are not finite")
    _bounded(traj, "intentions")
    _bounded(cur, "the current position")
    # Everything is computed relative to the current position (large world frames).
    return traj - cur, np.zeros(2)


def _bounded(a: np.ndarray, what: str) -> None:
    if a.size and np.abs(a).max() > MAX_COORDINATE:
        raise DataError(f"{what} lie more than {MAX_COORDINATE:g} m from the origin")


def _relative(a: np.ndarray, current: np.ndarray, what: str) -> np.ndarray:
    if not np.isfinite(a).all():
        raise DataError(f"{what} are not finite")
    _bounded(a, what)
    return a - np.asarray(current, dtype=np.float64)


def _per_query(value: np.ndarray | float, q: int, what: str) -> np.ndarray:
    try:
        return np.broadcast_to(np.asarray(value, dtype=np.float64), (q,))
    except (TypeError, ValueError) as exc:
        raise DataError(f"{what}: one value or one per query ({q}), got {np.shape(value)}") from exc


def _horizons(horizon: np.ndarray | float, q: int) -> np.ndarray:
    h = _per_query(horizon, q, "horizons")
    if not (np.isfinite(h).all() and (h > 0).all() and (h <= MAX_HORIZON).all()):
        raise DataError(f"horizons must be positive seconds, at most {MAX_HORIZON:g}")
    return h


def path_segments(
    trajectories: np.ndarray, current: np.ndarray, dt: float, horizon: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The intentions' straight segments up to each horizon.

    trajectories: (k, N, 2) metres; current: (2,) metres; dt: s per step; horizon: (Q,) s.
    Returns start (k, N, 2), end (Q, k, N, 2) (segment i cut at the horizon) and valid
    (Q, N) bool (segment i starts before the horizon).
    """
    if not dt > 0:
        raise DataError(f"dt must be positive seconds, got {dt}")
    n = trajectories.shape[1]
    pts = np.concatenate([np.broadcast_to(current, (trajectories.shape[0], 1, 2)), trajectories], axis=1)
    start, stop = pts[:, :-1], pts[:, 1:]
    frac = np.clip((horizon[:, None] - dt * np.arange(n)[None]) / dt, 0.0, 1.0)  # (Q, N)
    end = start[None] + frac[:, None, :, None] * (stop - start)[None]
    return start, end, frac > 0


def _cross(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    return ax * by - ay * bx


def probability_enters(
    trajectories: np.ndarray,
    current: np.ndarray,
    polygons: np.ndarray | list[np.ndarray],
    horizon: np.ndarray | float,
    dt: float = 0.5,
) -> np.ndarray:
    """P(the rider's path enters polygon q within horizon q seconds), for Q polygons.

    trajectories: (k, N, 2) metres; current: (2,) metres (where every path starts);
    polygons: (Q, V, 2) metres, or a list of Q (V_q, 2) arrays (simple polygons, either
    orientation, V >= 3); horizon: (Q,) or one value, seconds; dt: s per step.
    Returns (Q,) probabilities; a path starting inside a polygon has entered it.
    """
    traj, cur = _intentions(trajectories, current)
    try:
        polys = [np.asarray(p, dtype=np.float64) for p in polygons]
    except (TypeError, ValueError) as exc:
        raise DataError(f"polygons must be arrays of (V, 2) metres ({exc})") from exc
    if not polys or any(p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3 for p in polys):
        raise DataError("polygons must be Q >= 1 arrays of (V >= 3, 2) metres")
    polys = [_relative(p, current, "polygon vertices") for p in polys]
    q, v = len(polys), max(p.shape[0] for p in polys)
    # Pad with the last vertex repeated: the padding edges have zero length and change
    # neither the crossing count nor the intersection test.
    verts = np.stack([np.concatenate([p, np.repeat(p[-1:], v - p.shape[0], axis=0)]) for p in polys])
    c, d = verts, np.roll(verts, -1, axis=1)  # edges c -> d, (Q, V, 2)
    start, end, valid = path_segments(traj, cur, dt, _horizons(horizon, q))
    a = np.broadcast_to(start[None], end.shape)[..., None, :]  # (Q, k, N, 1, 2)
    b = end[..., None, :]
    c5, d5 = c[:, None, None], d[:, None, None]  # (Q, 1, 1, V, 2)
    ex, ey = d5[..., 0] - c5[..., 0], d5[..., 1] - c5[..., 1]
    sx, sy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    d1 = _cross(ex, ey, a[..., 0] - c5[..., 0], a[..., 1] - c5[..., 1])
    d2 = _cross(ex, ey, b[..., 0] - c5[..., 0], b[..., 1] - c5[..., 1])
    d3 = _cross(sx, sy, c5[..., 0] - a[..., 0], c5[..., 1] - a[..., 1])
    d4 = _cross(sx, sy, d5[..., 0] - a[..., 0], d5[..., 1] - a[..., 1])
    boxes = (
        (np.minimum(a[..., 0], b[..., 0]) <= np.maximum(c5[..., 0], d5[..., 0]))
        & (np.minimum(c5[..., 0], d5[..., 0]) <= np.maximum(a[..., 0], b[..., 0]))
        & (np.minimum(a[..., 1], b[..., 1]) <= np.maximum(c5[..., 1], d5[..., 1]))
        & (np.minimum(c5[..., 1], d5[..., 1]) <= np.maximum(a[..., 1], b[..., 1]))
    )
    crosses = ((d1 * d2 <= 0) & (d3 * d4 <= 0) & boxes).any(-1)  # (Q, k, N)
    inside = _inside(end, c, d) | _inside(np.broadcast_to(start[None], end.shape), c, d)
    hit = ((crosses | inside) & valid[:, None, :]).any(-1)  # (Q, k)
    return hit.mean(axis=1)


def _inside(points: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Even-odd rule: points (Q, k, N, 2) inside polygon q with edges c -> d (Q, V, 2)."""
    px, py = points[..., None, 0], points[..., None, 1]
    cx, cy = c[:, None, None, :, 0], c[:, None, None, :, 1]
    dx, dy = d[:, None, None, :, 0], d[:, None, None, :, 1]
    straddles = (cy > py) != (dy > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = cx + (py - cy) * (dx - cx) / np.where(straddles, dy - cy, 1.0)
    return ((straddles & (px < x_at)).sum(-1) % 2) == 1


def probability_near(
    trajectories: np.ndarray,
    current: np.ndarray,
    points: np.ndarray,
    radius: np.ndarray | float,
    horizon: np.ndarray | float,
    dt: float = 0.5,
) -> np.ndarray:
    """P(the rider's path passes within radius q of point q within horizon q), for Q points.

    trajectories: (k, N, 2) metres; current: (2,) metres; points: (Q, 2) metres; radius:
    (Q,) or one value, metres; horizon: (Q,) or one value, seconds. Returns (Q,).
    """
    traj, cur = _intentions(trajectories, current)
    try:
        pts = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"points must be (Q, 2) metres ({exc})") from exc
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise DataError(f"points must be (Q, 2) metres, got {pts.shape}")
    pts = _relative(pts, current, "points")
    q = pts.shape[0]
    r = _per_query(radius, q, "radii")
    if not (np.isfinite(r).all() and (r >= 0).all()):
        raise DataError("radii must be non-negative metres")
    start, end, valid = path_segments(traj, cur, dt, _horizons(horizon, q))
    seg = end - start[None]  # (Q, k, N, 2)
    rel = pts[:, None, None] - start[None]
    length2 = (seg**2).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(np.where(length2 > 0, (rel * seg).sum(-1) / np.where(length2 > 0, length2, 1.0), 0.0), 0, 1)
    dist = np.linalg.norm(rel - s[..., None] * seg, axis=-1)
    hit = ((dist <= r[:, None, None]) & valid[:, None, :]).any(-1)
    return hit.mean(axis=1)


@dataclass(frozen=True)
class HeadingDistribution:
    """Where the intentions head: the direction from the current position to the position
    at the horizon, radians counter-clockwise from the frame's +x axis, in [-pi, pi).

    edges: (B + 1,) bin edges; probability: (B,) share of intentions per bin; stationary:
    share moving less than ``min_distance`` (no heading; probability + stationary sum to
    1); mean: circular mean of the moving ones (NaN if none); resultant: its mean resultant
    length in [0, 1] (1: all the same heading; near 0: spread all round).
    """

    edges: np.ndarray
    probability: np.ndarray
    stationary: float
    mean: float
    resultant: float


def heading_distribution(
    trajectories: np.ndarray,
    current: np.ndarray,
    horizon: float,
    dt: float = 0.5,
    bins: int = 16,
    min_distance: float = 0.2,
) -> HeadingDistribution:
    """The predicted heading distribution at ``horizon`` seconds (see HeadingDistribution).

    trajectories: (k, N, 2) metres; current: (2,) metres; dt: s per step; min_distance: metres.
    """
    traj, cur = _intentions(trajectories, current)
    if not (isinstance(bins, int) and bins >= 1):
        raise DataError(f"bins must be a whole number >= 1, got {bins}")
    _, end, valid = path_segments(traj, cur, dt, _horizons(horizon, 1))
    last = int(np.flatnonzero(valid[0])[-1])
    disp = end[0, :, last] - cur  # (k, 2)
    moving = np.linalg.norm(disp, axis=1) >= min_distance
    angle = np.arctan2(disp[:, 1], disp[:, 0])
    edges = np.linspace(-np.pi, np.pi, bins + 1)
    idx = np.clip(np.searchsorted(edges, angle[moving], side="right") - 1, 0, bins - 1)
    prob = np.bincount(idx, minlength=bins) / traj.shape[0]
    if moving.any():
        z = np.exp(1j * angle[moving]).mean()
        mean, resultant = float(np.angle(z)), float(np.abs(z))
    else:
        mean, resultant = float("nan"), 0.0
    return HeadingDistribution(edges, prob, float(1 - moving.mean()), mean, resultant)
