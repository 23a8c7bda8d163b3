"""ROS bags (ROS 1 or ROS 2, through rosbags' AnyReader) -> training windows with images.

``build_dataset`` reads any set of bags with CARLA-bridge-like topics (names configurable,
see ``intentnav.data.rosmsgs.Topics``), splits them by bag (default 4/1/1: train, val, test
in the order given), resamples each bag's odometry at ``dt`` (0.5 s; gaps longer than a step
split the track), cuts windows of M past and N future positions, pairs each window with the
image nearest its current time (within ``tolerance``; windows without one are counted and
dropped) and the camera pose at that time (from /tf: map -> vehicle -> camera, nearest
transform), and writes a cache folder:

    <cache>/meta.json            configuration, bags per split, counts, skips
    <cache>/<split>.npz          per window: past (W, M, 2), future (W, N, 2) metres, map frame;
                                 time (W,) s; bag (W,) int; image (W,) index into the images;
                                 K (W, 3, 3); cam_R (W, 3, 3) camera-to-map rotation of the
                                 optical frame; cam_t (W, 3) its position, metres;
                                 width, height; and the images as the bags carry them:
                                 rgb_data (uint8 bytes, concatenated), rgb_offsets (I + 1,),
                                 rgb_format (I,) strings; label_* likewise when the bags have
                                 semantic images (Cityscapes colours)

Images stay compressed (decode with ``BagDataset.image``), so the cache is about the size of
the bags and training never re-reads them. The folder is written under a temporary name
and renamed at the end; it holds intentnav's ownership marker (``intentnav.io``), and only
such a folder is ever replaced.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from intentnav.checks import in_ranges
from intentnav.data.rosmsgs import Topics, decode_image, quaternion_to_matrix
from intentnav.data.statistics import difficulty
from intentnav.data.tracks import KINEMATICS_FEATURES, Track, odometry_kinematics, resample, sliding_windows
from intentnav.data.windows import SPLITS, SceneInputs, WindowSet, require_nonempty
from intentnav.errors import DataError, one_line
from intentnav.geometry.camera import Camera
from intentnav.io import (
    atomic_path,
    claim_folder,
    commit,
    discard,
    file_digest,
    is_owned,
    refuse_inputs_inside,
    temporary_for,
    write_json,
)
from intentnav.io.arrays import load_npy, load_npz

CACHE_VERSION = 2  # 2: the vehicle's odometry kinematics per window
REQUIRED_ARRAYS = frozenset(
    ("past", "future", "time", "bag", "image", "kinematics", "K", "cam_R", "cam_t", "width", "height")
    + ("rgb_data", "rgb_offsets", "rgb_format")
)


@dataclass(frozen=True)
class BuildConfig:
    obs_len: int = 8  # observed steps per window
    pred_len: int = 8  # predicted steps per window
    dt: float = 0.5  # seconds per step
    tolerance: float = 0.15  # most seconds between a window's current time and its image
    split: tuple[int, int, int] = (4, 1, 1)  # bags for train, val, test, in the order given
    topics: Topics = field(default_factory=Topics)

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "obs_len": (2, 100),
        "pred_len": (1, 100),
        "dt": (0.01, 60.0),
        "tolerance": (0.0, 60.0),
        "split": (1, 10_000),
    }

    def __post_init__(self) -> None:
        in_ranges(self)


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


def _stamp(msg: Any) -> float:
    s = msg.header.stamp
    return s.sec + s.nanosec * 1e-9


def _image_bytes(msg: Any, msgtype: str) -> tuple[bytes, str]:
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
                    odom.append((_stamp(msg), p.x, p.y, q.x, q.y, q.z, q.w))
                elif key == "rgb":
                    imgs.append((_stamp(msg), *_image_bytes(msg, conn.msgtype)))
                elif key == "semantic":
                    labels.append((_stamp(msg), *_image_bytes(msg, conn.msgtype)))
                elif key == "camera_info" and info is None:
                    info = msg
                elif key == "tf":
                    for tr in msg.transforms:
                        tfs.append((_stamp(tr), tr.header.frame_id, tr.child_frame_id, tr.transform))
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


def bag_windows(bag: BagContents, cfg: BuildConfig) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Windows of one bag and their image pairing; returns arrays and counts."""
    pieces = resample(Track(bag.odom_xy, bag.odom_t, Path(bag.path).name), cfg.dt)
    past_l, fut_l, time_l = [], [], []
    for piece in pieces:
        past, fut = sliding_windows(piece.positions, cfg.obs_len, cfg.pred_len)
        past_l.append(past)
        fut_l.append(fut)
        time_l.append(piece.times[cfg.obs_len - 1 : cfg.obs_len - 1 + len(past)])
    past = np.concatenate(past_l)
    fut = np.concatenate(fut_l)
    now = np.concatenate(time_l)
    j = nearest(bag.image_t, now)
    ok = np.abs(bag.image_t[j] - now) <= cfg.tolerance
    counts = {"windows": int(ok.sum()), "no_image": int((~ok).sum()), "pieces": len(pieces)}
    if np.isfinite(bag.odom_yaw).all():
        kin = odometry_kinematics(bag.odom_t, bag.odom_xy, bag.odom_yaw, now[ok])
    else:  # an odometry without orientation: models that need kinematics refuse these windows
        kin = np.full((int(ok.sum()), KINEMATICS_FEATURES), np.nan)
    return {"past": past[ok], "future": fut[ok], "time": now[ok], "image": j[ok], "kinematics": kin}, counts


def _blob(items: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    offsets = np.zeros(len(items) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(b) for b in items])
    data = np.frombuffer(b"".join(items), dtype=np.uint8)
    return data, offsets


def check_output(bags: list[Path], cache: str | Path, cfg: BuildConfig = BuildConfig()) -> Path:
    """Everything ``build_dataset`` can refuse before reading a bag: the split against the
    bags, a bag inside the output, an output that is not a cache of intentnav's. Returns the
    absolute cache path."""
    if min(cfg.split) < 1:
        raise DataError(f"split {cfg.split}: every split (train, val, test) needs at least one bag")
    if sum(cfg.split) != len(bags):
        raise DataError(f"split {cfg.split} needs {sum(cfg.split)} bags, got {len(bags)}")
    cache = Path(cache).resolve()
    refuse_inputs_inside(bags, cache)
    if cache.exists() and not (cache.is_dir() and (is_owned(cache) or not any(cache.iterdir()))):
        raise DataError(
            f"{cache}: exists and is not a dataset cache of intentnav's (it holds files intentnav did not write); "
            "choose a new --out"
        )
    return cache


def build_dataset(
    bags: list[Path],
    cache: str | Path,
    cfg: BuildConfig = BuildConfig(),
    progress: Callable[[int], object] | None = None,
) -> dict[str, Any]:
    """Read ``bags`` (in this order) and write the cache folder; returns meta.json's content.

    ``cache`` must be new, empty or a cache of intentnav's (it is then replaced); a bag inside
    it is refused, before any work (``check_output``)."""
    cache = check_output(bags, cache, cfg)
    tmp = temporary_for(cache)  # named in the parent's manifest: removed if this build dies
    claim_folder(tmp, "dataset cache")
    meta: dict[str, Any] = {"version": CACHE_VERSION, "config": asdict(cfg), "splits": {}}
    start = 0
    try:
        for split, n in zip(SPLITS, cfg.split, strict=True):
            parts: dict[str, list[Any]] = {
                k: [] for k in ("past", "future", "time", "image", "bag", "kinematics", "K", "cam_R", "cam_t")
            }
            rgb: list[bytes] = []
            lab: list[bytes] = []
            rgb_fmt: list[str] = []
            lab_fmt: list[str] = []
            info: list[dict[str, Any]] = []
            sizes: set[tuple[int, int]] = set()
            for b, path in enumerate(bags[start : start + n]):
                bag = read_bag(path, cfg.topics)
                win, counts = bag_windows(bag, cfg)
                w = len(win["past"])
                parts["past"].append(win["past"])
                parts["future"].append(win["future"])
                parts["time"].append(win["time"])
                parts["kinematics"].append(win["kinematics"])
                parts["image"].append(win["image"] + len(rgb))
                parts["bag"].append(np.full(w, start + b))
                parts["K"].append(np.repeat(bag.K[None], w, 0))
                parts["cam_R"].append(bag.cam_R[win["image"]])
                parts["cam_t"].append(bag.cam_t[win["image"]])
                rgb += bag.rgb
                rgb_fmt += bag.rgb_format
                if bag.label is not None:
                    lab += bag.label
                    lab_fmt += bag.label_format or []
                sizes.add((bag.width, bag.height))
                info.append({"bag": str(path), **counts, **bag.skipped, "images": len(bag.rgb)})
                if progress is not None:
                    progress(1)
            if len(sizes) > 1:
                raise DataError(f"{split}: bags have different image sizes {sorted(sizes)}")
            arrays: dict[str, Any] = {k: np.concatenate(v) for k, v in parts.items()}
            if len(arrays["past"]) == 0:
                raise DataError(f"{split}: no window in bags {[str(p) for p in bags[start : start + n]]}")
            arrays["rgb_data"], arrays["rgb_offsets"] = _blob(rgb)
            arrays["rgb_format"] = np.asarray(rgb_fmt)
            if lab and len(lab) == len(rgb):
                arrays["label_data"], arrays["label_offsets"] = _blob(lab)
                arrays["label_format"] = np.asarray(lab_fmt)
            ((width, height),) = sizes
            with atomic_path(tmp / f"{split}.npz") as t:
                np.savez(t, width=width, height=height, **arrays)
            meta.setdefault("sha256", {})[split] = file_digest(tmp / f"{split}.npz")
            ws = WindowSet(arrays["past"], arrays["future"], np.arange(len(arrays["past"])), cfg.dt)
            meta["splits"][split] = {"bags": info, "windows": len(ws), "difficulty": difficulty(ws)}
            start += n
        write_json(meta, tmp / "meta.json")
        commit(tmp, cache)  # replaces an earlier cache only if it holds nothing but its own files
    except BaseException:
        discard(tmp)
        raise
    return meta


class BagDataset:
    """A built cache folder behind the TrajectoryAdapter interface, plus its images."""

    def __init__(self, cache: str | Path) -> None:
        self.cache = Path(cache)
        meta_path = self.cache / "meta.json"
        if not meta_path.is_file():
            raise DataError(f"{self.cache}: not a dataset cache (no meta.json); run `intentnav dataset build`")
        try:
            if meta_path.stat().st_size > 64 << 20:
                raise ValueError("larger than any meta.json intentnav writes")
            self.meta = json.loads(meta_path.read_bytes())
            if not isinstance(self.meta, dict) or not isinstance(self.meta.get("config"), dict):
                raise ValueError("not a JSON object with a config")
        except (ValueError, RecursionError, OSError) as exc:
            raise DataError(f"{meta_path}: corrupt ({one_line(str(exc), 80)}); rebuild the cache") from None
        if self.meta.get("version") != CACHE_VERSION:
            raise DataError(
                f"{self.cache}: cache version {self.meta.get('version')}, expected {CACHE_VERSION}; rebuild it"
            )
        cfg = self.meta["config"]
        self.name = f"bags/{self.cache.name}"
        try:
            self.dt = float(cfg["dt"])
            self.obs_len = int(cfg["obs_len"])
            self.pred_len = int(cfg["pred_len"])
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise DataError(f"{meta_path}: corrupt config ({exc.__class__.__name__}); rebuild the cache") from None
        if not (math.isfinite(self.dt) and self.dt > 0 and 1 <= self.obs_len <= 1000 and 1 <= self.pred_len <= 1000):
            raise DataError(f"{meta_path}: corrupt config (dt {self.dt}, lengths {self.obs_len}+{self.pred_len})")
        self._arrays: dict[str, Any] = {}

    def arrays(self, split: str) -> Any:
        if split not in SPLITS:
            raise DataError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
        if split not in self._arrays:
            path = self.cache / f"{split}.npz"
            digests = self.meta.get("sha256")
            want = digests.get(split) if isinstance(digests, dict) else None
            if not path.is_file():
                raise DataError(f"{path}: missing; rebuild the cache")
            if want is None:
                raise DataError(f"{path}: meta.json holds no digest for it (an older cache); rebuild the cache")
            if file_digest(path) != want:
                raise DataError(f"{path}: corrupt (its content does not match meta.json's digest); rebuild the cache")
            arrays = load_npz(path)
            missing = sorted(REQUIRED_ARRAYS - set(arrays))
            if missing:
                raise DataError(f"{path}: lacks {', '.join(missing)}; rebuild the cache")
            self._arrays[split] = arrays
        return self._arrays[split]

    def load(self, split: str) -> WindowSet:
        a = self.arrays(split)
        w = len(a["past"])
        extras = {k: a[k] for k in ("time", "bag", "image", "kinematics", "K", "cam_R", "cam_t")}
        return require_nonempty(
            WindowSet(a["past"], a["future"], np.arange(w), self.dt, f"{self.name}/{split}", extras)
        )

    def default_segmentation(self) -> Path:
        """Where `intentnav segment` writes the built-in segmenter's maps by default."""
        return self.cache / "segment_builtin"

    def camera(self, split: str, windows: WindowSet, i: int) -> Camera:
        """Window ``i``'s camera, from the intrinsics and optical-frame pose it carries."""
        e = windows.extras
        w, h = self.image_size(split)
        return Camera.from_matrices(e["K"][i], e["cam_R"][i], e["cam_t"][i], w, h)

    def estimator_inputs(self, split: str, i: int) -> tuple[np.ndarray, np.ndarray, Camera, np.ndarray]:
        """What a control loop hands ``IntentEstimator.estimate`` at window ``i`` of ``split``:
        the past (M, 2) float64 metres, map frame, one step apart; the RGB image (H, W, 3)
        uint8 nearest that moment; its camera; and the vehicle's odometry kinematics (3,)
        (yaw, yaw rate, forward speed), for a model trained with them."""
        windows = self.load(split)
        if not 0 <= i < len(windows):
            raise DataError(f"{self.name}/{split}: window {i} of {len(windows)}")
        image = self.image(split, int(windows.extras["image"][i]))
        kin = windows.kinematics
        assert kin is not None  # every cache of this version has them
        return windows.past[i], image, self.camera(split, windows, i), kin[i]

    def scene_inputs(self, split: str, windows: WindowSet, segmentation: Path | None = None) -> SceneInputs:
        """The traversability maps (and free-space rows) that `intentnav segment` stored for
        ``split`` (in ``segmentation``, default ``default_segmentation()``) and each window's
        camera."""
        folder = Path(segmentation) if segmentation is not None else self.default_segmentation()
        path = folder / f"trav_{split}.npy"
        if not path.is_file():
            raise DataError(
                f"{path}: missing; run `intentnav segment --data {self.cache} --split {split}`, "
                "or pass --segmentation <the folder it wrote>"
            )
        maps = load_npy(path)
        w, h = self.image_size(split)
        if maps.shape != (self.num_images(split), h, w):
            raise DataError(f"{path}: shape {maps.shape} does not match the cache's {split} images")
        cameras = tuple(self.camera(split, windows, i) for i in range(len(windows)))
        free_path = folder / f"free_{split}.npy"  # older segment outputs lack it: no occlusion awareness
        free = load_npy(free_path) if free_path.is_file() else None
        if free is not None and free.shape != (len(maps), w):
            raise DataError(f"{free_path}: shape {free.shape} does not match the {len(maps)} maps of width {w}")
        return SceneInputs(maps, cameras, windows.extras["image"].astype(np.int64), blind_zone=True, free_space=free)

    def image_size(self, split: str) -> tuple[int, int]:
        a = self.arrays(split)
        return int(a["width"]), int(a["height"])

    def num_images(self, split: str) -> int:
        return len(self.arrays(split)["rgb_offsets"]) - 1

    def has_labels(self, split: str) -> bool:
        return "label_data" in self.arrays(split)

    def image(self, split: str, index: int) -> np.ndarray:
        """RGB image ``index`` of a split, (H, W, 3) uint8."""
        a = self.arrays(split)
        o = a["rgb_offsets"]
        return decode_image(
            a["rgb_data"][o[index] : o[index + 1]],
            str(a["rgb_format"][index]),
            f"{self.cache}/{split}",
        )

    def label(self, split: str, index: int) -> np.ndarray:
        """Label image ``index`` as the bag carries it (Cityscapes colours, (H, W, 3) uint8)."""
        a = self.arrays(split)
        if "label_data" not in a:
            raise DataError(f"{self.cache}/{split}: the bags had no semantic images")
        o = a["label_offsets"]
        return decode_image(
            a["label_data"][o[index] : o[index + 1]],
            str(a["label_format"][index]),
            f"{self.cache}/{split}",
        )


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
                stamp, log_time = _stamp(msg), log_ns * 1e-9
                if key == "pose":
                    p, q = msg.pose.pose.position, msg.pose.pose.orientation
                    yield StreamMessage(key, stamp, log_time, np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w]))
                elif key == "image":
                    data, fmt = _image_bytes(msg, conn.msgtype)
                    yield StreamMessage(key, stamp, log_time, data=data, format=fmt)
                else:
                    K = np.asarray(getattr(msg, "K", getattr(msg, "k", None)), dtype=np.float64).reshape(3, 3)
                    yield StreamMessage(key, stamp, log_time, K=K, width=int(msg.width), height=int(msg.height))
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - rosbags raises many classes for broken files
        raise DataError(f"{path}: cannot read the bag ({exc.__class__.__name__}: {one_line(str(exc))})") from exc
