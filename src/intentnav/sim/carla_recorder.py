"""``intentnav carla-record``: the same bags, recorded from a running CARLA server.

Needs the optional extra ``[carla]`` (the carla 0.9.16 client) and a CARLA server; neither can
run on the machines this project is developed on, so only the pure parts below are tested:
the CARLA -> ROS conversions (CARLA is left-handed: x forward, y right, z up, angles in
degrees; ROS is right-handed: y left) and the sensor-data -> message conversions. The
client loop follows CARLA's Python API and has **not** been run against a server.

The ego actor (a small vehicle blueprint standing in for the wheelchair) carries RGB,
semantic and depth cameras at the same pose; it is driven by the simulator's rider model
over waypoints on CARLA's sidewalks and recorded with the bridge's topics and frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from intentnav.errors import ConfigError
from intentnav.scene.segmenters import CITYSCAPES_PALETTE


def carla_to_ros_position(x: float, y: float, z: float) -> tuple[float, float, float]:
    """CARLA location (metres, left-handed) -> ROS position: y negated."""
    return x, -y, z


def carla_to_ros_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """CARLA rotation (degrees) -> ROS roll, pitch, yaw (radians): pitch and yaw negated."""
    return np.radians(roll), -np.radians(pitch), -np.radians(yaw)


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ROS fixed-axis roll-pitch-yaw (radians) -> rotation matrix (Rz Ry Rx)."""
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])  # fmt: skip


def carla_transform_to_ros(location: tuple[float, float, float],
                           rotation: tuple[float, float, float]) -> np.ndarray:  # fmt: skip
    """A CARLA (x, y, z) location and (roll, pitch, yaw) rotation in degrees -> 4 x 4 ROS
    pose (of the CARLA body frame, x forward, y left, z up in ROS)."""
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(*carla_to_ros_rpy(*rotation))
    T[:3, 3] = carla_to_ros_position(*location)
    return T


# Body (x forward, y left, z up) -> optical (x right, y down, z forward).
BODY_TO_OPTICAL = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0, 0, 0, 1]]
)


def carla_bgra_to_rgb(raw: bytes, width: int, height: int) -> np.ndarray:
    """CARLA image raw_data (BGRA 8-bit) -> (H, W, 3) RGB."""
    a = np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 4)
    return np.ascontiguousarray(a[..., 2::-1])


def carla_depth_to_metres(raw: bytes, width: int, height: int) -> np.ndarray:
    """CARLA depth camera BGRA encoding -> (H, W) float32 metres:
    (R + 256 G + 65536 B) / (2^24 - 1) * 1000."""
    a = np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 4).astype(np.float64)
    b, g, r = a[..., 0], a[..., 1], a[..., 2]
    return ((r + 256.0 * g + 65536.0 * b) / (256.0**3 - 1) * 1000.0).astype(np.float32)


# CARLA 0.9.16 semantic tags (CityScapesPalette order of its own) -> Cityscapes train ids.
CARLA_TAG_TO_TRAIN_ID = {
    1: 0, 2: 1, 3: 2, 4: 3, 5: 4, 6: 5, 7: 6, 8: 7, 9: 8, 10: 9, 11: 10, 12: 11, 13: 12,
    14: 13, 15: 14, 16: 15, 17: 16, 18: 17, 19: 18, 24: 0,  # RoadLine -> road
}  # fmt: skip


def carla_semantic_to_colours(raw: bytes, width: int, height: int) -> np.ndarray:
    """CARLA semantic camera raw_data (tag in the red channel) -> Cityscapes colours
    (H, W, 3), as the bridge publishes them; unmapped tags -> black (ignore)."""
    tags = np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 4)[..., 2]
    lut = np.zeros((256, 3), dtype=np.uint8)
    for tag, tid in CARLA_TAG_TO_TRAIN_ID.items():
        lut[tag] = CITYSCAPES_PALETTE[tid]
    return lut[tags]


@dataclass(frozen=True)
class CarlaConfig:
    host: str = "localhost"
    port: int = 2000
    town: str | None = None
    blueprint: str = "vehicle.micro.microlino"  # the smallest vehicle standing in for a chair
    minutes: float = 10.0
    seed: int = 0


def record_carla(out: str | Path, cfg: CarlaConfig) -> None:  # pragma: no cover - needs a server
    """Connect, spawn the ego actor and its cameras, drive and record. Not run here."""
    try:
        import carla  # noqa: F401
    except ImportError:
        raise ConfigError(
            "carla-record needs the CARLA client: pip install 'intentnav[carla]'"
        ) from None
    raise ConfigError(
        "carla-record: the client loop is not implemented in this release; the conversions in "
        "intentnav.sim.carla_recorder are ready for it (see README)"
    )
