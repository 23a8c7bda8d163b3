"""Windows of past and future positions: what the models train on and are evaluated on."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from intentnav.errors import DataError
from intentnav.geometry.camera import Camera

SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class WindowSet:
    """A set of prediction windows, one agent each.

    past: (W, M, 2) float64, metres, world frame; ``past[:, -1]`` is the current position.
    future: (W, N, 2) float64, metres, world frame; the next N positions at the same step.
    group: (W,) int64; windows sharing a value were observed over the same time span
        (Social-GAN's "sequence"), used by the joint per-window min_k protocol.
    dt: seconds between consecutive positions.
    name: what the set is, for messages and reports (e.g. ``"eth/test"``).
    extras: per-window arrays (first axis W) that a source adds, e.g. camera poses.
    """

    past: np.ndarray
    future: np.ndarray
    group: np.ndarray
    dt: float
    name: str = ""
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        past = np.asarray(self.past, dtype=np.float64)
        future = np.asarray(self.future, dtype=np.float64)
        group = np.asarray(self.group, dtype=np.int64)
        if past.ndim != 3 or past.shape[2] != 2 or future.ndim != 3 or future.shape[2] != 2:
            raise DataError(
                f"{self.name}: past and future must be (W, M, 2) and (W, N, 2), got {past.shape} and {future.shape}"
            )
        if not (past.shape[0] == future.shape[0] == group.shape[0]):
            raise DataError(f"{self.name}: past, future and group disagree on the window count")
        for key, arr in self.extras.items():
            if arr.shape[0] != past.shape[0]:
                raise DataError(f"{self.name}: extra {key!r} has {arr.shape[0]} rows, not W")
        object.__setattr__(self, "past", past)
        object.__setattr__(self, "future", future)
        object.__setattr__(self, "group", group)

    def __len__(self) -> int:
        return int(self.past.shape[0])

    @property
    def obs_len(self) -> int:
        return int(self.past.shape[1])

    @property
    def pred_len(self) -> int:
        return int(self.future.shape[1])

    @property
    def kinematics(self) -> np.ndarray | None:
        """(W, 3) the vehicle's odometry at each window's current step (yaw rad, yaw rate
        rad/s, forward speed m/s: ``data.tracks.odometry_kinematics``), or None where the source
        has none (ETH/UCY)."""
        return self.extras.get("kinematics")

    @property
    def num_groups(self) -> int:
        return int(np.unique(self.group).size)

    def tracks(self, key: str = "bag") -> list[np.ndarray]:
        """The windows' current positions (T, 2) metres, one array per value of the extra
        ``key`` (e.g. per bag), in window order: the tracks, where windows are one step apart."""
        if key not in self.extras:
            raise DataError(f"{self.name}: windows have no {key!r} to group tracks by")
        values = self.extras[key]
        return [self.past[values == v, -1] for v in np.unique(values)]

    def subset(self, index: np.ndarray) -> WindowSet:
        """The windows at ``index`` (integer or boolean array), extras included."""
        return WindowSet(
            self.past[index],
            self.future[index],
            self.group[index],
            self.dt,
            self.name,
            {k: v[index] for k, v in self.extras.items()},
        )


@dataclass(frozen=True)
class SceneInputs:
    """What scene fusion reads for a set of windows: traversability maps and cameras.

    maps: (T, H, W) P(traversable), float32 in [0, 1] or uint8 meaning P x 255.
    cameras: W cameras, window w's image (the same object may serve many windows).
    map_index: (W,) int64, which map each window's image is.
    blind_zone: whether the ground between the vehicle and the first visible image row counts
        as the robot's foot (an on-board camera: yes; an overhead view such as ETH/UCY's: no).
    free_space: (T, W) float32 per map the free-space boundary rows (scene.traversability's
        ``free_space_rows``; -1 where a column is all ground), or None where unknown (an
        overhead view has no occlusion to speak of).
    """

    maps: np.ndarray
    cameras: tuple[Camera, ...]
    map_index: np.ndarray
    blind_zone: bool
    free_space: np.ndarray | None = None

    def __post_init__(self) -> None:
        w = self.map_index.shape[0]
        if self.maps.ndim != 3:
            raise DataError(f"scene maps must be (T, H, W), got {self.maps.shape}")
        if len(self.cameras) != w:
            raise DataError(f"{len(self.cameras)} cameras for {w} windows")
        sizes = {(c.height, c.width) for c in self.cameras}
        if sizes and sizes != {self.maps.shape[1:]}:
            raise DataError(f"cameras of {sorted(sizes)} pixels for maps of {self.maps.shape[1:]}")
        if w and not 0 <= int(self.map_index.min()) <= int(self.map_index.max()) < len(self.maps):
            raise DataError(f"map indices outside the {len(self.maps)} maps")
        if self.free_space is not None and self.free_space.shape != (self.maps.shape[0], self.maps.shape[2]):
            raise DataError(f"free-space rows {self.free_space.shape} for maps {self.maps.shape}")

    def camera(self, i: int) -> Camera:
        """Window ``i``'s camera."""
        return self.cameras[i]

    def map(self, i: int) -> np.ndarray:
        """Window ``i``'s traversability map (H, W)."""
        return self.maps[self.map_index[i]]


class TrajectoryAdapter(Protocol):
    """A data source that yields train/val/test windows (ETH/UCY files, ROS bags, ...) and
    what scene fusion needs for them. ``intentnav.data.factory.make_adapter`` builds one."""

    name: str
    dt: float
    obs_len: int
    pred_len: int

    def load(self, split: str) -> WindowSet:
        """The windows of one split (``"train"``, ``"val"`` or ``"test"``)."""
        ...

    def scene_inputs(self, split: str, windows: WindowSet, segmentation: Path | None = None) -> SceneInputs:
        """Traversability maps and cameras of ``windows`` (loaded from ``split``);
        ``segmentation``: where a source keeps computed maps (bags: `intentnav segment`)."""
        ...


def require_nonempty(windows: WindowSet) -> WindowSet:
    """Raise a DataError naming the split when it holds no window."""
    if len(windows) == 0:
        raise DataError(
            f"{windows.name}: no window of {windows.obs_len}+{windows.pred_len} steps; "
            "the split is empty or every track is too short"
        )
    return windows
