"""``intentnav ros2``: the streaming estimator as a ROS 2 node (extra ``[ros2]``: rclpy and
the standard message packages from PyPI).

Inputs (best effort, as sensors publish): nav_msgs/Odometry (the vehicle in the world
frame; depth 100, so that no pose is lost while a frame is segmented), sensor_msgs/Image and
sensor_msgs/CompressedImage (``<image_topic>`` and ``<image_topic>/compressed``; whichever
arrives), sensor_msgs/CameraInfo (depth 1: only the newest frame is worth segmenting). There
is no /tf: the camera's mounting on the vehicle is the ``mount`` parameter (x y z roll pitch
yaw of the camera body, metres and radians, REP 103; or 16 numbers, the row-major 4 x 4 pose
of the optical frame in the vehicle frame).

Outputs (reliable, depth 10), stamped with the estimate's time (the newest odometry stamp)
in the odometry's frame:
- ``<prefix>/intentions`` visualization_msgs/MarkerArray: a DELETEALL, then one LINE_STRIP
  per intention (from the current position through its N waypoints), yellow (least likely
  of the k) to red (most likely) — what RViz and Foxglove draw;
- ``<prefix>/path`` nav_msgs/Path: the most likely intention, pose i stamped at (i + 1) dt;
- ``<prefix>/status`` std_msgs/String, JSON: ready, reason, stamp, image_stamp, accepted,
  proposals, acceptance_rate, latency_ms (frame arrival to result), compute_ms, image_age_s,
  problems (counts of dropped or inconsistent inputs), received (messages per input).
Intentions are published only from consistent data (``IntentStream``); otherwise only the
status says why. A bad message is logged in one line and the node goes on.

Traffic stays on this machine unless the environment says otherwise: ``ROS_LOCALHOST_ONLY``
and ``ROS_AUTOMATIC_DISCOVERY_RANGE`` default to 1 and LOCALHOST (set them to reach other
hosts).
"""

from __future__ import annotations

import dataclasses
import json
import os
import threading
from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from intentnav.errors import ConfigError, one_line
from intentnav.geometry.camera import mount_from
from intentnav.online.stream import IntentStream, OnlineEstimate

if TYPE_CHECKING:
    from rclpy.node import Node

    from intentnav.data.bags.live import StreamMessage


def loopback_only() -> None:
    """Keep ROS 2 discovery on loopback unless the user chose otherwise."""
    os.environ.setdefault("ROS_LOCALHOST_ONLY", "1")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def require_rclpy() -> None:
    try:
        import rclpy  # noqa: F401
        import visualization_msgs.msg  # noqa: F401
    except ImportError as exc:
        raise ConfigError(f"ROS 2 is not installed ({exc.name} missing): pip install 'intentnav[ros2]'") from exc


@dataclass(frozen=True)
class NodeConfig:
    odometry_topic: str = "/carla/ego_vehicle/odometry"  # nav_msgs/Odometry of the vehicle
    image_topic: str = "/carla/ego_vehicle/rgb_front/image"  # sensor_msgs/Image (and <topic>/compressed)
    camera_info_topic: str = "/carla/ego_vehicle/rgb_front/camera_info"  # sensor_msgs/CameraInfo
    prefix: str = "/intentnav"  # outputs: <prefix>/intentions, <prefix>/path, <prefix>/status
    rate: float = 0.0  # estimates per second (Hz); 0: one per segmented camera frame
    line_width: float = 0.05  # marker line width, metres


class IntentNode:
    """The node around an ``IntentStream`` (see the module docstring). ``node`` is the
    rclpy Node; spin it with any executor."""

    def __init__(self, stream: IntentStream, cfg: NodeConfig = NodeConfig(), name: str = "intentnav") -> None:
        from geometry_msgs.msg import PoseStamped  # noqa: F401 - fail early if missing
        from nav_msgs.msg import Odometry, Path
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, CompressedImage, Image
        from std_msgs.msg import String
        from visualization_msgs.msg import MarkerArray

        self.node: Node = Node(name)
        cfg, mount = self._parameters(cfg, stream.mount)
        stream.mount = mount
        self.stream, self.cfg = stream, cfg
        sensor = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1)
        # Callbacks run one at a time: while a frame is segmented, a depth-1 reader would keep
        # only the newest pose, thinning the history (and hiding bad poses from the counts).
        odometry = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=100)
        n = self.node
        n.create_subscription(Odometry, cfg.odometry_topic, self._guard(self._odometry), odometry)
        n.create_subscription(Image, cfg.image_topic, self._guard(self._image), sensor)
        n.create_subscription(CompressedImage, cfg.image_topic + "/compressed", self._guard(self._compressed), sensor)
        n.create_subscription(CameraInfo, cfg.camera_info_topic, self._guard(self._camera_info), sensor)
        self.markers = n.create_publisher(MarkerArray, cfg.prefix + "/intentions", 10)
        self.path = n.create_publisher(Path, cfg.prefix + "/path", 10)
        self.status = n.create_publisher(String, cfg.prefix + "/status", 10)
        self.frame_id = "map"
        self.published = 0
        self.received: Counter[str] = Counter()
        self._publish_lock = threading.Lock()
        if cfg.rate > 0:
            n.create_timer(1.0 / cfg.rate, self._guard(lambda: self.publish(self.stream.estimate())))
        else:
            stream.on_frame = self._guard(lambda: self.publish(self.stream.estimate()))

    def _parameters(self, cfg: NodeConfig, mount: np.ndarray) -> tuple[NodeConfig, np.ndarray]:
        """NodeConfig's fields and ``mount`` as ROS parameters (defaults: the given values),
        so that ``--ros-args -p rate:=5 -p mount:="[...]"`` overrides them."""
        from rcl_interfaces.msg import ParameterDescriptor

        loose = ParameterDescriptor(dynamic_typing=True)
        values = {}
        for f in dataclasses.fields(NodeConfig):
            values[f.name] = self.node.declare_parameter(f.name, getattr(cfg, f.name), loose).value
        values["rate"] = float(values["rate"])
        values["line_width"] = float(values["line_width"])
        m: list[float] = self.node.declare_parameter("mount", [float(v) for v in mount.ravel()], loose).value
        return NodeConfig(**values), mount_from([float(v) for v in m])

    def _guard(self, fn: Any) -> Any:
        """Run a callback; any failure is one log line, never the node's end."""

        def run(*args: Any) -> None:
            try:
                fn(*args)
            except Exception as exc:  # noqa: BLE001 - a bad message must not kill the node
                self.node.get_logger().warning(f"{exc.__class__.__name__}: {one_line(str(exc))}")

        return run

    @staticmethod
    def _stamp(msg: Any) -> float:
        return float(msg.header.stamp.sec) + float(msg.header.stamp.nanosec) * 1e-9

    def _fed(self, feed: Any, *args: Any) -> None:
        """Feed the stream; a dropped input or a reset is one warning line."""
        before = self.stream.problems.total()
        self.received[feed.__name__] += 1
        feed(*args)
        if self.stream.problems.total() != before:
            self.node.get_logger().warning(self.stream.last_problem)

    def _odometry(self, msg: Any) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        if msg.header.frame_id:
            self.frame_id = msg.header.frame_id
        position, orientation = np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w])
        self._fed(self.stream.add_pose, self._stamp(msg), position, orientation)

    def _image(self, msg: Any) -> None:
        fmt = f"raw:{msg.encoding}:{msg.height}:{msg.width}"
        self._fed(self.stream.add_encoded_image, self._stamp(msg), bytes(msg.data), fmt)

    def _compressed(self, msg: Any) -> None:
        self._fed(self.stream.add_encoded_image, self._stamp(msg), bytes(msg.data), str(msg.format))

    def _camera_info(self, msg: Any) -> None:
        self._fed(self.stream.set_camera_info, np.asarray(msg.k), msg.width, msg.height)

    def publish(self, est: OnlineEstimate) -> None:
        """Status always; intentions and path only for a ready estimate."""
        from std_msgs.msg import String

        status = {
            "ready": est.ready,
            "reason": est.reason,
            "stamp": est.stamp if est.ready else None,
            "image_stamp": est.image_stamp if est.ready else None,
            "accepted": est.accepted,
            "proposals": est.proposals,
            "acceptance_rate": est.acceptance_rate if est.ready else None,
            "latency_ms": est.latency * 1e3 if est.ready else None,
            "compute_ms": est.compute * 1e3 if est.ready else None,
            "image_age_s": est.image_age if est.ready else None,
            "problems": dict(self.stream.problems),
            "received": dict(self.received),
        }
        with self._publish_lock:
            if est.ready:
                self.markers.publish(self.marker_array(est))
                self.path.publish(self.best_path(est))
                self.published += 1
            self.status.publish(String(data=json.dumps(status)))

    def _header(self, stamp: float) -> Any:
        return header(stamp, self.frame_id)

    def marker_array(self, est: OnlineEstimate) -> Any:
        from geometry_msgs.msg import Point
        from std_msgs.msg import ColorRGBA
        from visualization_msgs.msg import Marker, MarkerArray

        header = self._header(est.stamp)
        out = [Marker(header=header, ns="intentions", id=0, action=Marker.DELETEALL)]
        lik = est.likelihood
        span = float(lik.max() - lik.min())
        current = est.past[-1]
        for i, traj in enumerate(est.trajectories):
            w = (lik[i] - lik.min()) / span if span > 0 else 1.0
            m = Marker(header=header, ns="intentions", id=i + 1, type=Marker.LINE_STRIP, action=Marker.ADD)
            m.pose.orientation.w = 1.0
            m.scale.x = self.cfg.line_width
            m.color = ColorRGBA(r=1.0, g=float(0.9 * (1 - w)), b=0.0, a=0.9)
            pts = np.concatenate([current[None], traj])
            m.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in pts]
            out.append(m)
        return MarkerArray(markers=out)

    def best_path(self, est: OnlineEstimate) -> Any:
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path

        best = est.trajectories[int(np.argmax(est.likelihood))]
        poses = []
        for i, (x, y) in enumerate(best):
            ps = PoseStamped(header=self._header(est.stamp + (i + 1) * self.stream.cfg.dt))
            ps.pose.position.x, ps.pose.position.y = float(x), float(y)
            ps.pose.orientation.w = 1.0
            poses.append(ps)
        return Path(header=self._header(est.stamp), poses=poses)


def header(stamp: float, frame_id: str = "") -> Any:
    """A std_msgs/Header at ``stamp`` seconds."""
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    sec = int(np.floor(stamp))
    return Header(stamp=Time(sec=sec, nanosec=min(int(round((stamp - sec) * 1e9)), 999_999_999)), frame_id=frame_id)


class BagPlayer:
    """Publishes a bag's messages (``data.bags.live.stream_bag``) on ``node`` as the CARLA bridge
    would, on the topics of ``cfg``: what the node's test and the online benchmark feed it."""

    def __init__(self, node: Node, cfg: NodeConfig = NodeConfig(), map_frame: str = "map") -> None:
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import CameraInfo, CompressedImage, Image

        self.map_frame = map_frame
        self.odometry = node.create_publisher(Odometry, cfg.odometry_topic, 10)
        self.raw = node.create_publisher(Image, cfg.image_topic, 10)
        self.compressed = node.create_publisher(CompressedImage, cfg.image_topic + "/compressed", 10)
        self.camera_info = node.create_publisher(CameraInfo, cfg.camera_info_topic, 10)

    def subscribed(self) -> bool:
        """Whether a node listens to the odometry and the camera info."""
        return bool(self.odometry.get_subscription_count() and self.camera_info.get_subscription_count())

    def publish(self, msg: StreamMessage, position: np.ndarray | None = None) -> None:
        """One message; ``position`` replaces a pose's (to inject faults)."""
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import CameraInfo, CompressedImage, Image

        if msg.kind == "pose":
            assert msg.position is not None and msg.orientation is not None
            o = Odometry(header=header(msg.stamp, self.map_frame), child_frame_id="ego_vehicle")
            p, q = o.pose.pose.position, o.pose.pose.orientation
            p.x, p.y, p.z = (float(v) for v in (msg.position if position is None else position))
            q.x, q.y, q.z, q.w = (float(v) for v in msg.orientation)
            self.odometry.publish(o)
        elif msg.kind == "image" and msg.format.startswith("raw:"):
            _, enc, h, w = msg.format.split(":")
            step = len(msg.data) // max(int(h), 1)
            im = Image(header=header(msg.stamp), encoding=enc, height=int(h), width=int(w), step=step, data=msg.data)
            self.raw.publish(im)
        elif msg.kind == "image":
            self.compressed.publish(CompressedImage(header=header(msg.stamp), format=msg.format, data=msg.data))
        else:
            assert msg.K is not None
            k = [float(v) for v in msg.K.ravel()]
            self.camera_info.publish(CameraInfo(header=header(msg.stamp), width=msg.width, height=msg.height, k=k))


def spin(stream: IntentStream, cfg: NodeConfig, ros_args: list[str] | None = None) -> None:
    """Run the node until Ctrl-C or SIGTERM (rclpy's own handlers)."""
    loopback_only()
    require_rclpy()
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=["intentnav", *(ros_args or [])])
    node = IntentNode(stream, cfg)
    node.node.get_logger().info(
        f"intentnav: {cfg.odometry_topic}, {cfg.image_topic}[/compressed], {cfg.camera_info_topic} -> "
        f"{cfg.prefix}/intentions, {cfg.prefix}/path, {cfg.prefix}/status"
    )
    try:
        rclpy.spin(node.node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stream.close()
        node.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
