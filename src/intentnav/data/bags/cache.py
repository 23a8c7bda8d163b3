"""ROS bags -> a cache folder of training windows with images (``build_dataset``), and the
dataset adapter that reads it back (``BagDataset``).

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
and renamed at the end; its manifest (``intentnav.io.owned``) names every file, and only such a
folder is ever replaced.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from intentnav.checks import in_ranges
from intentnav.data.bags.read import BagContents, nearest, read_bag
from intentnav.data.rosmsgs import Topics, decode_image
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
from intentnav.layout import default_segmentation, segment_free_rows, segment_maps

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
        return default_segmentation(self.cache)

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
        path = segment_maps(folder, split)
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
        free_path = segment_free_rows(folder, split)  # older segment outputs lack it: no occlusion awareness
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
