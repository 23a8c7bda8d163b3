"""ROS message helpers shared by the bag recorders and the bag reader.

Topic names, types and frame conventions are those of CARLA's ROS bridge:

| what | topic (defaults) | type | frame |
|---|---|---|---|
| odometry | /carla/ego_vehicle/odometry | nav_msgs/Odometry, ~20 Hz | map -> ego_vehicle |
| RGB | /carla/ego_vehicle/rgb_front/image | sensor_msgs/Image bgra8 | ego_vehicle/rgb_front |
| intrinsics | /carla/ego_vehicle/rgb_front/camera_info | sensor_msgs/CameraInfo | |
| labels | /carla/ego_vehicle/semantic_segmentation_front/image | Image, Cityscapes colours | |
| depth | /carla/ego_vehicle/depth_front/image | Image 32FC1, metres | |
| transforms | /tf | tf2_msgs/TFMessage | map -> ego_vehicle -> ego_vehicle/rgb_front |

``ego_vehicle/rgb_front`` is the camera's *optical* frame (z forward, x right, y down).
Compressed variants follow image_transport: ``<topic>/compressed`` (sensor_msgs/
CompressedImage, JPEG or PNG) and ``<topic>/compressedDepth`` (a 12-byte header, then PNG
of 16-bit millimetres).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from intentnav.errors import DataError

TF_MSG = "geometry_msgs/TransformStamped[] transforms"


@dataclass(frozen=True)
class Topics:
    """Topic names of a recording (defaults: CARLA's ROS bridge, ego vehicle ``ego_vehicle``)."""

    odometry: str = "/carla/ego_vehicle/odometry"  # nav_msgs/Odometry of the vehicle in the map
    rgb: str = "/carla/ego_vehicle/rgb_front/image"  # RGB image (raw, or with /compressed)
    camera_info: str = "/carla/ego_vehicle/rgb_front/camera_info"  # CameraInfo of the RGB camera
    semantic: str = "/carla/ego_vehicle/semantic_segmentation_front/image"  # optional Cityscapes colours
    depth: str = "/carla/ego_vehicle/depth_front/image"  # depth image (written by the simulator)
    tf: str = "/tf"  # transforms map -> vehicle -> camera
    map_frame: str = "map"  # the world frame of positions and poses
    vehicle_frame: str = "ego_vehicle"  # the vehicle's frame
    camera_frame: str = "ego_vehicle/rgb_front"  # the camera's optical frame (z forward, x right, y down)


def typestore(ros2: bool = False) -> Typestore:
    """A typestore with the message types used here (TFMessage added where missing)."""
    store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    if "tf2_msgs/msg/TFMessage" not in store.types:
        store.register(get_types_from_msg(TF_MSG, "tf2_msgs/msg/TFMessage"))
    return store


# -- images ------------------------------------------------------------------------------
def encode_compressed(image: np.ndarray, fmt: str) -> tuple[str, bytes]:
    """(H, W, 3) RGB uint8 -> (CompressedImage.format, bytes) as image_transport writes."""
    bgr = np.ascontiguousarray(image[..., ::-1])
    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 92])
        return "rgb8; jpeg compressed bgr8", buf.tobytes()
    ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return "rgb8; png compressed bgr8", buf.tobytes()


def encode_compressed_depth(depth: np.ndarray) -> tuple[str, bytes]:
    """(H, W) float metres (inf/0 = none) -> compressedDepth PNG of uint16 millimetres."""
    mm = np.where(np.isfinite(depth), np.clip(depth * 1000.0, 0, 65535), 0).astype(np.uint16)
    ok, buf = cv2.imencode(".png", mm, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    header = struct.pack("<iff", 0, 0.0, 0.0)  # compressed_depth_image_transport ConfigHeader
    return "16UC1; compressedDepth png", header + buf.tobytes()


def decode_image(data: bytes | np.ndarray, fmt: str, where: str = "") -> np.ndarray:
    """Decode a stored image: RGB (H, W, 3) uint8, or (H, W) uint16/float32 for depth.

    ``fmt`` is a CompressedImage format string, or ``raw:<encoding>:<height>:<width>`` for a
    raw sensor_msgs/Image kept as bytes.
    """
    buf = np.frombuffer(bytes(data), dtype=np.uint8)
    if fmt.startswith("raw:"):
        _, enc, h, w = fmt.split(":")
        return raw_to_array(buf, enc, int(h), int(w), where)
    if "compressedDepth" in fmt:
        buf = buf[12:]
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DataError(f"{where}: cannot decode a {fmt!r} image")
    if img.ndim == 3:
        img = img[..., 2::-1] if img.shape[2] >= 3 else img
        return np.ascontiguousarray(img[..., :3])
    return img


def raw_to_array(buf: np.ndarray, encoding: str, h: int, w: int, where: str = "") -> np.ndarray:
    """A raw sensor_msgs/Image payload -> RGB (H, W, 3) uint8 or (H, W) depth."""
    channels = {"bgra8": 4, "rgba8": 4, "bgr8": 3, "rgb8": 3, "mono8": 1}
    if encoding in channels:
        c = channels[encoding]
        if buf.size != h * w * c:
            raise DataError(f"{where}: {encoding} image of {buf.size} bytes is not {h}x{w}x{c}")
        img = buf.reshape(h, w, c) if c > 1 else np.repeat(buf.reshape(h, w, 1), 3, axis=2)
        if encoding.startswith("bgr"):
            img = img[..., 2::-1]
        return np.ascontiguousarray(img[..., :3])
    if encoding == "32FC1":
        return buf.view(np.float32).reshape(h, w)
    if encoding == "16UC1":
        return buf.view(np.uint16).reshape(h, w)
    raise DataError(f"{where}: unknown image encoding {encoding!r}")


# -- poses -------------------------------------------------------------------------------
def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` radians about +z."""
    return 0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))


def matrix_to_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, w >= 0)."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q: Any = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s)
    q = np.asarray(q, dtype=np.float64)
    q /= np.linalg.norm(q)
    return tuple(float(v) for v in (q if q[3] >= 0 else -q))  # type: ignore[return-value]


def quaternion_to_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    with np.errstate(over="ignore", invalid="ignore"):  # huge values: refused below, without a warning
        n = np.sqrt(np.float64(x) * x + np.float64(y) * y + np.float64(z) * z + np.float64(w) * w)
    if not np.isfinite(n) or n < 1e-9:
        raise DataError("invalid (zero or non-finite) quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
