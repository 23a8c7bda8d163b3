"""A procedural, seeded city for the embedded simulator.

World frame: metres, x east, y north, z up; the ground is z = 0. The city is a grid of
``blocks_x`` x ``blocks_y`` blocks separated by roads; every block is ringed by a sidewalk with
a curb; its interior holds buildings (with walls or fences in the gaps) or a park (grass,
trees, benches, a footpath). Intersections have zebra crossings, roads a dashed centre line
and parked cars along the curbs; sidewalks carry poles, traffic signs and lights, trees,
benches and a few standing pedestrians in the furniture strip next to the curb, and, every
``obstacle_spacing`` metres on average, something standing on the sidewalk's centre line itself
(a person, a bollard, a sign, a newsstand-sized box) that a rider passes around and, on the
approach, sees its path disappear behind: the paper's failure case (§ V).

Every surface carries a Cityscapes train id (intentnav.labels.CITYSCAPES).
Benches and other street furniture that Cityscapes has no class for are labelled **fence**
(11 = ignore would make the ground-truth and the trained segmenter disagree about whether a
bench blocks the way; a low barrier is what a bench is to a wheelchair). Lane markings and
zebra stripes are **road**, curbs **sidewalk**, grass **terrain**, tree trunks and canopies
**vegetation**, as in Cityscapes.

Same seed, same world: every random draw comes from one ``numpy.random.Generator``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from intentnav.labels import CITYSCAPES

ID = {name: i for i, name in enumerate(CITYSCAPES)}
SOLID = (
    ID["building"],
    ID["wall"],
    ID["fence"],
    ID["pole"],
    ID["traffic light"],
    ID["traffic sign"],
    ID["vegetation"],
    ID["person"],
    ID["car"],
)


@dataclass(frozen=True)
class WorldConfig:
    """City layout; lengths in metres."""

    blocks_x: int = 4
    blocks_y: int = 4
    block_size: float = 72.0  # city blocks are 70-100 m; why not 44 m: DEVELOPERS.md
    road_width: float = 8.0
    sidewalk_width: float = 4.0
    park_fraction: float = 0.25
    resolution: float = 0.1  # ground raster cell size
    margin: float = 30.0  # grass beyond the outer roads
    obstacle_spacing: float = 40.0  # mean metres of sidewalk centre line between obstacles on it (0: none)
    seed: int = 0


@dataclass
class World:
    """The city: a ground raster and box/cylinder primitives.

    ground_label: (Gy, Gx) uint8 train ids; ground_color: (Gy, Gx, 3) uint8 base colours; cell
        (i, j) covers x in origin[0] + [j, j + 1) * resolution, y likewise with i.
    boxes: (B, 6) float64 axis-aligned xmin, ymin, zmin, xmax, ymax, zmax; box_label (B,)
        uint8; box_color (B, 3) uint8.
    cylinders: (C, 5) float64 vertical cx, cy, radius, zmin, zmax; cyl_label, cyl_color.
    nodes: (V, 2) navigation nodes (sidewalk corners), edges: (E, 2) int node pairs, with
        edge_kind (E,) 0 = along a sidewalk, 1 = a zebra crossing.
    obstacles: (O, 4) obstacles standing on a sidewalk's centre line: x, y and the unit
        vector (towards the block's inside) of the side a rider passes them on.
    """

    cfg: WorldConfig
    origin: np.ndarray
    resolution: float
    ground_label: np.ndarray
    ground_color: np.ndarray
    boxes: np.ndarray
    box_label: np.ndarray
    box_color: np.ndarray
    cylinders: np.ndarray
    cyl_label: np.ndarray
    cyl_color: np.ndarray
    nodes: np.ndarray
    edges: np.ndarray
    edge_kind: np.ndarray
    occupancy: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0), bool))
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """xmin, ymin, xmax, ymax of the ground raster."""
        gy, gx = self.ground_label.shape
        x0, y0 = self.origin
        return x0, y0, x0 + gx * self.resolution, y0 + gy * self.resolution

    def cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raster (row, col) of world points (..., 2); may fall outside the raster."""
        j = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        i = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return i, j

    def ground_at(self, xy: np.ndarray) -> np.ndarray:
        """Ground train id under world points (..., 2) (terrain outside the raster)."""
        i, j = self.cell(np.asarray(xy, dtype=np.float64))
        gy, gx = self.ground_label.shape
        inside = (i >= 0) & (i < gy) & (j >= 0) & (j < gx)
        out = np.full(i.shape, ID["terrain"], dtype=np.uint8)
        out[inside] = self.ground_label[i[inside], j[inside]]
        return out

    def blocked(self, xy: np.ndarray) -> np.ndarray:
        """Whether world points (..., 2) are inside a solid object or off the paved area."""
        i, j = self.cell(np.asarray(xy, dtype=np.float64))
        gy, gx = self.occupancy.shape
        inside = (i >= 0) & (i < gy) & (j >= 0) & (j < gx)
        out = np.ones(i.shape, dtype=bool)
        out[inside] = self.occupancy[i[inside], j[inside]]
        return out


def _jitter(rng: np.random.Generator, color: tuple[int, int, int], amount: int = 12) -> list[int]:
    return [int(np.clip(c + rng.integers(-amount, amount + 1), 0, 255)) for c in color]


class _Builder:
    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.boxes: list[list[float]] = []
        self.box_label: list[int] = []
        self.box_color: list[list[int]] = []
        self.cyls: list[list[float]] = []
        self.cyl_label: list[int] = []
        self.cyl_color: list[list[int]] = []
        period = cfg.block_size + cfg.road_width
        self.period = period
        span_x = cfg.blocks_x * period + cfg.road_width
        span_y = cfg.blocks_y * period + cfg.road_width
        self.origin = np.array([-cfg.margin, -cfg.margin])
        r = cfg.resolution
        self.gx = int(round((span_x + 2 * cfg.margin) / r))
        self.gy = int(round((span_y + 2 * cfg.margin) / r))
        self.label = np.full((self.gy, self.gx), ID["terrain"], dtype=np.uint8)
        self.color = np.zeros((self.gy, self.gx, 3), dtype=np.uint8)
        self.color[:] = (96, 128, 62)
        self.xs = self.origin[0] + (np.arange(self.gx) + 0.5) * r  # cell centres
        self.ys = self.origin[1] + (np.arange(self.gy) + 0.5) * r

    # -- primitives ----------------------------------------------------------------------
    def box(
        self,
        x0: float,
        y0: float,
        x1: float,
        y1: float,
        z0: float,
        z1: float,
        label: str,
        color: tuple[int, int, int],
    ) -> None:
        self.boxes.append([min(x0, x1), min(y0, y1), z0, max(x0, x1), max(y0, y1), z1])
        self.box_label.append(ID[label])
        self.box_color.append(_jitter(self.rng, color))

    def cyl(
        self,
        cx: float,
        cy: float,
        r: float,
        z0: float,
        z1: float,
        label: str,
        color: tuple[int, int, int],
    ) -> None:
        self.cyls.append([cx, cy, r, z0, z1])
        self.cyl_label.append(ID[label])
        self.cyl_color.append(_jitter(self.rng, color))

    def rect(self, x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        """Raster slices of the cells whose centres lie in [x0, x1) x [y0, y1)."""
        sx = slice(*np.searchsorted(self.xs, [x0, x1]))
        sy = slice(*np.searchsorted(self.ys, [y0, y1]))
        return sy, sx

    def grid(self, sl: tuple[slice, slice]) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates X, Y of a raster window."""
        return np.meshgrid(self.xs[sl[1]], self.ys[sl[0]])

    def paint(
        self,
        x0: float,
        y0: float,
        x1: float,
        y1: float,
        label: str,
        color: tuple[int, int, int],
        pattern: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> None:
        """Paint a rectangle, or only where ``pattern(X, Y)`` is true inside it."""
        sl = self.rect(x0, y0, x1, y1)
        if pattern is None:
            self.label[sl] = ID[label]
            self.color[sl] = color
            return
        mask = pattern(*self.grid(sl))
        self.label[sl][mask] = ID[label]
        self.color[sl][mask] = color

    # -- layout --------------------------------------------------------------------------
    def block_bounds(self, bx: int, by: int) -> tuple[float, float, float, float]:
        rw, p = self.cfg.road_width, self.period
        return (
            bx * p + rw,
            by * p + rw,
            bx * p + rw + self.cfg.block_size,
            by * p + rw + self.cfg.block_size,
        )

    def roads(self) -> None:
        cfg, p, rw = self.cfg, self.period, self.cfg.road_width
        span_x, span_y = cfg.blocks_x * p + rw, cfg.blocks_y * p + rw
        self.paint(0, 0, span_x, span_y, "road", (70, 70, 74))
        white = (230, 230, 220)
        for k in range(cfg.blocks_x + 1):  # dashed centre lines
            cx = k * p + rw / 2
            self.paint(cx - 0.08, 0, cx + 0.08, span_y, "road", white, lambda X, Y: (Y % 6.0) < 3.0)
        for k in range(cfg.blocks_y + 1):
            cy = k * p + rw / 2
            self.paint(0, cy - 0.08, span_x, cy + 0.08, "road", white, lambda X, Y: (X % 6.0) < 3.0)

    def zebra(self, x0: float, y0: float, x1: float, y1: float, along_x: bool) -> None:
        stripes = (lambda X, Y: (X % 1.0) < 0.5) if along_x else (lambda X, Y: (Y % 1.0) < 0.5)
        self.paint(x0, y0, x1, y1, "road", (235, 235, 235), stripes)

    def block(self, bx: int, by: int) -> None:
        cfg = self.cfg
        x0, y0, x1, y1 = self.block_bounds(bx, by)
        sw = cfg.sidewalk_width
        self.paint(x0, y0, x1, y1, "sidewalk", (150, 146, 140))
        self.paint(
            x0,
            y0,
            x1,
            y1,
            "sidewalk",
            (132, 128, 124),  # paving joints every 1.5 m
            lambda X, Y: ((X % 1.5) < 0.06) | ((Y % 1.5) < 0.06),
        )
        curb = (118, 116, 112)  # a darker 0.3 m band along the road
        self.paint(x0, y0, x1, y0 + 0.3, "sidewalk", curb)
        self.paint(x0, y1 - 0.3, x1, y1, "sidewalk", curb)
        self.paint(x0, y0, x0 + 0.3, y1, "sidewalk", curb)
        self.paint(x1 - 0.3, y0, x1, y1, "sidewalk", curb)
        ix0, iy0, ix1, iy1 = x0 + sw, y0 + sw, x1 - sw, y1 - sw
        if self.rng.random() < cfg.park_fraction:
            self.park(ix0, iy0, ix1, iy1)
        else:
            self.buildings(ix0, iy0, ix1, iy1)
        self.furniture(x0, y0, x1, y1)

    def buildings(self, x0: float, y0: float, x1: float, y1: float) -> None:
        self.paint(x0, y0, x1, y1, "terrain", (90, 120, 60))
        palette = [(150, 80, 60), (190, 170, 140), (120, 120, 130), (170, 150, 110), (90, 90, 100)]
        # 2 x 2 lots; a lot is a building, or (rarely) a walled yard
        mx = x0 + (x1 - x0) * self.rng.uniform(0.4, 0.6)
        my = y0 + (y1 - y0) * self.rng.uniform(0.4, 0.6)
        for lx0, lx1 in ((x0, mx), (mx, x1)):
            for ly0, ly1 in ((y0, my), (my, y1)):
                col = palette[self.rng.integers(len(palette))]
                if self.rng.random() < 0.15:
                    kind = "wall" if self.rng.random() < 0.5 else "fence"
                    h = self.rng.uniform(1.2, 2.5)
                    c = (140, 130, 120) if kind == "wall" else (110, 100, 90)
                    t = 0.25
                    self.box(lx0, ly0, lx1, ly0 + t, 0, h, kind, c)
                    self.box(lx0, ly1 - t, lx1, ly1, 0, h, kind, c)
                    self.box(lx0, ly0, lx0 + t, ly1, 0, h, kind, c)
                    self.box(lx1 - t, ly0, lx1, ly1, 0, h, kind, c)
                    self.tree(self.rng.uniform(lx0 + 2, lx1 - 2), self.rng.uniform(ly0 + 2, ly1 - 2))
                else:
                    self.box(lx0, ly0, lx1, ly1, 0, self.rng.uniform(6, 24), "building", col)

    def park(self, x0: float, y0: float, x1: float, y1: float) -> None:
        self.paint(x0, y0, x1, y1, "terrain", (96, 140, 58))
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        self.paint(cx - 1.5, y0, cx + 1.5, y1, "sidewalk", (160, 150, 130))
        self.paint(x0, cy - 1.5, x1, cy + 1.5, "sidewalk", (160, 150, 130))
        for _ in range(int(self.rng.integers(6, 12))):
            x, y = self.rng.uniform(x0 + 2, x1 - 2), self.rng.uniform(y0 + 2, y1 - 2)
            if abs(x - cx) > 3 and abs(y - cy) > 3:
                self.tree(x, y)
        for side in (-1, 1):  # benches beside the footpath
            bx = cx + side * 2.1
            by = self.rng.uniform(y0 + 4, y1 - 6)
            self.bench(bx - 0.25, by, bx + 0.25, by + 1.6)

    def tree(self, x: float, y: float) -> None:
        self.cyl(x, y, 0.18, 0, 2.6, "vegetation", (90, 70, 50))
        self.cyl(
            x,
            y,
            self.rng.uniform(1.2, 2.0),
            2.4,
            self.rng.uniform(4.5, 7.0),
            "vegetation",
            (60, 110, 40),
        )

    def bench(self, x0: float, y0: float, x1: float, y1: float) -> None:
        self.box(x0, y0, x1, y1, 0, 0.5, "fence", (120, 80, 50))

    def furniture(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Poles, signs, lights, trees, benches and people in the 1 m strip by the curb."""
        rng = self.rng
        inset = 0.8
        sides = [  # (start, end, fixed coordinate, along x?)
            ((x0, x1), y0 + inset, True),
            ((x0, x1), y1 - inset, True),
            ((y0, y1), x0 + inset, False),
            ((y0, y1), x1 - inset, False),
        ]
        for (a, b), c, along_x in sides:
            s = a + rng.uniform(5, 9)
            while s < b - 5:
                kind = rng.choice(
                    ["pole", "tree", "bench", "sign", "person", "none"],
                    p=[0.2, 0.3, 0.15, 0.1, 0.05, 0.2],
                )
                x, y = (s, c) if along_x else (c, s)
                if kind == "pole":
                    self.cyl(x, y, 0.1, 0, 4.5, "pole", (150, 150, 150))
                elif kind == "tree":
                    self.tree(x, y)
                elif kind == "bench":
                    if along_x:
                        self.bench(x - 0.8, y - 0.25, x + 0.8, y + 0.25)
                    else:
                        self.bench(x - 0.25, y - 0.8, x + 0.25, y + 0.8)
                elif kind == "sign":
                    self.cyl(x, y, 0.05, 0, 2.2, "pole", (150, 150, 150))
                    self.box(x - 0.3, y - 0.3, x + 0.3, y + 0.3, 2.2, 2.8, "traffic sign", (200, 40, 40))
                elif kind == "person":
                    self.cyl(x, y, 0.25, 0, 1.7, "person", (80, 60, 120))
                s += rng.uniform(5, 10)
        # traffic lights at two opposite corners
        for x, y in ((x0 + inset, y0 + inset), (x1 - inset, y1 - inset)):
            self.cyl(x, y, 0.08, 0, 3.2, "pole", (60, 60, 60))
            self.box(x - 0.2, y - 0.2, x + 0.2, y + 0.2, 3.2, 4.0, "traffic light", (30, 30, 30))

    def parked_cars(self) -> None:
        cfg = self.cfg
        colors = [(30, 40, 120), (150, 20, 20), (200, 200, 200), (20, 20, 20), (60, 90, 60)]
        for bx in range(cfg.blocks_x):
            for by in range(cfg.blocks_y):
                x0, y0, x1, y1 = self.block_bounds(bx, by)
                for side in range(4):
                    if self.rng.random() < 0.5:
                        continue
                    n = int(self.rng.integers(1, 3))
                    for _ in range(n):
                        s = self.rng.uniform(8, cfg.block_size - 12)
                        col = colors[self.rng.integers(len(colors))]
                        if side == 0:
                            self.box(x0 + s, y0 - 2.1, x0 + s + 4.2, y0 - 0.3, 0, 1.5, "car", col)
                        elif side == 1:
                            self.box(x0 + s, y1 + 0.3, x0 + s + 4.2, y1 + 2.1, 0, 1.5, "car", col)
                        elif side == 2:
                            self.box(x0 - 2.1, y0 + s, x0 - 0.3, y0 + s + 4.2, 0, 1.5, "car", col)
                        else:
                            self.box(x1 + 0.3, y0 + s, x1 + 2.1, y0 + s + 4.2, 0, 1.5, "car", col)

    def obstacles(self) -> np.ndarray:
        """Obstacles on the sidewalks' centre lines (their own random stream, so the rest of
        the city is the same with or without them), clear of the corners where riders turn."""
        cfg = self.cfg
        if cfg.obstacle_spacing <= 0:
            return np.zeros((0, 4))
        rng = np.random.default_rng([cfg.seed, 1])
        off = cfg.sidewalk_width / 2 + 0.4  # the centre line the rider follows (graph nodes)
        out = []
        for bx in range(cfg.blocks_x):
            for by in range(cfg.blocks_y):
                x0, y0, x1, y1 = self.block_bounds(bx, by)
                sides = (  # (start, end, fixed coordinate, along x?, inward unit vector)
                    ((x0 + off, x1 - off), y0 + off, True, (0.0, 1.0)),
                    ((x0 + off, x1 - off), y1 - off, True, (0.0, -1.0)),
                    ((y0 + off, y1 - off), x0 + off, False, (1.0, 0.0)),
                    ((y0 + off, y1 - off), x1 - off, False, (-1.0, 0.0)),
                )
                for (a, b), c, along_x, inward in sides:
                    s = a + 8.0 + rng.uniform(0.0, cfg.obstacle_spacing)
                    while s < b - 8.0:
                        x, y = (s, c) if along_x else (c, s)
                        kind = rng.choice(["person", "bollard", "sign", "box"], p=[0.5, 0.2, 0.15, 0.15])
                        if kind == "person":
                            self.cyl(
                                x,
                                y,
                                float(rng.uniform(0.22, 0.3)),
                                0,
                                float(rng.uniform(1.5, 1.9)),
                                "person",
                                (70, 50, 110),
                            )
                        elif kind == "bollard":
                            self.cyl(x, y, 0.15, 0, 1.0, "pole", (160, 160, 160))
                        elif kind == "sign":
                            self.cyl(x, y, 0.06, 0, 2.0, "pole", (150, 150, 150))
                            self.box(x - 0.35, y - 0.35, x + 0.35, y + 0.35, 1.2, 2.0, "traffic sign", (220, 200, 40))
                        else:
                            self.box(x - 0.3, y - 0.3, x + 0.3, y + 0.3, 0, 1.6, "fence", (40, 90, 60))
                        out.append((x, y, *inward))
                        s += max(6.0, cfg.obstacle_spacing * rng.uniform(0.5, 1.5))
        return np.asarray(out, dtype=np.float64).reshape(-1, 4)

    def graph(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Corner nodes at the sidewalk centre; sidewalk edges and zebra-crossing edges."""
        cfg = self.cfg
        off = cfg.sidewalk_width / 2 + 0.4  # the free centre of the sidewalk
        nodes: list[tuple[float, float]] = []
        index: dict[tuple[int, int, int], int] = {}
        for bx in range(cfg.blocks_x):
            for by in range(cfg.blocks_y):
                x0, y0, x1, y1 = self.block_bounds(bx, by)
                corners = (
                    (x0 + off, y0 + off),
                    (x1 - off, y0 + off),
                    (x1 - off, y1 - off),
                    (x0 + off, y1 - off),
                )
                for c, (x, y) in enumerate(corners):
                    index[bx, by, c] = len(nodes)
                    nodes.append((x, y))
        edges, kind = [], []
        for bx in range(cfg.blocks_x):
            for by in range(cfg.blocks_y):
                for c in range(4):
                    edges.append((index[bx, by, c], index[bx, by, (c + 1) % 4]))
                    kind.append(0)
                if bx + 1 < cfg.blocks_x:  # cross the road to the east
                    edges += [
                        (index[bx, by, 1], index[bx + 1, by, 0]),
                        (index[bx, by, 2], index[bx + 1, by, 3]),
                    ]
                    kind += [1, 1]
                if by + 1 < cfg.blocks_y:  # cross the road to the north
                    edges += [
                        (index[bx, by, 3], index[bx, by + 1, 0]),
                        (index[bx, by, 2], index[bx, by + 1, 1]),
                    ]
                    kind += [1, 1]
        return (
            np.asarray(nodes),
            np.asarray(edges, dtype=np.int64),
            np.asarray(kind, dtype=np.int64),
        )

    def crossings(self, nodes: np.ndarray, edges: np.ndarray, kind: np.ndarray) -> None:
        for (a, b), k in zip(edges, kind, strict=True):
            if k != 1:
                continue
            (xa, ya), (xb, yb) = nodes[a], nodes[b]
            if abs(ya - yb) < 1e-9:  # crossing along x
                self.zebra(min(xa, xb) + 2, ya - 1.5, max(xa, xb) - 2, ya + 1.5, along_x=False)
            else:
                self.zebra(xa - 1.5, min(ya, yb) + 2, xa + 1.5, max(ya, yb) - 2, along_x=True)

    def occupancy(self) -> np.ndarray:
        """Cells a vehicle may not enter: solid footprints (inflated 0.35 m) and grass."""
        occ = self.label == ID["terrain"]
        pad = 0.35
        for (x0, y0, _, x1, y1, _z1), lab in zip(self.boxes, self.box_label, strict=True):
            if lab in SOLID:
                occ[self.rect(x0 - pad, y0 - pad, x1 + pad, y1 + pad)] = True
        for (cx, cy, r, z0, _), lab in zip(self.cyls, self.cyl_label, strict=True):
            if lab in SOLID and z0 < 1.0:  # canopies overhead do not block
                sl = self.rect(cx - r - pad, cy - r - pad, cx + r + pad, cy + r + pad)
                X, Y = self.grid(sl)
                occ[sl] |= (X - cx) ** 2 + (Y - cy) ** 2 < (r + pad) ** 2
        return occ


def build_world(cfg: WorldConfig = WorldConfig()) -> World:
    """The city for ``cfg`` (deterministic in ``cfg.seed``)."""
    b = _Builder(cfg)
    b.roads()
    nodes, edges, kind = b.graph()
    b.crossings(nodes, edges, kind)
    for bx in range(cfg.blocks_x):
        for by in range(cfg.blocks_y):
            b.block(bx, by)
    b.parked_cars()
    obstacles = b.obstacles()
    return World(
        cfg=cfg,
        origin=b.origin,
        resolution=cfg.resolution,
        ground_label=b.label,
        ground_color=b.color,
        boxes=np.asarray(b.boxes, dtype=np.float64).reshape(-1, 6),
        box_label=np.asarray(b.box_label, dtype=np.uint8),
        box_color=np.asarray(b.box_color, dtype=np.uint8).reshape(-1, 3),
        cylinders=np.asarray(b.cyls, dtype=np.float64).reshape(-1, 5),
        cyl_label=np.asarray(b.cyl_label, dtype=np.uint8),
        cyl_color=np.asarray(b.cyl_color, dtype=np.uint8).reshape(-1, 3),
        nodes=nodes,
        edges=edges,
        edge_kind=kind,
        occupancy=b.occupancy(),
        obstacles=obstacles,
    )
