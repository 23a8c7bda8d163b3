"""A bag as a live stream delivers it: odometry, images and camera info in recording order
(``stream_bag``), for the online estimator and the bag feeder."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.data.bags.read import image_bytes, message_stamp
from intentnav.data.rosmsgs import Topics
from intentnav.errors import DataError, one_line


@dataclass(frozen=True)
class StreamMessage:
    """One message of a bag as a live stream delivers it (``stream_bag``).

    kind: "pose" (odometry), "image" or "camera_info"; stamp: header time, s; log_time:
    when the bag recorded it, s. pose: position (3,) metres and orientation (x, y, z, w) of
    the vehicle in the map frame. image: the bytes and format as carried (decode with
    ``decode_image``). camera_info: K (3, 3), width, height.
    """

    kind: str
    stamp: float
    log_time: float
    position: np.ndarray | None = None
    orientation: np.ndarray | None = None
    data: bytes = b""
    format: str = ""
    K: np.ndarray | None = None
    width: int = 0
    height: int = 0


def stream_bag(path: str | Path, topics: Topics = Topics()) -> Iterator[StreamMessage]:
    """A bag's odometry, RGB images and camera info in recording order, as a robot would
    receive them; nothing else is read (no /tf: the camera's mounting is known to the
    consumer). Raises DataError naming the bag on a missing topic or a broken file."""
    from rosbags.highlevel import AnyReader

    from intentnav.data.rosmsgs import typestore

    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such bag")
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            present = {c.topic: c for c in reader.connections}
            chosen = {}
            for key, names in (
                ("pose", [topics.odometry]),
                ("image", [topics.rgb + "/compressed", topics.rgb]),
                ("camera_info", [topics.camera_info]),
            ):
                conn = next((present[n] for n in names if n in present), None)
                if conn is None:
                    raise DataError(
                        f"{path}: no topic {' or '.join(names)} (topics: {', '.join(sorted(present)) or 'none'})"
                    )
                chosen[id(conn)] = key
            wanted = [c for c in reader.connections if id(c) in chosen]
            for conn, log_ns, raw in reader.messages(connections=wanted):
                key = chosen[id(conn)]
                msg: Any = reader.deserialize(raw, conn.msgtype)
                stamp, log_time = message_stamp(msg), log_ns * 1e-9
                if key == "pose":
                    p, q = msg.pose.pose.position, msg.pose.pose.orientation
                    yield StreamMessage(key, stamp, log_time, np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w]))
                elif key == "image":
                    data, fmt = image_bytes(msg, conn.msgtype)
                    yield StreamMessage(key, stamp, log_time, data=data, format=fmt)
                else:
                    K = np.asarray(getattr(msg, "K", getattr(msg, "k", None)), dtype=np.float64).reshape(3, 3)
                    yield StreamMessage(key, stamp, log_time, K=K, width=int(msg.width), height=int(msg.height))
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - rosbags raises many classes for broken files
        raise DataError(f"{path}: cannot read the bag ({exc.__class__.__name__}: {one_line(str(exc))})") from exc
