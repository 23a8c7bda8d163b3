"""Ray-casting renderer of the simulated city: RGB, Cityscapes label and depth images.

Each pixel's ray is intersected with the ground plane (looked up in the world's ground
raster) and with every box and vertical cylinder whose screen-space bounding box covers the
pixel (a conservative cull that changes no pixel). The nearest hit wins; ties go to the
earlier primitive. Shading (sun-lit faces, a hashed texture, distance haze, a sky gradient)
is computed once from the hit record with NumPy for both backends.

Two backends produce identical pixels: ``numba`` (the default, fast) and ``numpy`` (vectorised
per primitive, for tests). Both use only +, -, *, / and sqrt in the same order, which IEEE
arithmetic makes bit-identical; no fused or fast-math operations.

Ray parameter: directions are K^-1 [u, v, 1] rotated into the world, so the hit parameter t
is the depth along the optical axis, in metres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numba
import numpy as np

from intentnav.checks import in_ranges
from intentnav.sim.world import ID, World

SKY, GROUND, BOX, CYL = 0, 1, 2, 3
MAX_GROUND = 250.0  # metres of visible ground; beyond is haze
HORIZON = np.array([205.0, 215.0, 228.0])
ZENITH = np.array([95.0, 140.0, 200.0])
SUN = np.array([0.45, 0.3, 0.84]) / np.linalg.norm([0.45, 0.3, 0.84])


@dataclass(frozen=True)
class CameraConfig:
    """The on-board camera: image size, horizontal field of view (degrees), mounting height
    (metres), downward pitch (degrees) and how far ahead of the vehicle's origin it sits."""

    width: int = 320  # image width, pixels
    height: int = 240  # image height, pixels
    hfov_deg: float = 90.0  # horizontal field of view, degrees
    mount_height: float = 1.2  # camera height above the ground, metres
    pitch_deg: float = 8.0  # downward pitch, degrees
    forward_offset: float = 0.3  # camera ahead of the vehicle's origin, metres

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "width": (8, 8192),
        "height": (8, 8192),
        "hfov_deg": (1.0, 170.0),
        "mount_height": (0.05, 100.0),
        "pitch_deg": (-80.0, 89.0),
        "forward_offset": (-10.0, 10.0),
    }

    def __post_init__(self) -> None:
        in_ranges(self)

    @property
    def K(self) -> np.ndarray:
        """Intrinsics as CARLA's ROS bridge publishes them: f = W / (2 tan(fov / 2)),
        principal point (W / 2, H / 2)."""
        f = self.width / (2.0 * np.tan(np.radians(self.hfov_deg) / 2.0))
        return np.array([[f, 0.0, self.width / 2.0], [0.0, f, self.height / 2.0], [0.0, 0.0, 1.0]])


@dataclass
class Frame:
    """One rendered view. rgb (H, W, 3) uint8; label (H, W) uint8 train ids; depth (H, W)
    float32 metres along the optical axis (inf for sky)."""

    rgb: np.ndarray
    label: np.ndarray
    depth: np.ndarray


def ray_directions(K: np.ndarray, R: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) world directions of the pixel-centre rays, camera z component = 1."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    cam = np.stack([x, y, np.ones_like(x)], axis=-1)
    return cam @ R.T


def _screen_boxes(
    world: World,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    width: int,
    height: int,
    max_range: float,
) -> tuple[np.ndarray, int, int]:
    """Per primitive (boxes then cylinders) its pixel window [u0, u1) x [v0, v1), (P, 4)
    int64, empty when culled; and the box / cylinder counts."""
    bx = world.boxes
    cy = world.cylinders
    lo = np.concatenate([bx[:, :3], np.c_[cy[:, 0] - cy[:, 2], cy[:, 1] - cy[:, 2], cy[:, 3]]])
    hi = np.concatenate([bx[:, 3:], np.c_[cy[:, 0] + cy[:, 2], cy[:, 1] + cy[:, 2], cy[:, 4]]])
    corners = np.stack(
        [
            np.stack(
                [
                    np.where(m & 1, hi[:, 0], lo[:, 0]),
                    np.where(m & 2, hi[:, 1], lo[:, 1]),
                    np.where(m & 4, hi[:, 2], lo[:, 2]),
                ],
                -1,
            )
            for m in range(8)
        ],
        1,
    )  # (P, 8, 3)
    cam = (corners - t) @ R  # world -> optical frame
    z = cam[..., 2]
    near = np.min(z, axis=1)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * np.linalg.norm(hi - lo, axis=1)
    dist = np.linalg.norm(centre - t, axis=1)
    keep = (np.max(z, axis=1) > 0) & (dist - radius < max_range)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * cam[..., 0] / z + K[0, 2]
        v = K[1, 1] * cam[..., 1] / z + K[1, 2]
    win = np.zeros((len(lo), 4), dtype=np.int64)
    straddle = keep & (near <= 0.05)  # crosses the camera plane: the whole screen
    ok = keep & ~straddle
    win[ok, 0] = np.clip(np.floor(u[ok].min(1)) - 1, 0, width)
    win[ok, 1] = np.clip(np.ceil(u[ok].max(1)) + 2, 0, width)
    win[ok, 2] = np.clip(np.floor(v[ok].min(1)) - 1, 0, height)
    win[ok, 3] = np.clip(np.ceil(v[ok].max(1)) + 2, 0, height)
    win[straddle] = (0, width, 0, height)
    return win, len(bx), len(cy)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _cast_numba(
    o: np.ndarray,
    dirs: np.ndarray,
    boxes: np.ndarray,
    cyls: np.ndarray,
    win: np.ndarray,
    nb: int,
    t_best: np.ndarray,
    kind: np.ndarray,
    prim: np.ndarray,
    normal: np.ndarray,
) -> None:
    for p in range(win.shape[0]):
        u0, u1, v0, v1 = win[p, 0], win[p, 1], win[p, 2], win[p, 3]
        for i in range(v0, v1):
            for j in range(u0, u1):
                dx, dy, dz = dirs[i, j, 0], dirs[i, j, 1], dirs[i, j, 2]
                if p < nb:
                    b = boxes[p]
                    tx0 = (b[0] - o[0]) / dx
                    tx1 = (b[3] - o[0]) / dx
                    ty0 = (b[1] - o[1]) / dy
                    ty1 = (b[4] - o[1]) / dy
                    tz0 = (b[2] - o[2]) / dz
                    tz1 = (b[5] - o[2]) / dz
                    ax = min(tx0, tx1)
                    ay = min(ty0, ty1)
                    az = min(tz0, tz1)
                    tn = max(ax, max(ay, az))
                    tf = min(max(tx0, tx1), min(max(ty0, ty1), max(tz0, tz1)))
                    if tn <= tf and tn > 0.0 and tn < t_best[i, j]:
                        t_best[i, j] = tn
                        kind[i, j] = 2
                        prim[i, j] = p
                        if tn == ax:
                            normal[i, j] = 0 if dx < 0 else 1
                        elif tn == ay:
                            normal[i, j] = 2 if dy < 0 else 3
                        else:
                            normal[i, j] = 4 if dz < 0 else 5
                else:
                    c = cyls[p - nb]
                    ex = o[0] - c[0]
                    ey = o[1] - c[1]
                    a = dx * dx + dy * dy
                    bq = ex * dx + ey * dy
                    cq = ex * ex + ey * ey - c[2] * c[2]
                    disc = bq * bq - a * cq
                    best = t_best[i, j]
                    hit = -1
                    if disc >= 0.0 and a > 0.0:
                        ts = (-bq - np.sqrt(disc)) / a
                        z = o[2] + ts * dz
                        if ts > 0.0 and z >= c[3] and z <= c[4] and ts < best:
                            best = ts
                            hit = 6
                    for cap in range(2):
                        zc = c[3] if cap == 0 else c[4]
                        tc = (zc - o[2]) / dz
                        if tc > 0.0 and tc < best:
                            px = ex + tc * dx
                            py = ey + tc * dy
                            if px * px + py * py <= c[2] * c[2]:
                                best = tc
                                hit = 5 if cap == 0 else 4
                    if hit >= 0:
                        t_best[i, j] = best
                        kind[i, j] = 3
                        prim[i, j] = p
                        normal[i, j] = hit


def _cast_numpy(
    o: np.ndarray,
    dirs: np.ndarray,
    boxes: np.ndarray,
    cyls: np.ndarray,
    win: np.ndarray,
    nb: int,
    t_best: np.ndarray,
    kind: np.ndarray,
    prim: np.ndarray,
    normal: np.ndarray,
) -> None:
    """The same computation as _cast_numba, vectorised over each primitive's pixel window."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for p in range(win.shape[0]):
            u0, u1, v0, v1 = win[p]
            if u0 >= u1 or v0 >= v1:
                continue
            sl = (slice(v0, v1), slice(u0, u1))
            d = dirs[sl]
            dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
            tb = t_best[sl]
            if p < nb:
                b = boxes[p]
                tx0, tx1 = (b[0] - o[0]) / dx, (b[3] - o[0]) / dx
                ty0, ty1 = (b[1] - o[1]) / dy, (b[4] - o[1]) / dy
                tz0, tz1 = (b[2] - o[2]) / dz, (b[5] - o[2]) / dz
                ax, ay, az = np.minimum(tx0, tx1), np.minimum(ty0, ty1), np.minimum(tz0, tz1)
                tn = np.maximum(ax, np.maximum(ay, az))
                tf = np.minimum(np.maximum(tx0, tx1), np.minimum(np.maximum(ty0, ty1), np.maximum(tz0, tz1)))
                win_hit = (tn <= tf) & (tn > 0.0) & (tn < tb)
                nrm_z = np.where(dz < 0, 4, 5)
                nrm = np.where(
                    tn == ax,
                    np.where(dx < 0, 0, 1),
                    np.where(tn == ay, np.where(dy < 0, 2, 3), nrm_z),
                )
                best = tn
            else:
                c = cyls[p - nb]
                ex, ey = o[0] - c[0], o[1] - c[1]
                a = dx * dx + dy * dy
                bq = ex * dx + ey * dy
                cq = ex * ex + ey * ey - c[2] * c[2]
                disc = bq * bq - a * cq
                best = tb.copy()
                nrm = np.full(tb.shape, -1)
                ts = (-bq - np.sqrt(np.where(disc >= 0.0, disc, 0.0))) / a
                z = o[2] + ts * dz
                side = (disc >= 0.0) & (a > 0.0) & (ts > 0.0) & (z >= c[3]) & (z <= c[4]) & (ts < best)
                best = np.where(side, ts, best)
                nrm = np.where(side, 6, nrm)
                for cap, zc in ((0, c[3]), (1, c[4])):
                    tc = (zc - o[2]) / dz
                    px, py = ex + tc * dx, ey + tc * dy
                    hit = (tc > 0.0) & (tc < best) & (px * px + py * py <= c[2] * c[2])
                    best = np.where(hit, tc, best)
                    nrm = np.where(hit, 5 if cap == 0 else 4, nrm)
                win_hit = nrm >= 0
            tb[win_hit] = best[win_hit]
            kind[sl][win_hit] = BOX if p < nb else CYL
            prim[sl][win_hit] = p
            normal[sl][win_hit] = nrm[win_hit]


# Outward normals of box faces 0..5 (-x, +x, -y, +y, -z, +z); 4/5 are also the caps of
# cylinders (top = +z: index 4 is "dz < 0", i.e. hit from above, +z face).
_FACE_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def _hash_noise(p: np.ndarray, cell: float) -> np.ndarray:
    """Deterministic value noise in [-0.5, 0.5] per ``cell``-metre cube of points (..., 3)."""
    q = np.floor(p / cell).astype(np.int64)
    h = (q[..., 0] * 73856093) ^ (q[..., 1] * 19349663) ^ (q[..., 2] * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 1023) / 1023.0 - 0.5


_LAMP_COLOURS = np.array([[255.0, 60.0, 40.0], [60.0, 240.0, 110.0]])  # red, green


def _along(p: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Horizontal coordinate along a vertical box face (y on +-x faces, x on +-y faces)."""
    return np.where(normal < 2, p[..., 1], p[..., 0])


def _pattern(p: np.ndarray, label: np.ndarray, box: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Brightness factors (shape of ``label``) of the surface details a real street shows and
    a segmenter uses: windows on buildings, masonry courses on walls, slats with dark gaps on
    fences. ``p`` is (..., 3), the others the same (...) shape."""
    f = np.ones(label.shape)
    vertical = box & (normal >= 0) & (normal < 4)
    pv, lv = p[vertical], label[vertical]  # the details are only on vertical box faces
    a, z = _along(pv, normal[vertical]), pv[:, 2]
    fv = np.ones(lv.shape)
    z3 = np.mod(z, 3.0)
    fv[(lv == ID["building"]) & (z > 1.0) & (z3 > 1.0) & (z3 < 2.4) & (np.mod(a, 2.5) < 1.3)] = 0.45
    course = np.floor(z / 0.3)
    mortar = (np.mod(z, 0.3) < 0.035) | (np.mod(a + 0.3 * np.mod(course, 2.0), 0.6) < 0.035)
    fv[(lv == ID["wall"]) & mortar] = 1.35
    fv[(lv == ID["fence"]) & (np.mod(a, 0.15) < 0.06)] = 0.3
    f[vertical] = fv
    return f


def _lamps(
    world: World, p: np.ndarray, label: np.ndarray, box: np.ndarray, prim: np.ndarray, normal: np.ndarray
) -> np.ndarray:
    """(H, W) int: 0, or 1 + the lit lamp's colour index on the side faces of traffic lights
    (three lamps stacked in the housing; one lit, red or green by the light's index)."""
    out = np.zeros(label.shape, dtype=np.int64)
    m = box & (label == ID["traffic light"]) & (normal >= 0) & (normal < 4)
    if not m.any():
        return out
    bx = world.boxes[prim[m]]
    pm, nm = p[m], normal[m]
    frac = (pm[:, 2] - bx[:, 2]) / (bx[:, 5] - bx[:, 2])
    centre = np.where(nm < 2, (bx[:, 1] + bx[:, 4]) / 2, (bx[:, 0] + bx[:, 3]) / 2)
    red = prim[m] % 2 == 0
    lit_frac = np.where(red, 5 / 6, 1 / 6)
    on = (np.abs(frac - lit_frac) < 0.12) & (np.abs(_along(pm, nm) - centre) < 0.12)
    out[m] = np.where(on, np.where(red, 1, 2), 0)
    return out


def render(
    world: World,
    R: np.ndarray,
    t: np.ndarray,
    camera: CameraConfig = CameraConfig(),
    backend: str = "numba",
    max_range: float = 90.0,
) -> Frame:
    """Render the view of an optical frame with camera-to-world rotation R at position t."""
    K = camera.K
    h, w = camera.height, camera.width
    o = np.asarray(t, dtype=np.float64)
    dirs = np.ascontiguousarray(ray_directions(K, R, w, h))
    # Ground first: the plane z = 0, looked up in the raster.
    t_best = np.full((h, w), np.inf)
    kind = np.zeros((h, w), dtype=np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = -o[2] / dirs[..., 2]
    ground = (dirs[..., 2] < 0) & (tg < MAX_GROUND)
    t_best[ground] = tg[ground]
    kind[ground] = GROUND
    prim = np.full((h, w), -1, dtype=np.int64)
    normal = np.full((h, w), -1, dtype=np.int64)
    win, nb, _ = _screen_boxes(world, K, R, o, w, h, max_range)
    casts: dict[str, Callable[..., None]] = {"numba": _cast_numba, "numpy": _cast_numpy}
    casts[backend](o, dirs, world.boxes, world.cylinders, win, nb, t_best, kind, prim, normal)
    return _shade(world, o, dirs, t_best, kind, prim, normal, nb)


def _shade(
    world: World,
    o: np.ndarray,
    dirs: np.ndarray,
    t_best: np.ndarray,
    kind: np.ndarray,
    prim: np.ndarray,
    normal: np.ndarray,
    nb: int,
) -> Frame:
    h, w = kind.shape
    label = np.full((h, w), ID["sky"], dtype=np.uint8)
    hit = kind != SKY
    # Surfaces are shaded on the hit pixels only, sky on the rest: every value is the same
    # elementwise arithmetic as on the whole image, at a fraction of the cost.
    dk, th, nh, ph = kind[hit], t_best[hit], normal[hit], prim[hit]
    p = o + th[:, None] * dirs[hit]
    base = np.zeros((dk.size, 3))
    lh = np.zeros(dk.size, dtype=np.uint8)
    g = dk == GROUND
    gi, gj = world.cell(p[g][:, :2])
    gy, gx = world.ground_label.shape
    inside = (gi >= 0) & (gi < gy) & (gj >= 0) & (gj < gx)
    gl = np.full(gi.shape, ID["terrain"], dtype=np.uint8)
    gc = np.tile(np.array([96.0, 128.0, 62.0]), (gi.size, 1))
    gl[inside] = world.ground_label[gi[inside], gj[inside]]
    gc[inside] = world.ground_color[gi[inside], gj[inside]]
    lh[g], base[g] = gl, gc
    b = dk == BOX
    lh[b] = world.box_label[ph[b]]
    base[b] = world.box_color[ph[b]]
    c = dk == CYL
    lh[c] = world.cyl_label[ph[c] - nb]
    base[c] = world.cyl_color[ph[c] - nb]
    # Lighting: ground and caps face up; box faces by their normal; cylinder sides by radius.
    n = np.zeros((dk.size, 3))
    n[g] = (0.0, 0.0, 1.0)
    face = (b | c) & (nh >= 0) & (nh < 6)
    n[face] = _FACE_NORMALS[nh[face]]
    side = c & (nh == 6)
    centre = world.cylinders[ph[side] - nb]
    radial = np.c_[p[side][:, 0] - centre[:, 0], p[side][:, 1] - centre[:, 1], np.zeros(side.sum())]
    n[side] = radial / np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-9)
    light = 0.55 + 0.45 * np.clip(n @ SUN, 0.0, 1.0)
    texture = 1.0 + 0.18 * _hash_noise(p, 0.25) + 0.08 * _hash_noise(p, 1.0)
    col = base * (light * texture * _pattern(p, lh, b, nh))[..., None]
    lamp = _lamps(world, p, lh, b, ph, nh)
    col[lamp > 0] = _LAMP_COLOURS[lamp[lamp > 0] - 1]
    # Distance haze towards the horizon colour; sky gradient by elevation.
    norm = np.linalg.norm(dirs, axis=-1)
    dist = th * norm[hit]
    haze = (dist / (dist + 140.0))[:, None]
    out = np.empty((h, w, 3))
    out[hit] = col * (1.0 - haze) + HORIZON * haze
    elev = np.clip(dirs[~hit][:, 2] / norm[~hit] * 2.5, 0.0, 1.0)[:, None]
    out[~hit] = HORIZON * (1.0 - elev) + ZENITH * elev
    label[hit] = lh
    rgb = np.floor(np.clip(out, 0.0, 255.0) + 0.5).astype(np.uint8)
    depth = np.where(hit, t_best, np.inf).astype(np.float32)
    return Frame(rgb, label, depth)
