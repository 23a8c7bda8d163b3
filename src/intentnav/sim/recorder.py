"""Record simulated drives as ROS bags laid out as CARLA's ROS bridge writes them.

One bag = one rider driving for ``minutes`` through the (shared) city; odometry and /tf at
the control rate (20 Hz), RGB, label and depth images and camera info at ``image_rate``.
Bags are written under a temporary name and renamed when complete.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np

from intentnav.checks import in_ranges
from intentnav.data.rosmsgs import (
    Topics,
    encode_compressed,
    encode_compressed_depth,
    matrix_to_quaternion,
    typestore,
    yaw_quaternion,
)
from intentnav.errors import ConfigError
from intentnav.geometry.camera import look_at
from intentnav.io import commit, discard, temporary_for
from intentnav.labels import CITYSCAPES_PALETTE
from intentnav.sim.renderer import CameraConfig, render
from intentnav.sim.rider import DETOUR_FULL, Rider, RiderConfig, VehicleState
from intentnav.sim.walkers import WalkerConfig, Walkers
from intentnav.sim.world import World, WorldConfig, build_world

START_NS = 1_700_000_000 * 10**9  # bag clock origin
PALETTE = np.vstack([CITYSCAPES_PALETTE, np.zeros((256 - len(CITYSCAPES_PALETTE), 3), np.uint8)])


@dataclass(frozen=True)
class RecordConfig:
    minutes: float = 10.0  # length of each drive
    image_rate: float = 2.0  # camera frames per second (must divide the 20 Hz control rate)
    compressed: bool = True  # sensor_msgs/CompressedImage (image_transport), else raw Image as the bridge
    rgb_format: Literal["jpeg", "png"] = "jpeg"  # RGB encoding of compressed images
    storage: Literal["ros1", "mcap"] = "ros1"  # ros1 (.bag file) or mcap (ROS 2 bag folder)
    world: WorldConfig = field(default_factory=WorldConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    rider: RiderConfig = field(default_factory=RiderConfig)
    walking: WalkerConfig = field(default_factory=WalkerConfig)
    topics: Topics = field(default_factory=Topics)

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {"minutes": (0.01, 1440.0), "image_rate": (0.1, 20.0)}

    def __post_init__(self) -> None:
        in_ranges(self)
        if self.rgb_format not in ("jpeg", "png") or self.storage not in ("ros1", "mcap"):
            raise ConfigError("rgb_format is jpeg or png; storage is ros1 or mcap")
        ticks = 1.0 / (self.image_rate * self.rider.dt)
        if abs(ticks - round(ticks)) > 1e-6:
            raise ConfigError("image_rate must divide the 20 Hz control rate")


def camera_in_vehicle(cam: CameraConfig) -> np.ndarray:
    """4 x 4 pose of the optical frame in the vehicle frame (x forward, y left, z up)."""
    R, t = look_at([cam.forward_offset, 0.0, cam.mount_height], 0.0, np.radians(cam.pitch_deg))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def vehicle_in_world(state: VehicleState) -> np.ndarray:
    c, s = np.cos(state.yaw), np.sin(state.yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = state.x, state.y
    return T


class _BagWriter:
    """A thin layer over rosbags' ROS 1 and ROS 2 writers."""

    def __init__(self, path: Path, storage: str) -> None:
        self.writer: Any
        self.ros2 = storage == "mcap"
        self.store = typestore(self.ros2)
        if self.ros2:
            from rosbags.rosbag2 import StoragePlugin, Writer

            self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        else:
            from rosbags.rosbag1 import Writer as Writer1

            self.writer = Writer1(path)
        self.writer.open()
        self.conns: dict[str, Any] = {}

    def add(self, topic: str, msgtype: str) -> None:
        self.conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        conn = self.conns[topic]
        ser = self.store.serialize_cdr if self.ros2 else self.store.serialize_ros1
        self.writer.write(conn, stamp_ns, ser(msg, conn.msgtype))

    def close(self) -> None:
        self.writer.close()


class _Messages:
    """Builds the bridge's messages from simulator state."""

    def __init__(self, store: Any, cfg: RecordConfig, ros2: bool) -> None:
        self.t = store.types
        self.cfg, self.ros2 = cfg, ros2
        self.seq = 0

    def header(self, ns: int, frame: str) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if self.ros2:
            return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
        self.seq += 1
        return self.t["std_msgs/msg/Header"](seq=self.seq, stamp=stamp, frame_id=frame)

    def _pose(self, T: np.ndarray) -> tuple[Any, Any]:
        q = matrix_to_quaternion(T[:3, :3])
        pos = self.t["geometry_msgs/msg/Vector3"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3]))
        return pos, self.t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])

    def odometry(self, ns: int, st: VehicleState) -> Any:
        t, top = self.t, self.cfg.topics
        q = yaw_quaternion(st.yaw)
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=st.x, y=st.y, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        twist = t["geometry_msgs/msg/Twist"](
            linear=t["geometry_msgs/msg/Vector3"](x=st.v, y=0.0, z=0.0),
            angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=st.omega),
        )
        cov = np.zeros(36)
        return t["nav_msgs/msg/Odometry"](
            header=self.header(ns, top.map_frame),
            child_frame_id=top.vehicle_frame,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov),
        )

    def tf(self, ns: int, vehicle: np.ndarray, camera: np.ndarray) -> Any:
        t, top = self.t, self.cfg.topics
        out = []
        for parent, child, T in (
            (top.map_frame, top.vehicle_frame, vehicle),
            (top.vehicle_frame, top.camera_frame, camera),
        ):
            pos, rot = self._pose(T)
            out.append(
                t["geometry_msgs/msg/TransformStamped"](
                    header=self.header(ns, parent),
                    child_frame_id=child,
                    transform=t["geometry_msgs/msg/Transform"](translation=pos, rotation=rot),
                )
            )
        return t["tf2_msgs/msg/TFMessage"](transforms=out)

    def camera_info(self, ns: int) -> Any:
        cam, t = self.cfg.camera, self.t
        K = cam.K
        P = np.zeros(12)
        P[[0, 2, 5, 6, 10]] = K[0, 0], K[0, 2], K[1, 1], K[1, 2], 1.0
        keys = ("d", "k", "r", "p") if self.ros2 else ("D", "K", "R", "P")
        vals = (np.zeros(5), K.ravel(), np.eye(3).ravel(), P)
        return t["sensor_msgs/msg/CameraInfo"](
            header=self.header(ns, self.cfg.topics.camera_frame),
            height=cam.height,
            width=cam.width,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
            **dict(zip(keys, vals, strict=True)),
        )

    def compressed(self, ns: int, fmt: str, data: bytes) -> Any:
        return self.t["sensor_msgs/msg/CompressedImage"](
            header=self.header(ns, self.cfg.topics.camera_frame),
            format=fmt,
            data=np.frombuffer(data, dtype=np.uint8),
        )

    def raw(self, ns: int, array: np.ndarray, encoding: str) -> Any:
        h, w = array.shape[:2]
        data = np.ascontiguousarray(array).view(np.uint8).ravel()
        return self.t["sensor_msgs/msg/Image"](
            header=self.header(ns, self.cfg.topics.camera_frame),
            height=h,
            width=w,
            encoding=encoding,
            is_bigendian=0,
            step=data.size // h,
            data=data,
        )


class BagRecorder:
    """Writes one drive: ``tick`` per control step, ``frame`` per camera frame, then
    ``finish`` (renames the temporary bag into place) or ``abort`` (removes it)."""

    def __init__(self, path: str | Path, cfg: RecordConfig) -> None:
        self.path = Path(path)
        self.cfg = cfg
        # A temporary named in the folder's manifest; a ROS 2 bag (a folder whose data file
        # rosbags names after it) is written as <temporary>/<its own name>.
        self.holder = temporary_for(self.path)
        if cfg.storage == "mcap":
            self.holder.mkdir()
            self.tmp = self.holder / self.path.name
        else:
            self.tmp = self.holder
        self.w = _BagWriter(self.tmp, cfg.storage)
        self.msgs = _Messages(self.w.store, cfg, self.w.ros2)
        top = cfg.topics
        suffix = ("/compressed", "/compressed", "/compressedDepth") if cfg.compressed else ("",) * 3
        self.rgb_t, self.sem_t, self.dep_t = (
            t + x for t, x in zip((top.rgb, top.semantic, top.depth), suffix, strict=True)
        )
        self.w.add(top.odometry, "nav_msgs/msg/Odometry")
        self.w.add(top.tf, "tf2_msgs/msg/TFMessage")
        self.w.add(top.camera_info, "sensor_msgs/msg/CameraInfo")
        img_type = "sensor_msgs/msg/CompressedImage" if cfg.compressed else "sensor_msgs/msg/Image"
        for topic in (self.rgb_t, self.sem_t, self.dep_t):
            self.w.add(topic, img_type)
        self.cam_T = camera_in_vehicle(cfg.camera)
        self.images = 0

    def tick(self, ns: int, state: VehicleState) -> np.ndarray:
        """Odometry and /tf at ``ns``; returns the camera's pose in the world (4 x 4)."""
        veh_T = vehicle_in_world(state)
        self.w.write(self.cfg.topics.odometry, ns, self.msgs.odometry(ns, state))
        self.w.write(self.cfg.topics.tf, ns, self.msgs.tf(ns, veh_T, self.cam_T))
        return veh_T @ self.cam_T

    def frame(self, ns: int, rgb: np.ndarray, colours: np.ndarray, depth: np.ndarray) -> None:
        """Camera info, RGB (H, W, 3), label colours (H, W, 3) and depth (H, W) metres."""
        w, m = self.w, self.msgs
        w.write(self.cfg.topics.camera_info, ns, m.camera_info(ns))
        if self.cfg.compressed:
            w.write(self.rgb_t, ns, m.compressed(ns, *encode_compressed(rgb, self.cfg.rgb_format)))
            w.write(self.sem_t, ns, m.compressed(ns, *encode_compressed(colours, "png")))
            w.write(self.dep_t, ns, m.compressed(ns, *encode_compressed_depth(depth)))
        else:
            alpha = np.full(rgb.shape[:2] + (1,), 255, np.uint8)
            w.write(self.rgb_t, ns, m.raw(ns, np.concatenate([rgb[..., ::-1], alpha], 2), "bgra8"))
            w.write(self.sem_t, ns, m.raw(ns, np.concatenate([colours[..., ::-1], alpha], 2), "bgra8"))
            w.write(self.dep_t, ns, m.raw(ns, depth.astype(np.float32), "32FC1"))
        self.images += 1

    def finish(self) -> None:
        self.w.close()
        commit(self.tmp, self.path)  # replaces an earlier bag of intentnav's, never a user's
        if self.holder != self.tmp:
            discard(self.holder)

    def abort(self) -> None:
        self.w.close()
        discard(self.holder)


def record_bag(
    path: str | Path,
    cfg: RecordConfig,
    seed: int,
    world: World | None = None,
    progress: Callable[[int], object] | None = None,
) -> dict[str, Any]:
    """Simulate one drive and write it to ``path`` (a .bag file, or a folder for mcap).

    ``progress(n)`` is called with the number of images rendered since the last call.
    Returns a summary: duration, odometry and image counts, distance driven.
    """
    world = world or build_world(cfg.world)
    rc = cfg.rider
    walkers = Walkers(world, cfg.walking, np.random.default_rng([seed, 2]), (rc.detour, rc.detour_length, DETOUR_FULL))
    rider = Rider(world, rc, np.random.default_rng(seed), walkers)
    rec = BagRecorder(path, cfg)
    ticks = int(round(cfg.minutes * 60 / cfg.rider.dt))
    every = int(round(1.0 / (cfg.image_rate * cfg.rider.dt)))
    dt_ns = int(round(cfg.rider.dt * 1e9))
    dist, pending = 0.0, 0
    try:
        state = rider.state
        for k in range(ticks):
            ns = START_NS + k * dt_ns
            cam = rec.tick(ns, state)
            if k % every == 0:
                f = render(walkers.drawn_into(world), cam[:3, :3], cam[:3, 3], cfg.camera)
                rec.frame(ns, f.rgb, PALETTE[f.label], f.depth)
                pending += 1
                if progress is not None and pending >= 20:
                    progress(pending)
                    pending = 0
            prev = state
            state = rider.step()
            dist += float(np.hypot(state.x - prev.x, state.y - prev.y))
        rec.finish()
    except BaseException:
        rec.abort()
        raise
    if progress is not None and pending:
        progress(pending)
    return {
        "bag": str(path),
        "seconds": ticks * cfg.rider.dt,
        "odometry": ticks,
        "images": rec.images,
        "distance_m": dist,
        "blocked_steps": rider.blocked_steps,
        "walkers": len(walkers),
    }
