"""A traversability prior learned from where trajectories went (not the paper's).

A world-frame grid of kernel-smoothed visits: every track position adds a Gaussian of
``bandwidth`` metres (peak 1) to the cells around it, and a cell's value is

    P(traversable) = floor + (1 - floor) * (1 - exp(-visits / saturation)),

so ground that many tracks crossed is near 1, ground one track crossed is near
floor + (1 - floor)(1 - e^-1/saturation), and ground no track came near stays at ``floor``
(not 0: people go where nobody went before, only less often). Positions are added one by one
(``add``), so the prior can also be built causally, from the tracks that ended before a moment.

Frames and units: world frame (the tracks' own), metres; the grid's origin a float64 corner,
points outside the grid read ``floor``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from intentnav.checks import in_ranges
from intentnav.errors import DataError, one_line


@dataclass(frozen=True)
class PriorConfig:
    resolution: float = 0.25  # grid cell size, metres
    bandwidth: float = 0.5  # Gaussian kernel's standard deviation, metres
    saturation: float = 1.0  # visits at which a cell is 1 - 1/e of the way from floor to 1
    floor: float = 0.2  # value of ground no track came near
    margin: float = 5.0  # metres of grid beyond the extent given

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "resolution": (0.01, 10.0),
        "bandwidth": (0.01, 100.0),
        "saturation": (1e-6, 1e6),
        "floor": (0.0, 1.0),
        "margin": (0.0, 1000.0),
    }

    def __post_init__(self) -> None:
        in_ranges(self)


class TrackPrior:
    """See the module docstring. ``extent`` = (xmin, ymin, xmax, ymax) metres the grid covers
    (plus ``cfg.margin``)."""

    def __init__(self, extent: tuple[float, float, float, float], cfg: PriorConfig = PriorConfig()) -> None:
        x0, y0, x1, y1 = (float(v) for v in extent)
        if not (np.isfinite([x0, y0, x1, y1]).all() and x1 >= x0 and y1 >= y0):
            raise DataError(f"prior: bad extent {extent}")
        res = cfg.resolution
        shape = (
            int(np.ceil((y1 - y0 + 2 * cfg.margin) / res)) + 1,
            int(np.ceil((x1 - x0 + 2 * cfg.margin) / res)) + 1,
        )
        if shape[0] * shape[1] > 64_000_000:
            raise DataError(f"prior: a {shape} grid is too large (coarser resolution or a smaller extent)")
        self.cfg = cfg
        self.origin = np.array([x0 - cfg.margin, y0 - cfg.margin])  # world position of cell (0, 0)'s corner
        self.visits = np.zeros(shape)
        self._values: np.ndarray | None = None  # values() until the next add()

    @classmethod
    def _of(cls, cfg: PriorConfig, origin: np.ndarray, visits: np.ndarray) -> TrackPrior:
        prior = cls.__new__(cls)
        prior.cfg, prior.origin, prior.visits, prior._values = cfg, origin, visits, None
        return prior

    @property
    def shape(self) -> tuple[int, int]:
        """(Gy, Gx) cells."""
        return (int(self.visits.shape[0]), int(self.visits.shape[1]))

    @classmethod
    def from_tracks(cls, tracks: list[np.ndarray], cfg: PriorConfig = PriorConfig()) -> TrackPrior:
        """A prior from world-frame tracks, each (T, 2) metres."""
        pts = np.concatenate([np.asarray(t, dtype=np.float64).reshape(-1, 2) for t in tracks]) if tracks else None
        if pts is None or not len(pts):
            raise DataError("prior: no track positions to learn from")
        lo, hi = pts.min(0), pts.max(0)
        prior = cls((lo[0], lo[1], hi[0], hi[1]), cfg)
        prior.add(pts)
        return prior

    def save(self, path: str | Path) -> Path:
        """Write the prior (grid, visits, config) to an .npz file, atomically."""
        from intentnav.io import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, visits=self.visits, origin=self.origin, config=json.dumps(asdict(self.cfg)))
        return path

    @classmethod
    def load(cls, path: str | Path) -> TrackPrior:
        """A prior written by ``save``; DataError for a missing or foreign file."""
        from intentnav.io.arrays import load_npz

        try:
            z = load_npz(Path(path), compressed=True, limit=1 << 30)  # no pickles, no zip bombs
            visits, origin, config = z["visits"], z["origin"], str(z["config"])
            cfg = PriorConfig(**json.loads(config))
        except DataError as exc:
            raise DataError(f"{path}: not an intentnav prior ({one_line(str(exc), 120)})") from exc
        except (OSError, KeyError, ValueError, TypeError, RecursionError) as exc:
            raise DataError(f"{path}: not an intentnav prior ({exc.__class__.__name__})") from exc
        if visits.ndim != 2 or origin.shape != (2,) or not np.isfinite(visits).all() or not np.isfinite(origin).all():
            raise DataError(f"{path}: not an intentnav prior (bad grid)")
        return cls._of(cfg, origin, visits)

    def copy(self) -> TrackPrior:
        """An independent prior with the same grid and visits."""
        return self._of(self.cfg, self.origin.copy(), self.visits.copy())

    def add(self, points: np.ndarray) -> None:
        """Add visits at world points (P, 2) metres (points off the grid are ignored)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        p = p[np.isfinite(p).all(1)]
        if not len(p):
            return
        self._values = None
        res = self.cfg.resolution
        r = int(np.ceil(3 * self.cfg.bandwidth / res))  # kernel half-width, cells
        # each point's kernel, centred on its own position (not its cell's), sampled at cell centres
        cj = np.floor((p[:, 0] - self.origin[0]) / res).astype(np.int64)
        ci = np.floor((p[:, 1] - self.origin[1]) / res).astype(np.int64)
        off = np.arange(-r, r + 1)
        fx = (p[:, 0] - self.origin[0]) / res - cj - 0.5  # position within the cell, in cells
        fy = (p[:, 1] - self.origin[1]) / res - ci - 0.5
        bw = self.cfg.bandwidth / res
        kx = np.exp(-0.5 * ((off[None] - fx[:, None]) / bw) ** 2)  # (P, 2r + 1)
        ky = np.exp(-0.5 * ((off[None] - fy[:, None]) / bw) ** 2)
        rows, cols = np.broadcast_arrays(ci[:, None, None] + off[None, :, None], cj[:, None, None] + off[None, None, :])
        w = ky[:, :, None] * kx[:, None, :]
        inside = (rows >= 0) & (rows < self.shape[0]) & (cols >= 0) & (cols < self.shape[1])
        np.add.at(self.visits, (rows[inside], cols[inside]), w[inside])

    def values(self) -> np.ndarray:
        """(Gy, Gx) P(traversable) of every cell, read-only (computed once per ``add``: the
        traversability kernels read it on every call)."""
        if self._values is None:
            self._values = self._value(self.visits)
            self._values.flags.writeable = False
        return self._values

    def _value(self, visits: np.ndarray) -> np.ndarray:
        f = self.cfg.floor
        return f + (1.0 - f) * (1.0 - np.exp(-visits / self.cfg.saturation))

    def lookup(self, points: np.ndarray) -> np.ndarray:
        """P(traversable) at world points (..., 2) metres (``floor`` off the grid)."""
        p = np.asarray(points, dtype=np.float64)
        j = np.floor((p[..., 0] - self.origin[0]) / self.cfg.resolution)
        i = np.floor((p[..., 1] - self.origin[1]) / self.cfg.resolution)
        inside = np.isfinite(i) & np.isfinite(j) & (i >= 0) & (i < self.shape[0]) & (j >= 0) & (j < self.shape[1])
        visits = np.zeros(p.shape[:-1])
        visits[inside] = self.visits[i[inside].astype(np.int64), j[inside].astype(np.int64)]
        return self._value(visits)
