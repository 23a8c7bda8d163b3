"""Reading ROS bags (ROS 1 or ROS 2, through rosbags' AnyReader) with CARLA-bridge-like topics
(names configurable, see ``intentnav.data.rosmsgs.Topics``): odometry, images, camera info and
the camera's pose from /tf (map -> vehicle -> camera, nearest transform) at each image."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.data.rosmsgs import Topics, quaternion_to_matrix
from intentnav.errors import DataError, one_line


@dataclass
class BagContents:
    """What one bag holds, decoded as far as the dataset needs.

    odom_t (T,) s, odom_xy (T, 2) metres in the map frame, odom_yaw (T,) radians (NaN where
    the odometry's orientation is not a rotation: some publishers leave it zero); images:
    time (I,) s, rgb bytes and formats, labels (or None); camera K (3, 3), width, height; camera poses at the image
    times: cam_R (I, 3, 3), cam_t (I, 3).
    """

    path: str
    odom_t: np.ndarray
    odom_xy: np.ndarray
    odom_yaw: np.ndarray
    image_t: np.ndarray
    rgb: list[bytes]
    rgb_format: list[str]
    label: list[bytes] | None
    label_format: list[str] | None
    K: np.ndarray
    width: int
    height: int
    cam_R: np.ndarray
    cam_t: np.ndarray
    skipped: dict[str, int]


def is_bag(path: Path) -> bool:
    """A ROS 1 bag file, or a ROS 2 bag folder (it holds ``metadata.yaml``)."""
    return (path.is_file() and path.suffix == ".bag") or (path / "metadata.yaml").is_file()


def find_bags(paths: list[Path]) -> list[Path]:
    """The bags named by ``paths``, in order: a bag (file or ROS 2 folder) is itself; any
    other folder contributes the bags directly inside it, sorted by name."""
    bags: list[Path] = []
    for p in map(Path, paths):
        if is_bag(p) or p.is_file():
            bags.append(p)
        elif p.is_dir():
            found = sorted(q for q in p.iterdir() if is_bag(q))
            if not found:
                raise DataError(f"{p}: no .bag files or ROS 2 bag folders inside")
            bags += found
        else:
            raise DataError(f"{p}: no such bag or folder")
    return bags


def quaternion_yaw(q: np.ndarray) -> np.ndarray:
    """(T, 4) quaternions (x, y, z, w) -> (T,) yaw in radians, counter-clockwise about +z from
    +x; NaN where a quaternion is zero or not finite."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    with np.errstate(over="ignore", invalid="ignore"):  # a broken bag's huge values: NaN, no warning
        n2 = x * x + y * y + z * z + w * w
        ok = np.isfinite(n2) & (n2 > 1e-18)
        yaw = np.arctan2(2 * (w * z + x * y), n2 - 2 * (y * y + z * z))  # unnormalised: n2 for 1
    return np.where(ok, yaw, np.nan)


def nearest(sorted_times: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Index of the nearest entry of ``sorted_times`` (ascending, non-empty) for each query
    time; ties go to the earlier entry."""
    j = np.clip(np.searchsorted(sorted_times, query), 0, len(sorted_times) - 1)
    prev = np.maximum(j - 1, 0)
    return np.where(np.abs(sorted_times[prev] - query) <= np.abs(sorted_times[j] - query), prev, j)


def message_stamp(msg: Any) -> float:
    s = msg.header.stamp
    return s.sec + s.nanosec * 1e-9


def image_bytes(msg: Any, msgtype: str) -> tuple[bytes, str]:
    if msgtype.endswith("CompressedImage"):
        return bytes(msg.data), str(msg.format)
    return bytes(msg.data), f"raw:{msg.encoding}:{msg.height}:{msg.width}"


def _transform(tr: Any) -> np.ndarray:
    T = np.eye(4)
    r, p = tr.rotation, tr.translation
    T[:3, :3] = quaternion_to_matrix(r.x, r.y, r.z, r.w)
    T[:3, 3] = p.x, p.y, p.z
    return T


def read_bag(path: str | Path, topics: Topics = Topics()) -> BagContents:
    """Read one bag. Raises DataError naming the bag and topic on a missing topic, a corrupt
    file, an empty bag or a bag with no usable odometry; out-of-order or duplicated
    timestamps are sorted and counted as skips."""
    from rosbags.highlevel import AnyReader

    from intentnav.data.rosmsgs import typestore

    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such bag")
    wanted = {
        "odometry": [topics.odometry],
        "rgb": [topics.rgb + "/compressed", topics.rgb],
        "camera_info": [topics.camera_info],
        "tf": [topics.tf],
        "semantic": [topics.semantic + "/compressed", topics.semantic],
    }
    skipped = {"odometry_duplicates": 0, "image_duplicates": 0, "out_of_order": 0}
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            present = {c.topic: c for c in reader.connections}
            chosen: dict[str, Any] = {}
            for key, names in wanted.items():
                conn = next((present[n] for n in names if n in present), None)
                if conn is None and key != "semantic":
                    raise DataError(
                        f"{path}: no topic {' or '.join(names)} (topics: {', '.join(sorted(present)) or 'none'})"
                    )
                if conn is not None:
                    chosen[key] = conn
            by_conn = {id(c): k for k, c in chosen.items()}
            odom, imgs, labels, tfs = [], [], [], []
            info: Any = None
            for conn, _, raw in reader.messages(connections=list(chosen.values())):
                key = by_conn[id(conn)]
                msg: Any = reader.deserialize(raw, conn.msgtype)
                if key == "odometry":
                    p, q = msg.pose.pose.position, msg.pose.pose.orientation
                    odom.append((message_stamp(msg), p.x, p.y, q.x, q.y, q.z, q.w))
                elif key == "rgb":
                    imgs.append((message_stamp(msg), *image_bytes(msg, conn.msgtype)))
                elif key == "semantic":
                    labels.append((message_stamp(msg), *image_bytes(msg, conn.msgtype)))
                elif key == "camera_info" and info is None:
                    info = msg
                elif key == "tf":
                    for tr in msg.transforms:
                        tfs.append((message_stamp(tr), tr.header.frame_id, tr.child_frame_id, tr.transform))
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - rosbags raises many classes for broken files
        raise DataError(f"{path}: cannot read the bag ({exc.__class__.__name__}: {one_line(str(exc))})") from exc
    if not odom:
        raise DataError(f"{path}: topic {topics.odometry} has no messages (empty bag?)")
    if not imgs:
        raise DataError(f"{path}: topic {chosen['rgb'].topic} has no images")
    if info is None:
        raise DataError(f"{path}: topic {topics.camera_info} has no messages")
    od = np.asarray(odom, dtype=np.float64)
    if not np.isfinite(od[:, :3]).all():
        raise DataError(f"{path}: topic {topics.odometry} has non-finite positions")
    skipped["out_of_order"] += int((np.diff(od[:, 0]) < 0).sum())
    od = od[np.argsort(od[:, 0], kind="stable")]
    keep = np.r_[True, np.diff(od[:, 0]) > 0]
    skipped["odometry_duplicates"] = int((~keep).sum())
    od = od[keep]

    def sort_unique(items: list[tuple[float, bytes, str]]) -> list[tuple[float, bytes, str]]:
        items = sorted(items, key=lambda it: it[0])
        out = [it for i, it in enumerate(items) if i == 0 or it[0] > items[i - 1][0]]
        skipped["image_duplicates"] += len(items) - len(out)
        return out

    imgs = sort_unique(imgs)
    labels = sort_unique(labels) if labels else []
    image_t = np.array([it[0] for it in imgs])
    lab_bytes = lab_fmt = None
    if labels:
        lt = np.array([it[0] for it in labels])
        j = nearest(lt, image_t)
        lab_bytes = [labels[i][1] for i in j]
        lab_fmt = [labels[i][2] for i in j]
    K = np.asarray(getattr(info, "K", getattr(info, "k", None)), dtype=np.float64).reshape(3, 3)
    cam_R, cam_t = _camera_poses(path, tfs, topics, image_t)
    return BagContents(
        path=str(path),
        odom_t=od[:, 0],
        odom_xy=od[:, 1:3],
        odom_yaw=quaternion_yaw(od[:, 3:7]),
        image_t=image_t,
        rgb=[it[1] for it in imgs],
        rgb_format=[it[2] for it in imgs],
        label=lab_bytes,
        label_format=lab_fmt,
        K=K,
        width=int(info.width),
        height=int(info.height),
        cam_R=cam_R,
        cam_t=cam_t,
        skipped=skipped,
    )


def _camera_poses(
    path: Path, tfs: list[tuple[float, str, str, Any]], topics: Topics, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-in-map poses at ``times``: nearest map->vehicle transform, composed with the
    (latest) vehicle->camera transform."""

    def link(parent: str, child: str) -> list[tuple[float, Any]]:
        return [(t, tr) for t, p, c, tr in tfs if p.lstrip("/") == parent and c.lstrip("/") == child]

    veh = link(topics.map_frame, topics.vehicle_frame)
    cam = [tr for _, tr in link(topics.vehicle_frame, topics.camera_frame)]
    if not veh or not cam:
        missing = (
            f"{topics.map_frame} -> {topics.vehicle_frame}"
            if not veh
            else (f"{topics.vehicle_frame} -> {topics.camera_frame}")
        )
        raise DataError(f"{path}: topic {topics.tf} has no transform {missing}")
    vt = np.array([t for t, _ in veh])
    order = np.argsort(vt, kind="stable")
    vt = vt[order]
    j = nearest(vt, times)
    T_vc = _transform(cam[-1])
    poses = np.stack([_transform(veh[order[i]][1]) @ T_vc for i in j])
    return poses[:, :3, :3], poses[:, :3, 3]
