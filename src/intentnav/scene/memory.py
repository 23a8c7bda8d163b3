"""A ground memory: what earlier camera frames saw, for waypoints the current frame cannot see.

A bird's-eye grid of P(traversable) in the world (odometry) frame, filled from each frame's
traversability map projected onto the ground (each visible cell centre reads its pixel, the
nearest one) and fused over frames as a weighted mean. An observation's weight is
1 / (1 + (d / ``falloff``)^2) for a cell d metres from the camera (far ground covers few
pixels and is segmented less reliably), and all weights halve every ``half_life`` seconds,
so recent, near views dominate and old ones fade. A cell whose weight fell below
``min_weight`` (or was never seen) is unknown. Given the frame's free-space rows
(``traversability.free_space_rows``), ground more than ``margin`` metres beyond a column's
occluder foot is not remembered: its pixel shows the occluder (a person walking ahead would
otherwise leave a blocked shadow on the ground behind them). Memory is bounded: the grid covers
``radius`` metres around the newest camera and is recentred (shifted by whole cells, what
falls off is forgotten) when the camera moves more than a quarter of it.

Frames and units: world frame metres, the grid's origin a float64 multiple of the cell size;
stamps in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from intentnav.checks import in_ranges
from intentnav.errors import DataError
from intentnav.geometry.camera import Camera, project_ground


@dataclass(frozen=True)
class MemoryConfig:
    resolution: float = 0.25  # grid cell size, metres
    radius: float = 30.0  # metres kept around the newest camera
    half_life: float = 20.0  # seconds for an observation's weight to halve
    falloff: float = 10.0  # metres from the camera at which an observation weighs half
    min_weight: float = 0.05  # below this total weight a cell is unknown

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "resolution": (0.01, 10.0),
        "radius": (1.0, 1000.0),
        "half_life": (0.01, 1e6),
        "falloff": (0.01, 1000.0),
        "min_weight": (0.0, 1e6),
    }

    def __post_init__(self) -> None:
        in_ranges(self)


class GroundMemory:
    """See the module docstring. ``add`` frames in time order; ``lookup`` any time."""

    def __init__(self, cfg: MemoryConfig = MemoryConfig()) -> None:
        self.cfg = cfg
        self.n = int(np.ceil(2 * cfg.radius / cfg.resolution))
        self.origin: np.ndarray | None = None  # world position of cell (0, 0)'s corner
        self.value = np.zeros((self.n, self.n))  # weighted sum of P(traversable)
        self.weight = np.zeros((self.n, self.n))
        self.time = -np.inf
        centre = (np.arange(self.n) + 0.5) * cfg.resolution
        self._cells = np.stack(np.meshgrid(centre, centre, indexing="xy"), axis=-1)  # (n, n, 2): x, y

    def _recentre(self, xy: np.ndarray) -> None:
        res = self.cfg.resolution
        new = np.round((xy - self.cfg.radius) / res) * res
        if self.origin is None:
            self.origin = new
            return
        shift = np.round((new - self.origin) / res).astype(np.int64)  # cells, (x, y)
        value, weight = np.zeros_like(self.value), np.zeros_like(self.weight)
        n = self.n
        sx, sy = int(shift[0]), int(shift[1])
        if abs(sx) < n and abs(sy) < n:
            src = (slice(max(sy, 0), n + min(sy, 0)), slice(max(sx, 0), n + min(sx, 0)))
            dst = (slice(max(-sy, 0), n + min(-sy, 0)), slice(max(-sx, 0), n + min(-sx, 0)))
            value[dst], weight[dst] = self.value[src], self.weight[src]
        self.value, self.weight, self.origin = value, weight, self.origin + shift * res

    def add(
        self,
        traversability: np.ndarray,
        camera: Camera,
        stamp: float,
        free_space: np.ndarray | None = None,
        margin: float = 0.0,
    ) -> None:
        """Fuse one frame: its (H, W) P(traversable) map, the camera that took it, its stamp;
        optionally its (W,) free-space rows (-1: no occluder) and the occlusion margin (metres),
        so that ground hidden behind an occluder is left out as the scorer leaves it out."""
        trav = np.asarray(traversability, dtype=np.float32)
        if trav.shape != (camera.height, camera.width):
            raise DataError(f"memory: map {trav.shape} does not match the camera")
        if free_space is not None and np.shape(free_space) != (camera.width,):
            raise DataError(f"memory: free-space rows {np.shape(free_space)} do not match the width {camera.width}")
        if camera.t is None:
            raise DataError("memory: the camera needs a metric pose (K, R, t)")
        if stamp < self.time:
            raise DataError(f"memory: frames must come in time order ({stamp} after {self.time})")
        here = np.asarray(camera.t[:2], dtype=np.float64)
        if self.origin is None or np.abs(here - (self.origin + self.cfg.radius)).max() > self.cfg.radius / 4:
            self._recentre(here)
        assert self.origin is not None
        if np.isfinite(self.time):
            decay = 0.5 ** ((stamp - self.time) / self.cfg.half_life)
            self.value *= decay
            self.weight *= decay
        self.time = stamp
        g = camera.relative_to(self.origin)
        pix, depth, visible = project_ground(self._cells, g, camera.width, camera.height)
        if free_space is not None:
            visible &= ~_occluded(pix, depth, g, np.asarray(free_space, dtype=np.float64), margin)
        if not visible.any():
            return
        u = np.floor(pix[visible, 0] + 0.5).astype(np.int64)
        v = np.floor(pix[visible, 1] + 0.5).astype(np.int64)
        d = np.linalg.norm(self._cells[visible] - (here - self.origin), axis=-1)
        w = 1.0 / (1.0 + (d / self.cfg.falloff) ** 2)
        self.value[visible] += w * trav[v, u]
        self.weight[visible] += w

    def lookup(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Remembered P(traversable) at world points (..., 2) metres, and whether known."""
        p = np.asarray(points, dtype=np.float64)
        out, known = np.full(p.shape[:-1], np.nan), np.zeros(p.shape[:-1], bool)
        if self.origin is None:
            return out, known
        j = np.floor((p[..., 0] - self.origin[0]) / self.cfg.resolution).astype(np.int64)
        i = np.floor((p[..., 1] - self.origin[1]) / self.cfg.resolution).astype(np.int64)
        inside = (i >= 0) & (i < self.n) & (j >= 0) & (j < self.n)
        w = np.zeros(p.shape[:-1])
        w[inside] = self.weight[i[inside], j[inside]]
        known = w > max(self.cfg.min_weight, 1e-12)
        out[known] = np.clip(self.value[i[known], j[known]] / w[known], 0.0, 1.0)  # rounding
        return out, known


def _occluded(pix: np.ndarray, depth: np.ndarray, g: np.ndarray, rows: np.ndarray, margin: float) -> np.ndarray:
    """Ground points (pixels (..., 2), depths (...,)) that lie above their column's first
    non-ground pixel and more than ``margin`` metres deeper than that pixel's bottom edge on
    the ground (``traversability._score_point``'s test); ``g`` the points' metric homography."""
    width = len(rows)
    ok = np.isfinite(pix).all(-1)
    u = np.clip(np.floor(np.where(ok, pix[..., 0], 0.0) + 0.5), 0, width - 1).astype(np.int64)
    v = np.floor(np.where(ok, pix[..., 1], 0.0) + 0.5)
    foot = np.c_[np.arange(width), rows + 0.5, np.ones(width)] @ np.linalg.inv(g).T  # (W, 3) on the ground
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = foot[:, :2] / foot[:, 2:]
    foot_depth = xy @ g[2, :2] + g[2, 2]
    r = rows[u]
    return ok & (r >= 0) & (v < r) & (foot_depth[u] > 0) & (depth > foot_depth[u] + margin)
