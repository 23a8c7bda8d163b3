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
from typing import Any

import numpy as np

from intentnav.errors import ConfigError
from intentnav.labels import CITYSCAPES_PALETTE
from intentnav.sim.recorder import RecordConfig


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
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def carla_transform_to_ros(location: tuple[float, float, float], rotation: tuple[float, float, float]) -> np.ndarray:
    """A CARLA (x, y, z) location and (roll, pitch, yaw) rotation in degrees -> 4 x 4 ROS
    pose (of the CARLA body frame, x forward, y left, z up in ROS)."""
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(*carla_to_ros_rpy(*rotation))
    T[:3, 3] = carla_to_ros_position(*location)
    return T


# Body (x forward, y left, z up) -> optical (x right, y down, z forward).
BODY_TO_OPTICAL = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0, 0, 0, 1]])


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
    1: 0,
    2: 1,
    3: 2,
    4: 3,
    5: 4,
    6: 5,
    7: 6,
    8: 7,
    9: 8,
    10: 9,
    11: 10,
    12: 11,
    13: 12,
    14: 13,
    15: 14,
    16: 15,
    17: 16,
    18: 17,
    19: 18,
    24: 0,  # RoadLine -> road
}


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
    host: str = "localhost"  # CARLA server host
    port: int = 2000  # CARLA server port
    town: str | None = None  # map to load (default: the server's current one)
    blueprint: str = "vehicle.micro.microlino"  # a small vehicle standing in for the chair
    spacing: float = 4.0  # metres between sidewalk graph nodes
    timeout: float = 20.0  # seconds to wait for the server


def ros_to_carla_location(carla: Any, x: float, y: float, z: float) -> Any:
    return carla.Location(x=float(x), y=float(-y), z=float(z))


class CarlaNavigation:
    """The rider's view of a CARLA map: a sidewalk graph and a drivable-area test.

    nodes (V, 2) in ROS map coordinates; edges follow each sidewalk lane (``next``);
    ``blocked`` is true off every sidewalk and driving lane (buildings, grass, ...).
    Street furniture on the sidewalk is not in the map and is not avoided.
    """

    def __init__(self, carla: Any, carla_map: Any, spacing: float) -> None:
        self.carla, self.map = carla, carla_map
        self.lanes = carla.LaneType.Sidewalk | carla.LaneType.Driving
        side = []
        for wp in carla_map.generate_waypoints(spacing):
            r = wp
            for _ in range(4):
                r = r.get_right_lane()
                if r is None:
                    break
                if r.lane_type == carla.LaneType.Sidewalk:
                    side.append(r)
                    break
        pts = np.array([carla_to_ros_position(w.transform.location.x, w.transform.location.y, 0)[:2] for w in side])
        if len(pts) < 2:
            raise ConfigError("this CARLA map has no sidewalk lanes to drive on")
        keep = np.unique(np.round(pts / (spacing / 2)), axis=0, return_index=True)[1]
        self.waypoints = [side[i] for i in sorted(keep)]
        self.nodes = pts[sorted(keep)]
        edges = set()
        for i, wp in enumerate(self.waypoints):
            for nxt in wp.next(spacing):
                q = np.array(carla_to_ros_position(nxt.transform.location.x, nxt.transform.location.y, 0)[:2])
                j = int(np.argmin(np.linalg.norm(self.nodes - q, axis=1)))
                if j != i and np.linalg.norm(self.nodes[j] - q) < spacing:
                    edges.add((min(i, j), max(i, j)))
        self.edges = np.array(sorted(edges), dtype=np.int64).reshape(-1, 2)
        self.edge_kind = np.zeros(len(self.edges), dtype=np.int64)
        self.obstacles = np.zeros((0, 4))  # CARLA's own props and walkers are in its world, not on the graph
        linked = np.unique(self.edges)
        if linked.size < 2:
            raise ConfigError("the sidewalk graph of this CARLA map has no edges")

    def blocked(self, xy: np.ndarray) -> np.ndarray:
        pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)

        def off_lane(x: float, y: float) -> bool:
            loc = ros_to_carla_location(self.carla, x, y, 0.5)
            return self.map.get_waypoint(loc, project_to_road=False, lane_type=self.lanes) is None

        out = np.array([off_lane(x, y) for x, y in pts])
        return out.reshape(np.asarray(xy).shape[:-1])


def record_carla(  # pragma: no cover - needs a CARLA server
    out: str | Path, record: RecordConfig, seed: int, cfg: CarlaConfig = CarlaConfig()
) -> dict[str, Any]:
    """Drive the rider model through a running CARLA server and record the same bag layout.

    Synchronous mode at the rider's 20 Hz; the ego actor is placed on the rider's pose each
    tick (physics off), its three cameras share the simulator's camera mounting. Not run
    against a server in this project's CI (none can run here).
    """
    try:
        import carla
    except ImportError:
        raise ConfigError("carla-record needs the CARLA client: pip install 'intentnav[carla]'") from None
    from intentnav.sim.recorder import START_NS, BagRecorder
    from intentnav.sim.rider import Rider

    client = carla.Client(cfg.host, cfg.port)
    client.set_timeout(cfg.timeout)
    try:
        world = client.load_world(cfg.town) if cfg.town else client.get_world()
    except RuntimeError as exc:
        raise ConfigError(f"cannot reach a CARLA server at {cfg.host}:{cfg.port} ({exc})") from exc
    original = world.get_settings()
    settings = world.get_settings()
    settings.synchronous_mode = True
    settings.fixed_delta_seconds = record.rider.dt
    world.apply_settings(settings)
    actors: list[Any] = []
    rec = BagRecorder(out, record)
    try:
        nav = CarlaNavigation(carla, world.get_map(), cfg.spacing)
        rider = Rider(nav, record.rider, np.random.default_rng(seed))  # type: ignore[arg-type]
        lib = world.get_blueprint_library()
        ego_bp = lib.find(cfg.blueprint)
        ego_bp.set_attribute("role_name", "ego_vehicle")
        st = rider.state
        start = carla.Transform(ros_to_carla_location(carla, st.x, st.y, 0.3), carla.Rotation(yaw=-np.degrees(st.yaw)))
        ego = world.spawn_actor(ego_bp, start)
        ego.set_simulate_physics(False)
        actors.append(ego)
        cam = record.camera
        mount = carla.Transform(
            carla.Location(x=cam.forward_offset, z=cam.mount_height),
            carla.Rotation(pitch=-cam.pitch_deg),
        )
        queues: dict[str, Any] = {}
        import queue

        for kind in ("rgb", "semantic_segmentation", "depth"):
            bp = lib.find(f"sensor.camera.{kind}")
            bp.set_attribute("image_size_x", str(cam.width))
            bp.set_attribute("image_size_y", str(cam.height))
            bp.set_attribute("fov", str(cam.hfov_deg))
            bp.set_attribute("sensor_tick", str(1.0 / record.image_rate))
            sensor = world.spawn_actor(bp, mount, attach_to=ego)
            q: Any = queue.Queue()
            sensor.listen(q.put)
            queues[kind] = q
            actors.append(sensor)
        ticks = int(round(record.minutes * 60 / record.rider.dt))
        every = int(round(1.0 / (record.image_rate * record.rider.dt)))
        dt_ns = int(round(record.rider.dt * 1e9))
        for k in range(ticks):
            st = rider.state
            ego.set_transform(
                carla.Transform(
                    ros_to_carla_location(carla, st.x, st.y, 0.3),
                    carla.Rotation(yaw=-np.degrees(st.yaw)),
                )
            )
            frame_id = world.tick()
            ns = START_NS + k * dt_ns
            rec.tick(ns, st)
            if k % every == 0:
                data = {}
                for kind, q in queues.items():
                    img = q.get(timeout=cfg.timeout)
                    while img.frame < frame_id:
                        img = q.get(timeout=cfg.timeout)
                    data[kind] = bytes(img.raw_data)
                w, h = cam.width, cam.height
                rec.frame(
                    ns,
                    carla_bgra_to_rgb(data["rgb"], w, h),
                    carla_semantic_to_colours(data["semantic_segmentation"], w, h),
                    carla_depth_to_metres(data["depth"], w, h),
                )
            rider.step()
        rec.finish()
    except BaseException:
        rec.abort()
        raise
    finally:
        for actor in reversed(actors):
            actor.destroy()
        world.apply_settings(original)
    return {"bag": str(out), "images": rec.images, "seconds": ticks * record.rider.dt}
