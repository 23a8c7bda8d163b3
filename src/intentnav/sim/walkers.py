"""People walking the embedded city's sidewalks and crossings.

Units: metres, seconds; the world frame of ``intentnav.sim.world``.

Each walker follows the navigation graph as the rider does: along an edge at its own walking
speed, at a corner a random way on (straight back only at a dead end). It walks the sidewalk's
centre line, bends around the obstacles standing on it as the rider does (``detour_offset``), and
steps to its right when the chair is in its way ahead. Walkers are drawn, not simulated as
bodies: they pass through one another. The chair never drives into one (``Rider`` asks
``Walkers.blocks``), so behind a slower walker it slows and follows, and its true future runs
behind a person for seconds at a time: the paper's failure case (§ V), which standing obstacles
alone produce in 0.3 % of windows (DEVELOPERS.md, "Why the bags hold so few paths behind an
occluder").

Same seed, same walkers: every draw comes from the ``numpy.random.Generator`` given.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from intentnav.checks import in_ranges
from intentnav.sim.world import ID, World

PAD = 0.35  # the chair's half-width, as the world's occupancy inflates solids
SIDESTEP = 0.8  # m/s sideways when making way


@dataclass(frozen=True)
class WalkerConfig:
    """People on the sidewalks (``walkers`` = 0: none, the city of earlier versions)."""

    walkers: float = 2.0  # walkers per 100 m of sidewalk centre line
    walker_speed: tuple[float, float] = (0.9, 1.4)  # walking speed range (m/s), drawn per walker
    walker_aside: float = 1.1  # metres a walker steps to its right when the chair is ahead
    walker_notice: float = 4.0  # metres ahead within which a walker makes way for the chair

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "walkers": (0.0, 20.0),
        "walker_aside": (0.0, 2.0),
        "walker_notice": (0.0, 20.0),
    }

    def __post_init__(self) -> None:
        in_ranges(self)


def detour_offset(
    along: np.ndarray, inward: np.ndarray, s: np.ndarray, detour: float, detour_length: float, full: float
) -> np.ndarray:
    """Sideways offset (..., 2) at arc length ``s`` (...) of a path bending around the obstacles
    on its edge: ``along`` (..., M) their arc lengths (inf where none), ``inward`` (..., M, 2) the
    unit vector of the side they are passed on. The path is fully aside within ``full`` metres of
    an obstacle and bends back over ``detour_length - full``; the nearest obstacle wins."""
    span = max(detour_length - full, 1e-6)
    with np.errstate(invalid="ignore"):
        ramp = np.nan_to_num(np.clip((detour_length - np.abs(s[..., None] - along)) / span, 0, 1))
    j = np.argmax(ramp, axis=-1)
    r = np.take_along_axis(ramp, j[..., None], -1)
    v = np.take_along_axis(inward, j[..., None, None], -2)[..., 0, :]
    return detour * r * v


def edge_obstacles(world: World, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The obstacles on the segment a -> b (2,): their arc lengths from a (M,) and inward unit
    vectors (M, 2)."""
    obs = world.obstacles
    ab = b - a
    length = float(np.linalg.norm(ab))
    t = ab / max(length, 1e-9)
    rel = obs[:, :2] - a
    along = rel @ t
    across = np.abs(rel @ np.array([-t[1], t[0]]))
    on = (across < 0.5) & (along > -1.0) & (along < length + 1.0)
    return along[on], obs[on, 2:]


class Walkers:
    """The walkers of one drive; ``step`` advances them by ``dt`` seconds."""

    def __init__(self, world: World, cfg: WalkerConfig, rng: np.random.Generator, detour: tuple[float, float, float]):
        self.world, self.cfg, self.rng = world, cfg, rng
        self.detour = detour  # the rider's (detour, detour_length, full): walkers pass obstacles the same way
        self.adj: dict[int, list[int]] = {}
        for a, b in world.edges:
            self.adj.setdefault(int(a), []).append(int(b))
            self.adj.setdefault(int(b), []).append(int(a))
        side = world.edges[world.edge_kind == 0]
        lengths = np.linalg.norm(world.nodes[side[:, 1]] - world.nodes[side[:, 0]], axis=1)
        n = int(round(cfg.walkers * lengths.sum() / 100.0))
        self.m = max([len(edge_obstacles(world, world.nodes[a], world.nodes[b])[0]) for a, b in world.edges] + [1])
        self.prev = np.zeros(n, np.int64)
        self.target = np.zeros(n, np.int64)
        self.s = np.zeros(n)
        self.along = np.full((n, self.m), np.inf)
        self.inward = np.zeros((n, self.m, 2))
        edge = rng.choice(len(side), size=n, p=lengths / lengths.sum()) if n else np.zeros(0, np.int64)
        forward = rng.random(n) < 0.5
        for i in range(n):
            a, b = side[edge[i]] if forward[i] else side[edge[i]][::-1]
            self._enter(i, int(a), int(b))
        self.s = rng.random(n) * lengths[edge] if n else self.s
        self.speed = rng.uniform(*cfg.walker_speed, size=n)
        self.lateral = np.zeros(n)
        self.radius = rng.uniform(0.22, 0.3, size=n)
        self.height = rng.uniform(1.5, 1.9, size=n)
        # The standing people's purple: a segmenter trained on the city reads them as people
        # (with clothes of every colour, sd 35, the shipped one read most as building).
        self.color = np.clip(rng.normal([80, 60, 120], 8, size=(n, 3)), 0, 255).astype(np.uint8)
        self.xy = np.zeros((n, 2))
        self._place()

    def __len__(self) -> int:
        return len(self.s)

    def _enter(self, i: int, a: int, b: int) -> None:
        self.prev[i], self.target[i] = a, b
        along, inward = edge_obstacles(self.world, self.world.nodes[a], self.world.nodes[b])
        self.along[i] = np.inf
        self.along[i, : len(along)] = along
        self.inward[i, : len(along)] = inward

    def _frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, b = self.world.nodes[self.prev], self.world.nodes[self.target]
        length = np.linalg.norm(b - a, axis=1)
        return a, (b - a) / np.maximum(length, 1e-9)[:, None], length

    def _place(self) -> None:
        a, t, _ = self._frame()
        right = np.c_[t[:, 1], -t[:, 0]]
        self.xy = a + t * self.s[:, None] + detour_offset(self.along, self.inward, self.s, *self.detour)
        self.xy += right * self.lateral[:, None]

    def step(self, dt: float, chair: np.ndarray) -> None:
        """Advance every walker by ``dt``; ``chair`` (2,) is the chair's position."""
        if not len(self):
            return
        self.s += self.speed * dt
        _, _, length = self._frame()
        for i in np.flatnonzero(self.s >= length).tolist():
            here, came = int(self.target[i]), int(self.prev[i])
            ways = [n for n in self.adj[here] if n != came] or [came]
            self.s[i] -= length[i]
            self._enter(i, here, ways[int(self.rng.integers(len(ways)))])
        # Make way for the chair ahead: step right, and back once it has passed.
        _, t, _ = self._frame()
        rel = chair - self.xy
        ahead = (rel * t).sum(1)
        across = np.abs(rel[:, 0] * t[:, 1] - rel[:, 1] * t[:, 0])
        make_way = (ahead > 0) & (ahead < self.cfg.walker_notice) & (across < 1.5)
        goal = np.where(make_way, self.cfg.walker_aside, 0.0)
        self.lateral += np.clip(goal - self.lateral, -SIDESTEP * dt, SIDESTEP * dt)
        self._place()

    def blocks(self, frm: np.ndarray, to: np.ndarray) -> np.ndarray:
        """Whether moving the chair from ``frm`` (2,) to each of ``to`` (..., 2) would bring it
        within PAD of a walker, closer than it was (a chair a walker brushed may back out)."""
        if not len(self):
            return np.zeros(np.shape(to)[:-1], bool)
        reach = self.radius + PAD
        d_to = np.linalg.norm(np.asarray(to)[..., None, :] - self.xy, axis=-1)
        d_from = np.linalg.norm(frm - self.xy, axis=-1)
        return ((d_to < reach) & (d_to < d_from)).any(-1)

    def drawn_into(self, world: World) -> World:
        """``world`` with the walkers where they are now, as person-labelled cylinders for the
        renderer (the occupancy stays the static city's: walkers are not ground)."""
        if not len(self):
            return world
        cyl = np.c_[self.xy, self.radius, np.zeros(len(self)), self.height]
        return replace(
            world,
            cylinders=np.vstack([world.cylinders, cyl]),
            cyl_label=np.concatenate([world.cyl_label, np.full(len(self), ID["person"], np.uint8)]),
            cyl_color=np.vstack([world.cyl_color, self.color]),
        )
