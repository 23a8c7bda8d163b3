"""Pinhole cameras and the projection of ground-plane points into their images.

Frames and units:
- world: metres, the ground is the plane z = 0 (x, y as in the trajectory data; z up for
  vehicle cameras).
- camera: the ROS optical frame, metres: z forward, x right, y down.
- pixels: (u, v) = (column, row), origin at the centre of the top-left pixel, so the image
  covers -0.5 <= u < W - 0.5 and -0.5 <= v < H - 0.5 (OpenCV's convention).

The paper projects a ground point x with u = K [R | t]^-1 [x, y, 0, 1]^T, where R, t are the
camera's orientation and position in the world. For z = 0 that is a 3 x 3 homography
G = K R^T [e1, e2, -t] from ground (x, y, 1) to homogeneous pixels, whose third component is
the point's depth along the optical axis. A camera given only by a ground homography (as
ETH/UCY ship them) uses it directly, its sign chosen so that visible points have w > 0.

Large world frames (map / UTM coordinates, 10^5 to 10^7 m from their origin): every
computation that mixes positions first subtracts a float64 origin near them (``relative_to``:
the homography of ground points given relative to that origin, computed from ``t - origin``
for metric cameras), so results do not depend on where the world frame's origin lies.
Degeneracy tests are scale-free: relative to the camera's own ground point and the matrix's
norm, not to the distance from the world origin.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from intentnav.checks import MAX_COORDINATE
from intentnav.errors import DataError

MAX_SIDE = 100_000  # pixels


def _pixels(value: object, what: str) -> int:
    """A whole number of pixels in [1, MAX_SIDE] (an integral float is taken)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise DataError(f"camera: image {what} must be a whole number of pixels, got {value!r}")
    v = float(value)
    if not np.isfinite(v) or v != int(v) or not 1 <= v <= MAX_SIDE:
        raise DataError(f"camera: image {what} must be whole pixels in [1, {MAX_SIDE}], got {value!r}")
    return int(v)


# Depth below which a point counts as at the horizon (metres for metric cameras).
MIN_DEPTH = 1e-6


def _finite(name: str, a: np.ndarray) -> np.ndarray:
    if not np.isfinite(a).all():
        raise DataError(f"camera: {name} has non-finite entries")
    return a


@dataclass(frozen=True)
class Camera:
    """A camera that sees the ground plane.

    ground_to_pixel: (3, 3) float64 homography G, world ground (x, y, 1) -> (w u, w v, w).
    width, height: image size in pixels.
    K, R, t: intrinsics (3, 3), camera-to-world rotation (3, 3) and camera position in the
        world (3,) metres; None for a homography-only camera.
    """

    ground_to_pixel: np.ndarray
    width: int
    height: int
    K: np.ndarray | None = None
    R: np.ndarray | None = None
    t: np.ndarray | None = None

    def __post_init__(self) -> None:
        g = _finite("ground homography", np.asarray(self.ground_to_pixel, dtype=np.float64))
        if g.shape != (3, 3):
            raise DataError(f"camera: ground homography must be 3 x 3, got {g.shape}")
        if not (isinstance(self.width, int | np.integer) and isinstance(self.height, int | np.integer)):
            raise DataError(f"camera: image size must be whole pixels, got {self.width} x {self.height}")
        if self.width < 1 or self.height < 1:
            raise DataError(f"camera: bad image size {self.width} x {self.height}")
        object.__setattr__(self, "ground_to_pixel", g)
        local = self.relative_to(self.reference_point())
        if not np.isfinite(local).all() or abs(np.linalg.det(local)) < 1e-12 * np.abs(local).max() ** 3:
            raise DataError("camera: ground homography is singular")

    # -- constructors --------------------------------------------------------------------
    @classmethod
    def from_matrices(cls, K: np.ndarray, R: np.ndarray, t: np.ndarray, width: int, height: int) -> Camera:
        """From intrinsics K, the camera-to-world rotation R (columns: the optical frame's axes
        in world coordinates) and the camera position t in the world (metres)."""
        K = _finite("K", np.asarray(K, dtype=np.float64))
        R = _finite("R", np.asarray(R, dtype=np.float64))
        t = _finite("t", np.asarray(t, dtype=np.float64).reshape(-1))
        if K.shape != (3, 3) or R.shape != (3, 3) or t.shape != (3,):
            raise DataError(f"camera: K, R, t must be 3x3, 3x3, 3; got {K.shape}, {R.shape}, {t.shape}")
        if abs(np.linalg.det(K)) < 1e-9 or K[2, 2] == 0:
            raise DataError("camera: K is singular")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise DataError("camera: R is not a rotation (orthonormal, det +1)")
        if not t[2] > 0:
            raise DataError(f"camera: it must be above the ground plane (z > 0), got z = {t[2]:g} m")
        if np.abs(t).max() > MAX_COORDINATE:
            raise DataError(f"camera: position {t.tolist()} is more than {MAX_COORDINATE:g} m from the origin")
        w, h = _pixels(width, "width"), _pixels(height, "height")
        K = K / K[2, 2]
        return cls(_homographies(K[None], R[None], t[None])[0], w, h, K, R, t)

    @classmethod
    def from_camera_info(cls, info: Mapping[str, Any] | Any, camera_in_world: np.ndarray) -> Camera:
        """From a ROS sensor_msgs/CameraInfo (message or dict with ``k``/``K``, ``width``,
        ``height``) and the 4 x 4 pose of its optical frame in the world (metres)."""

        def get(name: str) -> Any:
            for key in (name, name.upper()):
                if isinstance(info, Mapping) and key in info:
                    return info[key]
                if hasattr(info, key):
                    return getattr(info, key)
            raise DataError(f"camera info has no field {name!r}")

        T = _finite("camera pose", np.asarray(camera_in_world, dtype=np.float64))
        if T.shape != (4, 4):
            raise DataError(f"camera: pose must be 4 x 4, got {T.shape}")
        try:
            K = np.asarray(get("k"), dtype=np.float64).reshape(3, 3)
            width, height = int(get("width")), int(get("height"))
        except (TypeError, ValueError) as exc:
            raise DataError(f"camera info: k must hold 9 numbers and width, height be whole pixels ({exc})") from exc
        return cls.from_matrices(K, T[:3, :3], T[:3, 3], width, height)

    @classmethod
    def from_homography(cls, world_to_pixel: np.ndarray, width: int, height: int) -> Camera:
        """From a ground homography (world (x, y, 1) -> pixel (u, v, 1) up to scale).

        The overall sign is fixed so that the image centre lies in front (w > 0).
        """
        g = _finite("homography", np.asarray(world_to_pixel, dtype=np.float64))
        if g.shape != (3, 3) or abs(np.linalg.det(g)) < 1e-300:
            raise DataError("camera: homography must be a non-singular 3 x 3 matrix")
        centre = np.linalg.solve(g, [(width - 1) / 2, (height - 1) / 2, 1.0])
        if centre[2] < 0:  # the centre's ground point has w < 0 under +g: flip the sign
            g = -g
        return cls(g, int(width), int(height))

    # -- queries -------------------------------------------------------------------------
    def reference_point(self) -> np.ndarray:
        """(2,) float64 metres: a ground point near what the camera sees, the origin its
        degeneracy test and projections use: the camera's own ground point for a metric
        camera, the image centre's ground point for a homography camera (world origin when
        that lies beyond the horizon)."""
        if self.t is not None:
            return np.asarray(self.t, dtype=np.float64)[:2].copy()
        g = self.ground_to_pixel
        with np.errstate(all="ignore"):
            c = np.linalg.solve(g, [(self.width - 1) / 2, (self.height - 1) / 2, 1.0])
        return c[:2] / c[2] if np.isfinite(c).all() and abs(c[2]) > 1e-12 * np.abs(c).max() else np.zeros(2)

    def relative_to(self, origin: ArrayLike) -> np.ndarray:
        """(3, 3) float64 homography of ground points given relative to ``origin`` (2,) metres,
        world frame: (x - ox, y - oy, 1) -> (w u, w v, w). Exact at any distance for metric
        cameras (built from ``t - origin``)."""
        o = np.asarray(origin, dtype=np.float64).reshape(2)
        if self.K is not None and self.R is not None and self.t is not None:
            return _homographies(self.K[None], self.R[None], (self.t - np.array([o[0], o[1], 0.0]))[None])[0]
        shift = np.array([[1.0, 0.0, o[0]], [0.0, 1.0, o[1]], [0.0, 0.0, 1.0]])
        return self.ground_to_pixel @ shift

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project ground points (..., 2) metres, world frame; see :func:`project_ground`.
        Positions are taken relative to ``reference_point`` first (float64)."""
        o = self.reference_point()
        return project_ground(np.asarray(points, dtype=np.float64) - o, self.relative_to(o), self.width, self.height)

    def sees_ground(self) -> bool:
        """Whether any pixel's ray meets the ground in front of the camera.

        The ground's image is a half-plane (below the horizon line), so it meets the image
        rectangle if and only if it contains one of the four corners.
        """
        corners = np.array(
            [
                [-0.5, -0.5, 1],
                [self.width - 0.5, -0.5, 1],
                [-0.5, self.height - 0.5, 1],
                [self.width - 0.5, self.height - 0.5, 1],
            ]
        )
        ground = np.linalg.solve(self.relative_to(self.reference_point()), corners.T).T  # (4, 3) homogeneous
        # Reprojecting gives corners * s with s = 1 / ground[:, 2]; in front iff depth > 0.
        return bool((1.0 / ground[:, 2] > MIN_DEPTH).any())

    def require_ground(self) -> Camera:
        if not self.sees_ground():
            raise DataError("camera sees no ground at all (check its pitch and height)")
        return self


def project_ground(
    points: np.ndarray, ground_to_pixel: np.ndarray, width: int, height: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project ground points into an image.

    points: (..., 2) metres, world frame (on z = 0).
    ground_to_pixel: (3, 3) or (..., 3, 3) homographies broadcasting against ``points``.
    Returns pixels (..., 2) float64 (u, v), NaN where the point is at or behind the camera;
    depth (..., ) the third homogeneous component (metres for metric cameras); and
    visible (...,) bool: in front of the camera and inside the image. A point behind the
    camera or beyond the horizon is never visible and never wrapped onto the image.
    """
    p = np.asarray(points, dtype=np.float64)
    g = np.asarray(ground_to_pixel, dtype=np.float64)
    if p.shape[-1] != 2:
        raise ValueError(f"points must be (..., 2), got {p.shape}")
    x, y = p[..., 0], p[..., 1]
    if g.ndim == 2:
        hu = g[0, 0] * x + g[0, 1] * y + g[0, 2]
        hv = g[1, 0] * x + g[1, 1] * y + g[1, 2]
        w = g[2, 0] * x + g[2, 1] * y + g[2, 2]
    else:
        hu = g[..., 0, 0] * x + g[..., 0, 1] * y + g[..., 0, 2]
        hv = g[..., 1, 0] * x + g[..., 1, 1] * y + g[..., 1, 2]
        w = g[..., 2, 0] * x + g[..., 2, 1] * y + g[..., 2, 2]
    front = w > MIN_DEPTH
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(front, 1.0 / np.where(front, w, 1.0), np.nan)
    u, v = hu * inv, hv * inv
    visible = front & (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)
    return np.stack([u, v], axis=-1), w, visible


def unproject_ground(pixels: np.ndarray, ground_to_pixel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ground points seen at pixels: the inverse of ``project_ground``.

    pixels: (..., 2) float (u, v); ground_to_pixel: (3, 3). Returns points (..., 2) in the
    homography's ground frame (metres for metric cameras), NaN where the pixel's ray misses the
    ground in front of the camera, and their depth (...,), the third homogeneous component of
    the projection (metres along the optical axis for metric cameras; NaN there too).
    """
    uv = np.asarray(pixels, dtype=np.float64)
    if uv.shape[-1] != 2:
        raise ValueError(f"pixels must be (..., 2), got {uv.shape}")
    h = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1) @ np.linalg.inv(ground_to_pixel).T
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = 1.0 / h[..., 2]  # ground_to_pixel @ (x, y, 1) = depth * (u, v, 1)
    front = depth > MIN_DEPTH
    points = np.where(front[..., None], h[..., :2] * depth[..., None], np.nan)
    return points, np.where(front, depth, np.nan)


def look_at(position: Sequence[float], yaw: float, pitch: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Camera-to-world rotation and position of an optical frame at ``position`` (metres),
    heading ``yaw`` (radians, counter-clockwise from world +x) and pitched down by ``pitch``
    radians. Returns (R (3, 3), t (3,))."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    forward = np.array([cy * cp, sy * cp, -sp])
    right = np.array([sy, -cy, 0.0])
    down = np.cross(forward, right)
    return np.column_stack([right, down, forward]), np.asarray(position, dtype=np.float64)


# Columns: the optical frame's axes (x right, y down, z forward) in a body frame (x forward,
# y left, z up; REP 103).
BODY_TO_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def mount_matrix(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """4 x 4 pose of a camera's optical frame in the vehicle frame, from the camera body's
    position (metres) and roll, pitch, yaw (radians, REP 103: x forward, y left, z up; a
    positive pitch looks down), as ``static_transform_publisher`` takes them."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry @ Rx @ BODY_TO_OPTICAL
    T[:3, 3] = x, y, z
    return T


def mount_from(values: list[float] | tuple[float, ...]) -> np.ndarray:
    """The camera mounting from 6 numbers (x y z metres, roll pitch yaw radians, of the
    camera body: x forward, y left, z up) or 16 (a row-major 4 x 4 optical-frame pose)."""
    v = np.asarray(values, dtype=np.float64)
    if not np.isfinite(v).all():
        raise DataError("the camera mounting has non-finite numbers")
    if v.size == 6:
        return mount_matrix(*v)
    if v.size == 16:
        T = v.reshape(4, 4)
        R = T[:3, :3]
        if not (np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.allclose(T[3], [0, 0, 0, 1])):
            raise DataError("the 4 x 4 camera mounting is not a rigid transform")
        return T
    raise DataError(f"the camera mounting takes 6 numbers (x y z roll pitch yaw) or 16 (4 x 4), got {v.size}")


def _homographies(K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """G = K R^T [e1, e2, -t] for a stack of cameras: K (B, 3, 3) with K[2, 2] = 1, R (B, 3, 3)
    camera-to-world, t (B, 3) metres (relative to whatever ground origin is wanted)."""
    Rt = np.swapaxes(R, 1, 2)
    return K @ np.concatenate([Rt[:, :, :2], -(Rt @ t[:, :, None])], axis=2)
