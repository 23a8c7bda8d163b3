"""Traversability: from class probabilities to the likelihood P(X~ | I) of a trajectory.

Per pixel. The paper's constraint is P(x | C) = 1 if the class C at x's pixel is traversable
(and 0 otherwise, away from the special cases below); the segmenter gives P(C | I) per pixel.
Marginalising the unknown class of that pixel,

    P(x | I) = sum_C P(x | C) P(C | I) = sum_{C in traversable} P(C | I),

so the per-pixel traversability map is the sum of the traversable classes' probabilities.
Under the paper's pixel-independence assumption the classes of the N waypoint pixels are
independent given I, so the sum over joint labellings factorises into a product of these
per-waypoint marginals: P(X~ | I) = prod_n P(x_n | I).

Per waypoint:
- 1 at the robot's foot: within ``foot_radius`` metres of the current position, or (with
  ``blind_zone``) in front of the camera, within the image's columns but below its bottom
  edge: the ground between the wheels and the first visible row;
- 0.5 outside the visible area (behind the camera, beyond the horizon or outside the image);
- otherwise the traversability map at the waypoint's pixel, read at the *nearest* pixel
  (its projected (u, v) rounded, halves up), which keeps class boundaries sharp.

Whole-path check (``path_spacing`` > 0, not the paper's): the straight segment leading to
each waypoint (from the current position for the first) is also checked at evenly spaced
interior points, at most ``path_spacing`` metres apart on that segment (each segment its own
count, at most ``MAX_INTERIOR``, so a trajectory's score never depends on the others scored
with it), and waypoint n's value becomes L(x_n) x min over that segment's interior points.
The minimum (not a product) keeps the likelihood's scale independent of how densely a segment
is sampled: it asks whether the segment crosses ground the segmenter calls non-traversable, so
a sample cutting a building's corner between two traversable waypoints is penalised. Interior
points outside the view or at the foot count 1 there (no evidence); the waypoint itself keeps
the 0.5.

Vehicle footprint (``footprint_radius`` > 0, not the paper's): the paper checks the point
where the vehicle's centre will be, but a chair is as wide as a person, so a centre 0.2 m from
a wall is on traversable ground while the chair is in the wall. Each waypoint also reads
``FOOTPRINT_POINTS`` points on the ground circle of that radius around it, and its value is
multiplied by the smallest of those that the image sees (circle points outside the view or at
the foot count 1: no evidence). With the path check on as well, each interior point also reads
the two points that far either side of its segment, so the check covers the corridor the
vehicle sweeps between waypoints (the disc swept along a segment is that corridor plus the
discs at its ends) at a quarter of the cost of a circle per interior point. With occlusion
awareness and ``footprint_structures_only``, a circle point whose pixel shows a non-structure
occluder (at or above its column's free-space boundary: a walker, a pole, a parked car) is no
evidence either, so the circle checks the vehicle's body against the structures (building,
wall, fence) and the ground: a walker beside the path moves on, and what stands still there is
still read by the waypoint itself.

Occlusion awareness (``occlusion``, not the paper's): the paper assumes every pixel shows the
ground, so a waypoint behind a pole or a person reads the pole's pixel and scores 0. Per image
column the *free-space boundary* is the first non-ground pixel from the bottom
(``free_space_rows``; ground = ``ground`` classes, road, sidewalk and terrain by default); the
bottom edge of that pixel is the occluder's foot on the ground. A waypoint whose depth along the
optical axis exceeds the foot's by more than ``occlusion_margin`` metres is *occluded*: its
ground is unseen, so it scores like a waypoint outside the view, but never lower than its
pixel says (max of the two: a low obstacle the ground shows beyond keeps its reading). Only
things one passes behind occlude: where the boundary pixel is a structure (``structures``:
building, wall and fence by default, Cityscapes' construction classes), the ground behind its
face is the structure itself, so that column keeps the paper's reading (its row is -1).
Occlusion behind every non-ground pixel lifted waypoints inside buildings: on the test bag it
raised the violations of every option on from 0.46 % to 0.79 % (DEVELOPERS.md).

Unknown waypoints (outside the view, or occluded) take, in order: the ground memory's value
(``scene.memory``) where it saw that ground, the learned prior's (``scene.prior``) where one is
given, else ``outside_value``. ``memory_trust`` below 1 blends the memory's value with the value
the waypoint would have without it (what the memory saw may have changed, and a rider mostly goes
where they look). A prior may also be combined with the segmentation where the image does see
the ground (``prior_combine``): "fallback" only for unknown waypoints, "max" takes the larger of
the two (ground people walked counts even where the segmentation says otherwise, e.g. shop doors
on ETH/UCY's masks), "product" multiplies them; the path check's and the footprint's points read
that combined value too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numba
import numpy as np

from intentnav.checks import in_ranges
from intentnav.errors import ConfigError, DataError
from intentnav.geometry.camera import MIN_DEPTH
from intentnav.scene.memory import GroundMemory
from intentnav.scene.prior import TrackPrior


@dataclass(frozen=True)
class TraversabilityConfig:
    """How waypoints are scored. Distances in metres."""

    traversable: tuple[str, ...] = ("road", "sidewalk")
    foot_radius: float = 0.5
    blind_zone: bool = True
    outside_value: float = 0.5
    path_spacing: float = 0.0  # metres between checked points along each segment (0: waypoints only, the paper's)
    occlusion: bool = False  # waypoints beyond the free-space boundary count as unseen, not blocked
    ground: tuple[str, ...] = ("road", "sidewalk", "terrain")  # classes that are the ground plane itself
    structures: tuple[str, ...] = ("building", "wall", "fence")  # occluders whose ground behind is themselves
    occlusion_margin: float = 0.5  # metres beyond the occluder's foot before a waypoint counts as behind it
    prior_combine: str = "fallback"  # with a learned prior, in view: fallback (ignore it), max or product
    footprint_radius: float = 0.0  # metres: also check a circle this wide around each point (0: the point, the paper's)
    memory_trust: float = 1.0  # weight of the ground memory's value against the unseen value (0: memory ignored)
    footprint_structures_only: bool = False  # a footprint ignores non-structure occluders (needs occlusion)

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "foot_radius": (0.0, 100.0),
        "outside_value": (0.0, 1.0),
        "path_spacing": (0.0, 100.0),
        "occlusion_margin": (0.0, 100.0),
        "footprint_radius": (0.0, 10.0),
        "memory_trust": (0.0, 1.0),
    }
    COMBINE: ClassVar[tuple[str, ...]] = ("fallback", "max", "product")

    def __post_init__(self) -> None:
        in_ranges(self)
        if not self.traversable:
            raise ConfigError("the traversable class set is empty")
        if self.foot_radius < 0 or not 0 <= self.outside_value <= 1:
            raise ConfigError("foot_radius must be >= 0 and outside_value in [0, 1]")
        if self.prior_combine not in self.COMBINE:
            raise ConfigError(f"prior_combine must be one of {', '.join(self.COMBINE)}, got {self.prior_combine!r}")
        if self.occlusion and not self.ground:
            raise ConfigError("occlusion awareness needs at least one ground class")
        if self.footprint_structures_only and self.footprint_radius > 0 and not self.occlusion:
            raise ConfigError("a footprint of structures only needs occlusion awareness (the free-space rows)")


def traversable_indices(labels: tuple[str, ...], traversable: tuple[str, ...]) -> list[int]:
    """Indices of the traversable class names in a segmenter's label set."""
    missing = [name for name in traversable if name not in labels]
    if missing:
        raise ConfigError(f"traversable classes {missing} are not in the segmenter's labels ({', '.join(labels)})")
    return [labels.index(name) for name in traversable]


def traversability_map(probs: np.ndarray, indices: list[int]) -> np.ndarray:
    """(C, H, W) class probabilities -> (H, W) float32 P(traversable) in [0, 1]."""
    if probs.ndim != 3:
        raise DataError(f"class probabilities must be (C, H, W), got {probs.shape}")
    return np.clip(probs[indices].sum(axis=0, dtype=np.float32), 0.0, 1.0)


def free_space_rows(ground: np.ndarray, structure: np.ndarray | None = None, threshold: float = 0.5) -> np.ndarray:
    """(H, W) P(ground) -> (W,) float32: per column, the row of the first pixel from the
    bottom whose P(ground) is below ``threshold`` (the occluder's foot is that pixel's bottom
    edge), or -1 where the whole column is ground or, given ``structure`` ((H, W)
    P(structure classes)), where that pixel's P(structure) reaches ``threshold``: nothing in
    that column is passed behind."""
    g = np.asarray(ground)
    if g.ndim != 2:
        raise DataError(f"a ground map must be (H, W), got {g.shape}")
    blocked = g < threshold
    first = g.shape[0] - 1 - np.argmax(blocked[::-1], axis=0)
    occluder = blocked.any(axis=0)
    if structure is not None:
        st = np.asarray(structure)
        if st.shape != g.shape:
            raise DataError(f"the structure map must be {g.shape} like the ground map, got {st.shape}")
        occluder &= st[first, np.arange(g.shape[1])] < threshold
    return np.where(occluder, first, -1).astype(np.float32)


# What the kernel found at a point; AT_OCCLUDER is in view, on a non-structure occluder's pixels
# within the occlusion margin of its foot (everything but the footprint's circles reads it as in view).
IN_VIEW, UNSEEN, OCCLUDED, FOOT, AT_OCCLUDER = 0, 1, 2, 3, 4


def waypoint_likelihood(
    offsets: np.ndarray,
    ground_to_pixel: np.ndarray,
    maps: np.ndarray,
    map_index: np.ndarray | None = None,
    cfg: TraversabilityConfig = TraversabilityConfig(),
    memory: GroundMemory | None = None,
    origins: np.ndarray | None = None,
    free_space: np.ndarray | None = None,
    prior: TrackPrior | None = None,
) -> np.ndarray:
    """Likelihood of every waypoint, vectorised over windows x samples x waypoints.

    offsets: (B, K, N, 2) metres, world-frame axes, relative to each window's current
        position (waypoints of K samples for B windows): small numbers wherever the world
        frame's origin is.
    ground_to_pixel: (B, 3, 3) or (3, 3) homographies of those offsets
        (``Camera.relative_to(current)``, see geometry.camera).
    maps: (T, H, W) traversability maps, float in [0, 1] or uint8 (value / 255, a quarter of
        the memory for many frames); ``map_index`` (B,) picks window b's map (default: map b).
    free_space: (T, W) free-space boundary rows of the same maps (``free_space_rows``), needed
        when ``cfg.occlusion``; the homographies must then be metric (depth in metres).
    memory, prior, origins: unknown waypoints (outside the view or occluded) take what
        ``memory`` remembers, else what ``prior`` gives, at offset + origins[b] (world frame,
        (B, 2) metres), ``cfg.outside_value`` where neither is given or the memory knows
        nothing; ``cfg.prior_combine`` says how the prior meets the map where the image sees.
    Returns (B, K, N) float64 in [0, 1]. Pixels are read at the nearest pixel centre
    (halves round up).
    """
    points = np.ascontiguousarray(offsets, dtype=np.float64)
    if points.ndim != 4 or points.shape[-1] != 2:
        raise ValueError(f"offsets must be (B, K, N, 2), got {points.shape}")
    b = points.shape[0]
    if maps.ndim != 3:
        raise ValueError(f"maps must be (T, H, W), got {maps.shape}")
    idx = np.arange(b) if map_index is None else np.asarray(map_index, dtype=np.int64)
    if idx.shape != (b,) or (b and (idx.min() < 0 or idx.max() >= maps.shape[0])):
        raise ValueError(f"map_index must be (B,) = ({b},) indices into {maps.shape[0]} maps")
    g = np.asarray(ground_to_pixel, dtype=np.float64)
    g = np.ascontiguousarray(np.broadcast_to(g, (b, 3, 3)) if g.ndim == 2 else g)
    quantised = maps.dtype == np.uint8
    maps = np.ascontiguousarray(maps if quantised else maps.astype(np.float32, copy=False))
    scale = 1.0 / 255.0 if quantised else 1.0
    if cfg.occlusion:
        if free_space is None:
            raise ValueError("occlusion awareness needs the maps' free-space rows")
        free = np.ascontiguousarray(free_space, dtype=np.float32)
        if free.shape != (maps.shape[0], maps.shape[2]):
            raise ValueError(f"free_space must be (T, W) = {(maps.shape[0], maps.shape[2])}, got {free.shape}")
        ginv = np.ascontiguousarray(np.linalg.inv(g)) if b else g
    else:
        free, ginv = np.full((1, 1), -1.0, dtype=np.float32), g
    if (memory is not None or prior is not None) and origins is None:
        raise ValueError("a memory or a prior needs the windows' origins")
    tail: PriorView = NO_PRIOR
    if prior is not None and cfg.prior_combine != "fallback":
        # the prior's grid goes into the kernels, so the path and footprint points read it too;
        # off the grid a prior reads its floor
        tail = (
            COMBINE_CODE[cfg.prior_combine],
            prior.values(),
            np.asarray(prior.origin, dtype=np.float64),
            float(prior.cfg.resolution),
            float(prior.cfg.floor),
            np.ascontiguousarray(origins, dtype=np.float64).reshape(b, 2),
        )
    view: View = (
        g, ginv, maps, scale, idx, cfg.foot_radius**2, cfg.blind_zone, free, cfg.occlusion, cfg.occlusion_margin,
        *tail,
    )  # fmt: skip

    def score(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = np.empty(pts.shape[:3])
        state = np.empty(pts.shape[:3], dtype=np.int8)
        _likelihood_kernel(pts, view, out, state)
        return out, state

    out, state = score(points)
    out[state == FOOT] = 1.0
    unknown = (state == UNSEEN) | (state == OCCLUDED)
    # world-frame waypoints, for the memory and the prior (which hold their own grids)
    world = None
    if origins is not None and (memory is not None or prior is not None):
        world = points + np.asarray(origins, dtype=np.float64)[:, None, None]
    if unknown.any():
        value = np.full(int(unknown.sum()), cfg.outside_value)
        if world is not None:
            at = world[unknown]
            if prior is not None:
                value = prior.lookup(at)
            if memory is not None:
                remembered, known = memory.lookup(at)
                trust = cfg.memory_trust
                value = np.where(known, trust * np.clip(remembered, 0.0, 1.0) + (1.0 - trust) * value, value)
        occluded = state[unknown] == OCCLUDED
        out[unknown] = np.where(occluded, np.maximum(out[unknown], value), value)
    # Both checks skip points already at 0 (``out > 0``): what they return multiplies them.
    low = np.empty(points.shape[:3])
    skip = AT_OCCLUDER if cfg.footprint_structures_only else -1  # the state the circles take as no evidence
    if cfg.path_spacing > 0 and points.size:
        _path_kernel(points, np.ascontiguousarray(out > 0), cfg.path_spacing, cfg.footprint_radius, skip, view, low)
        out = out * low
    if cfg.footprint_radius > 0 and points.size:
        _footprint_kernel(
            points, np.ascontiguousarray(out > 0), FOOTPRINT_CIRCLE, cfg.footprint_radius, skip, view, low
        )
        out = out * low
    return out


MAX_INTERIOR = 32  # interior points per segment at most
FOOTPRINT_POINTS = 8  # points on a footprint's circle, 45 degrees apart (0.27 m at a 0.35 m radius)
FOOTPRINT_CIRCLE = np.stack(
    [np.cos(2 * np.pi * np.arange(FOOTPRINT_POINTS) / FOOTPRINT_POINTS),
     np.sin(2 * np.pi * np.arange(FOOTPRINT_POINTS) / FOOTPRINT_POINTS)], axis=1,
)  # fmt: skip


# The kernels read the view through one tuple (homographies (B, 3, 3), their inverses, maps,
# map scale, map index (B,), squared foot radius, blind zone, free-space rows, occlusion,
# occlusion margin, then the prior's combination code, its (Gy, Gx) values, grid origin
# (2,), resolution, value off the grid and the windows' origins (B, 2)), built once per call
# by waypoint_likelihood.
PriorView = tuple[int, np.ndarray, np.ndarray, float, float, np.ndarray]  # the view's tail: the prior's grid
View = tuple[
    np.ndarray, np.ndarray, np.ndarray, float, np.ndarray, float, bool, np.ndarray, bool, float,
    int, np.ndarray, np.ndarray, float, float, np.ndarray,
]  # fmt: skip
COMBINE_CODE = {"fallback": 0, "max": 1, "product": 2}
NO_PRIOR: PriorView = (0, np.zeros((1, 1)), np.zeros(2), 1.0, 0.0, np.zeros((1, 2)))  # no prior in view


@numba.njit(cache=True, nogil=True, inline="always")
def _score_point(x: float, y: float, b: int, view: View) -> tuple[float, int]:
    """One ground point of window b: (value, state), as waypoint_likelihood scores it."""
    g, ginv, maps, scale, map_index, foot_r2, blind, free, occlusion, margin = view[:10]
    m = map_index[b]
    height, width = maps.shape[1], maps.shape[2]
    if x * x + y * y <= foot_r2:
        return 0.0, FOOT
    w = g[b, 2, 0] * x + g[b, 2, 1] * y + g[b, 2, 2]
    if not w > MIN_DEPTH:  # behind the camera or at the horizon (or NaN)
        return 0.0, UNSEEN
    u = math.floor((g[b, 0, 0] * x + g[b, 0, 1] * y + g[b, 0, 2]) / w + 0.5)
    v = math.floor((g[b, 1, 0] * x + g[b, 1, 1] * y + g[b, 1, 2]) / w + 0.5)
    if u < 0 or u > width - 1 or v < 0:
        return 0.0, UNSEEN
    if v > height - 1:  # below the bottom edge, within the columns: the blind zone
        return 0.0, FOOT if blind else UNSEEN
    value = maps[m, int(v), int(u)] * scale
    state = IN_VIEW
    if occlusion:
        row = free[m, int(u)]
        if row >= 0 and v < row:  # above the column's first non-ground pixel
            vf = row + 0.5  # that pixel's bottom edge: the occluder's foot
            hw = ginv[b, 2, 0] * u + ginv[b, 2, 1] * vf + ginv[b, 2, 2]
            if hw != 0.0:
                fx = (ginv[b, 0, 0] * u + ginv[b, 0, 1] * vf + ginv[b, 0, 2]) / hw
                fy = (ginv[b, 1, 0] * u + ginv[b, 1, 1] * vf + ginv[b, 1, 2]) / hw
                foot = g[b, 2, 0] * fx + g[b, 2, 1] * fy + g[b, 2, 2]
                if foot > MIN_DEPTH:
                    if w > foot + margin:
                        return value, OCCLUDED
                    state = AT_OCCLUDER
    combine, pvals, porigin, res, off, origins = view[10:]
    if combine:  # the learned prior where the image sees: the same nearest cell as TrackPrior.lookup
        j = math.floor((x + origins[b, 0] - porigin[0]) / res)
        i = math.floor((y + origins[b, 1] - porigin[1]) / res)
        p = pvals[i, j] if 0 <= i < pvals.shape[0] and 0 <= j < pvals.shape[1] else off
        value = max(value, p) if combine == 1 else value * p
    return value, state


@numba.njit(cache=True, nogil=True)
def _likelihood_kernel(points: np.ndarray, view: View, out: np.ndarray, state: np.ndarray) -> None:
    """(B, K, n, 2) points -> out, state (B, K, n): each point's value and state."""
    for b in range(points.shape[0]):
        for k in range(points.shape[1]):
            for n in range(points.shape[2]):
                out[b, k, n], state[b, k, n] = _score_point(points[b, k, n, 0], points[b, k, n, 1], b, view)


@numba.njit(cache=True, nogil=True)
def _footprint_kernel(
    points: np.ndarray, need: np.ndarray, circle: np.ndarray, radius: float, skip: int, view: View, out: np.ndarray
) -> None:
    """Per needed point, the smallest in-view value on its circle (1 if none is in view; points
    in state ``skip`` are no evidence)."""
    for b in range(points.shape[0]):
        for k in range(points.shape[1]):
            for n in range(points.shape[2]):
                low = 1.0
                for p in range(circle.shape[0] if need[b, k, n] else 0):
                    x, y = points[b, k, n, 0] + radius * circle[p, 0], points[b, k, n, 1] + radius * circle[p, 1]
                    value, st = _score_point(x, y, b, view)
                    if st in (IN_VIEW, AT_OCCLUDER) and st != skip and value < low:
                        low = value
                        if low <= 0.0:  # nothing is lower
                            break
                out[b, k, n] = low


@numba.njit(cache=True, nogil=True)
def _path_kernel(
    points: np.ndarray,
    need: np.ndarray,
    spacing: float,
    radius: float,
    skip: int,
    view: View,
    out: np.ndarray,
) -> None:
    """Per needed waypoint, the smallest value along its incoming segment (1 if none is in view;
    the corridor's edge points in state ``skip`` are no evidence)."""
    for b in range(points.shape[0]):
        for k in range(points.shape[1]):
            for n in range(points.shape[2]):
                out[b, k, n] = 1.0
                if not need[b, k, n]:
                    continue
                x0 = points[b, k, n - 1, 0] if n else 0.0
                y0 = points[b, k, n - 1, 1] if n else 0.0
                dx, dy = points[b, k, n, 0] - x0, points[b, k, n, 1] - y0
                length = math.sqrt(dx * dx + dy * dy)
                if not length < math.inf:
                    continue
                count = min(MAX_INTERIOR, max(0, math.ceil(length / spacing) - 1))
                # the corridor's edges: radius metres either side, perpendicular to the segment
                ex, ey = (-dy * radius / length, dx * radius / length) if radius > 0 and length > 0 else (0.0, 0.0)
                low = 1.0
                for j in range(1, count + 1):
                    f = j / (count + 1)
                    px, py = x0 + f * dx, y0 + f * dy
                    value, st = _score_point(px, py, b, view)
                    if st not in (IN_VIEW, AT_OCCLUDER):
                        value = 1.0
                    if value > 0.0 and radius > 0:
                        edge = 1.0
                        for side in (1.0, -1.0):
                            v2, st2 = _score_point(px + side * ex, py + side * ey, b, view)
                            if st2 in (IN_VIEW, AT_OCCLUDER) and st2 != skip and v2 < edge:
                                edge = v2
                        value *= edge
                    if value < low:
                        low = value
                        if low <= 0.0:  # nothing is lower
                            break
                out[b, k, n] = low


def trajectory_likelihood(waypoints: np.ndarray) -> np.ndarray:
    """(..., N) per-waypoint likelihoods -> (...,) their product, P(X~ | I) up to scale."""
    return np.prod(waypoints, axis=-1)
