"""ETH/UCY pedestrian data in the Social-GAN layout, windowed exactly as Social-GAN does.

Layout: ``<root>/<scene>/{train,val,test}/*.txt``, one row per (frame, pedestrian), four
tab- or space-separated numbers ``frame_id ped_id x y`` with x, y in metres. Frames step by
10 video frames at 25 fps, so one step is 0.4 s.

Windowing (sgan ``trajectories.py``): per file, over the list of *unique* frames (gaps are
ignored), windows of ``obs_len + pred_len`` consecutive frames at every start index; a
pedestrian enters a window only when present in every one of its frames; positions are
rounded to 4 decimals; a window is kept only with at least ``min_agents`` pedestrians.
Files are read in sorted order; each window becomes one *group*.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from intentnav.data.windows import SPLITS, SceneInputs, WindowSet, require_nonempty
from intentnav.errors import DataError
from intentnav.geometry.camera import Camera

SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
DEFAULT_ROOT = Path("../shared/data/eth_ucy")
DT = 0.4
FRAME_S = 0.04  # seconds per frame number (frames step by 10 at 25 fps)
# Training recordings filmed at a test scene's place, in its frame (SOURCE.md: leave-one-
# recording-set-out keeps uni_examples beside students001/003, and the other zara videos).
SAME_PLACE: dict[str, tuple[str, ...]] = {
    "eth": (),
    "hotel": (),
    "univ": ("uni_examples",),
    "zara1": ("crowds_zara02", "crowds_zara03"),
    "zara2": ("crowds_zara01", "crowds_zara03"),
}


def read_sgan_file(path: Path) -> np.ndarray:
    """Rows of one Social-GAN file as (R, 4) float64: frame, ped, x (m), y (m).

    Raises DataError naming the file and line for an unreadable file, a malformed row, a
    non-finite value, a frame number that decreases, or a pedestrian listed twice in a frame.
    """
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read ({exc.__class__.__name__}: {exc})") from exc
    rows: list[tuple[float, float, float, float]] = []
    lines: list[int] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 4:
            raise DataError(f"{path}:{lineno}: expected 4 numbers (frame ped x y), got {line!r}")
        try:
            vals = tuple(float(p) for p in parts)
        except ValueError:
            raise DataError(f"{path}:{lineno}: not a number in {line!r}") from None
        if not all(np.isfinite(vals)):
            raise DataError(f"{path}:{lineno}: non-finite value in {line!r}")
        rows.append(vals)  # type: ignore[arg-type]
        lines.append(lineno)
    data = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
    if data.shape[0] == 0:
        return data
    back = np.flatnonzero(np.diff(data[:, 0]) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise DataError(f"{path}:{lines[i]}: frame {data[i, 0]:g} comes after a later frame")
    _, first, counts = np.unique(data[:, :2], axis=0, return_index=True, return_counts=True)
    if (counts > 1).any():
        dup = data[first[counts > 1][0], :2]
        i = int(np.flatnonzero((data[:, :2] == dup).all(1))[1])
        raise DataError(f"{path}:{lines[i]}: pedestrian {dup[1]:g} appears twice in frame {dup[0]:g}")
    return data


def sgan_windows(
    data: np.ndarray, obs_len: int, pred_len: int, skip: int = 1, min_agents: int = 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Social-GAN windows of one file.

    data: (R, 4) rows frame, ped, x, y (see read_sgan_file).
    Returns trajectories (A, obs_len + pred_len, 2) metres, window index (A,) int64,
    numbered from 0 in start-frame order (agents within a window in ascending ped id), and
    each agent's present frame (A,) float64: the frame number of its last observed position.
    """
    seq = obs_len + pred_len
    empty = (np.zeros((0, seq, 2)), np.zeros(0, dtype=np.int64), np.zeros(0))
    if data.shape[0] == 0:
        return empty
    frames, fidx = np.unique(data[:, 0], return_inverse=True)
    peds, pidx = np.unique(data[:, 1], return_inverse=True)
    n_frames, n_peds = frames.size, peds.size
    if n_frames < seq:
        return empty
    present = np.zeros((n_frames, n_peds), dtype=bool)
    pos = np.zeros((n_frames, n_peds, 2))
    present[fidx, pidx] = True
    pos[fidx, pidx] = np.round(data[:, 2:], 4)
    cum = np.concatenate([np.zeros((1, n_peds), dtype=np.int64), np.cumsum(present, axis=0)])
    starts = np.arange(0, n_frames - seq + 1, skip)
    complete = (cum[starts + seq] - cum[starts]) == seq  # (S, P)
    keep = complete.sum(axis=1) >= min_agents
    s_idx, p_idx = np.nonzero(complete & keep[:, None])
    traj = pos[starts[s_idx][:, None] + np.arange(seq)[None, :], p_idx[:, None]]
    # Renumber the kept windows 0..K-1 in start order.
    _, window = np.unique(s_idx, return_inverse=True)
    return traj, window.astype(np.int64), frames[starts[s_idx] + obs_len - 1]


class EthUcy:
    """Leave-one-out ETH/UCY splits (Social-GAN files), behind the TrajectoryAdapter interface.

    root: folder holding ``eth/ hotel/ univ/ zara1/ zara2/`` (default ``../shared/data/eth_ucy``).
    scene: the held-out scene; its ``test/`` holds that scene, ``train/`` and ``val/`` the rest.
    """

    dt = DT

    def __init__(
        self,
        root: str | Path = DEFAULT_ROOT,
        scene: str = "zara1",
        obs_len: int = 8,
        pred_len: int = 12,
        skip: int = 1,
        min_agents: int = 2,
    ) -> None:
        if scene not in SCENES:
            raise DataError(f"unknown ETH/UCY scene {scene!r}; choose one of {', '.join(SCENES)}")
        self.root = Path(root)
        if not (self.root / scene).is_dir():
            raise DataError(
                f"{self.root / scene}: no such folder; pass --data pointing at the ETH/UCY root "
                "(the folder with eth/ hotel/ univ/ zara1/ zara2/)"
            )
        self.scene = scene
        self.name = f"eth_ucy/{scene}"
        self.obs_len = obs_len
        self.pred_len = pred_len
        self.skip = skip
        self.min_agents = min_agents

    def files(self, split: str) -> list[Path]:
        if split not in SPLITS:
            raise DataError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
        folder = self.root / self.scene / split
        if not folder.is_dir():
            raise DataError(f"{folder}: no such folder")
        return sorted(p for p in folder.iterdir() if p.suffix == ".txt")

    def load(self, split: str) -> WindowSet:
        """The split's windows; extras ``time`` (s, the present frame's time in its recording)
        and ``file`` (index into ``files(split)``)."""
        trajs, groups, times, files, offset = [], [], [], [], 0
        for f, path in enumerate(self.files(split)):
            traj, window, frame = sgan_windows(
                read_sgan_file(path), self.obs_len, self.pred_len, self.skip, self.min_agents
            )
            trajs.append(traj)
            groups.append(window + offset)
            times.append(frame * FRAME_S)
            files.append(np.full(len(window), f, dtype=np.int64))
            offset += int(window.max()) + 1 if window.size else 0
        seq = self.obs_len + self.pred_len
        traj = np.concatenate(trajs) if trajs else np.zeros((0, seq, 2))
        group = np.concatenate(groups) if groups else np.zeros(0, dtype=np.int64)
        extras = {
            "time": np.concatenate(times) if times else np.zeros(0),
            "file": np.concatenate(files) if files else np.zeros(0, dtype=np.int64),
        }
        return require_nonempty(
            WindowSet(traj[:, : self.obs_len], traj[:, self.obs_len :], group, self.dt, f"{self.name}/{split}", extras)
        )

    def timed_positions(self, split: str) -> list[np.ndarray]:
        """Every row of each of ``files(split)`` as (R, 3): time (s), x, y (metres)."""
        out = []
        for path in self.files(split):
            rows = read_sgan_file(path)
            out.append(np.column_stack([rows[:, 0] * FRAME_S, rows[:, 2:]]))
        return out

    def place_tracks(self) -> list[np.ndarray]:
        """Tracks (T, 2) metres of the training recordings made at the held-out scene's place
        (SAME_PLACE; the train and val parts), in the scene's own frame; none for eth and hotel."""
        tracks = []
        for split in ("train", "val"):
            for path in self.files(split):
                if not any(path.name.startswith(rec + "_") for rec in SAME_PLACE[self.scene]):
                    continue
                rows = read_sgan_file(path)
                tracks += [rows[rows[:, 1] == p, 2:] for p in np.unique(rows[:, 1])]
        return tracks

    def scene_inputs(self, split: str, windows: WindowSet, segmentation: Path | None = None) -> SceneInputs:
        """The held-out scene's walkable mask as an oracle segmentation and its homography as
        every window's camera (only the test split lies in that scene)."""
        if split != "test":
            raise DataError(f"{self.name}: scene maps exist only for the test split (the held-out scene), not {split}")
        if segmentation is not None:
            raise DataError(f"{self.name}: the scene's walkable mask is its segmentation; --segmentation is for bags")
        mask, camera = load_scene_map(self.root, self.scene)
        n = len(windows)
        return SceneInputs(mask[None], (camera,) * n, np.zeros(n, dtype=np.int64), blind_zone=False)


def load_scene_map(root: str | Path, scene: str) -> tuple[np.ndarray, Camera]:
    """A scene's walkable mask and camera (``<root>/scenes/<scene>/``, SOURCE.md section 2).

    Returns the mask (H, W) float32 in {0, 1} (1 = walkable; ``oracle.png``) and a
    homography camera of that size: the inverse of ``H_pix2world_sgan.txt``, which takes
    pixels (col, row, 1) to Social-GAN world metres.
    """
    from PIL import Image

    folder = Path(root) / "scenes" / scene
    try:
        mask = np.asarray(Image.open(folder / "oracle.png"))
        h_pix2world = np.loadtxt(folder / "H_pix2world_sgan.txt")
    except (OSError, ValueError) as exc:
        raise DataError(f"{folder}: cannot read the scene files ({exc})") from exc
    if mask.ndim != 2 or h_pix2world.shape != (3, 3):
        raise DataError(f"{folder}: expected a 2-D oracle.png and a 3 x 3 homography")
    camera = Camera.from_homography(np.linalg.inv(h_pix2world), mask.shape[1], mask.shape[0])
    return (mask > 0).astype(np.float32), camera
