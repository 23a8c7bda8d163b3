"""The estimator on a live stream: ``IntentStream``.

    stream = IntentStream(IntentEstimator(load_model(path), segmenter), mount)
    stream.set_camera_info(K, width, height)      # again whenever it changes
    stream.add_pose(stamp, position, orientation)  # odometry, any rate
    stream.add_image(stamp, rgb)                   # camera frames, any rate
    out = stream.estimate()                        # OnlineEstimate: ready, or why not
    stream.every(10.0, publish)                    # or: publish(OnlineEstimate) at 10 Hz

Frames and units: stamps are seconds on one clock (the messages' header stamps); positions
are metres in the odometry's world frame (``map``), orientations quaternions (x, y, z, w) of
the vehicle in it; ``mount`` is the 4 x 4 pose of the camera's optical frame (z forward, x
right, y down) in the vehicle frame (``geometry.camera.mount_matrix``). Intentions come back
in the world frame, one step of the motion model (``OnlineConfig.dt``) apart, the first one
step after the estimate's stamp.

The last M positions are resampled at ``dt`` by linear interpolation of the odometry, ending
at the newest pose. Segmentation runs on its own thread on the newest frame only (older
pending frames are dropped and counted), so ``add_image`` returns at once. An estimate uses
the newest segmented frame not older than ``max_image_age``; its camera comes from the
vehicle pose at its stamp (interpolated; the odometry may arrive after the frame).

Consistency: time going backwards, a gap in the odometry longer than ``max_pose_gap`` or a
jump faster than ``max_speed`` (relocalisation) resets the history and invalidates frames
segmented before it; a pose with NaN, an image of the wrong size or encoding, or an image
older than ``max_image_age`` on arrival is dropped; a change of camera_info invalidates the frames taken
with the old one. Each is counted in ``problems`` and named in ``last_problem``; no
estimate is ever computed from data on both sides of a reset.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from intentnav import checks
from intentnav.data.rosmsgs import decode_image, quaternion_to_matrix
from intentnav.data.tracks import odometry_kinematics
from intentnav.errors import DataError, IntentNavError, one_line
from intentnav.estimator import IntentEstimator
from intentnav.geometry.camera import Camera
from intentnav.scene.memory import GroundMemory
from intentnav.scene.prior import TrackPrior
from intentnav.scene.segmenters import check_image


@dataclass(frozen=True)
class OnlineConfig:
    dt: float = 0.5  # seconds per motion-model step (the training data's)
    max_image_age: float = 1.0  # s; an estimate never uses a frame older than this
    max_pose_gap: float = 1.0  # s; a longer silence of the odometry resets the history
    max_speed: float = 10.0  # m/s; a faster jump between two poses is a relocalisation: reset
    pose_tolerance: float = 0.1  # s an image may lie beyond the odometry's ends and still get a pose
    seed: int = 0  # estimate i uses seed + i
    memory: bool = False  # score waypoints outside the view from what earlier frames saw (scene.memory)
    memory_trust: float = 1.0  # weight of the memory's value against what unseen ground scores (scene.traversability)
    occlusion: bool = False  # waypoints behind an occluder are unseen, not blocked (scene.traversability)
    occlusion_margin: float = 0.5  # metres beyond the occluder's foot before a waypoint counts as behind it
    footprint_radius: float = 0.0  # metres: check a circle this wide around each point (the vehicle's half-width)
    footprint_structures: bool = False  # the footprint reads structures only, not people or poles (needs occlusion)
    path_spacing: float = 0.0  # metres between checked points along each segment (0: waypoints only)
    beta: float = 1.0  # accept with probability L^beta (1: the paper's rule)
    prior: str = ""  # a TrackPrior .npz (`intentnav prior`) of where riders went, in the odometry frame
    prior_combine: str = "fallback"  # how the prior meets the segmentation in view: fallback, max or product
    unseen: float = 0.5  # P(traversable) of ground no frame, memory or prior knows (0.5: the paper's)

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "dt": (0.001, 60.0),
        "max_image_age": (0.0, 3600.0),
        "max_pose_gap": (0.001, 3600.0),
        "max_speed": (0.01, 1000.0),
        "pose_tolerance": (0.0, 60.0),
        "memory_trust": (0.0, 1.0),
        "occlusion_margin": (0.0, 100.0),
        "footprint_radius": (0.0, 10.0),
        "path_spacing": (0.0, 100.0),
        "beta": (0.0, 100.0),
        "unseen": (0.0, 1.0),
    }

    def __post_init__(self) -> None:
        checks.in_ranges(self)
        checks.seed(self.seed)


@dataclass
class OnlineEstimate:
    """What ``IntentStream.estimate`` returns.

    ready: False when no intentions could be computed from consistent data (``reason`` says
        why; every array is then empty).
    stamp: s, the time the intentions start from (the newest pose's stamp).
    trajectories: (k, N, 2) metres (k of the estimator's FusionConfig), world frame, at stamp + dt, ..., stamp + N dt.
    likelihood: (k,) their scene likelihood; rejected: (R, N, 2) the rejected proposals.
    past: (M, 2) metres, the resampled positions used.
    proposals, accepted, acceptance_rate, capped: the rejection sampler's diagnostics.
    image_stamp: s, the segmented frame used; image_age: stamp - image_stamp, s.
    pose_age: s, wall-clock time since the newest pose arrived.
    latency: s, wall-clock time from the frame's arrival (``add_image``) to this result.
    compute: s, wall-clock time of the trajectory part (resampling + sampling + fusion).
    image, camera, traversability: the frame used (RGB (H, W, 3) uint8, its camera, its
        (H, W) P(traversable)), for drawing.
    """

    ready: bool
    reason: str = ""
    stamp: float = float("nan")
    trajectories: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    likelihood: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rejected: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    past: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    proposals: int = 0
    accepted: int = 0
    acceptance_rate: float = float("nan")
    capped: bool = False
    image_stamp: float = float("nan")
    image_age: float = float("nan")
    pose_age: float = float("nan")
    latency: float = float("nan")
    compute: float = float("nan")
    image: np.ndarray | None = None
    camera: Camera | None = None
    traversability: np.ndarray | None = None


@dataclass(frozen=True)
class _Pending:
    stamp: float
    image: np.ndarray
    K: np.ndarray
    arrival: float  # perf_counter at add_image
    epoch: int  # the history epoch it arrived in
    info: int  # the camera_info version it was taken with


@dataclass(frozen=True)
class _Frame(_Pending):
    traversability: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.float32))
    free_space: np.ndarray | None = None  # (W,) free-space rows, with occlusion awareness


class IntentStream:
    """Feeds an ``IntentEstimator`` from asynchronous odometry and camera messages (see the
    module docstring). Thread-safe: the ``add_*`` methods and ``estimate`` may be called
    from different threads.

    threaded: segment on a background thread (default); False segments inside
        ``add_image`` (one thread in all: what the latency benchmark measures).
    on_frame: called (from the segmenting thread) after each newly segmented frame, e.g.
        to estimate as soon as a frame is ready.
    prior: a TrackPrior (scene.prior) in the odometry frame, e.g. from earlier drives.
    """

    def __init__(
        self,
        estimator: IntentEstimator,
        mount: np.ndarray,
        cfg: OnlineConfig = OnlineConfig(),
        threaded: bool = True,
        on_frame: Callable[[], None] | None = None,
        prior: TrackPrior | None = None,
    ) -> None:
        mount = np.asarray(mount, dtype=np.float64)
        if mount.shape != (4, 4) or not np.isfinite(mount).all():
            raise DataError(f"the camera mounting must be a finite 4 x 4 pose, got shape {mount.shape}")
        if estimator.segmenter is None:
            raise DataError("a stream needs an estimator with a segmenter")
        self.estimator, self.mount, self.cfg = estimator, mount, cfg
        self.on_frame, self.prior = on_frame, prior
        self.obs_len = estimator.motion.obs_len
        self.horizon = (self.obs_len - 1) * cfg.dt
        self._lock = threading.Lock()
        self._poses: deque[tuple[float, np.ndarray]] = deque()  # (stamp, 4 x 4 vehicle in world)
        self._pose_arrival = float("nan")
        self._epoch = 0
        self._info: tuple[np.ndarray, int, int] | None = None
        self._info_version = 0
        self._frame: _Frame | None = None
        self._pending: _Pending | None = None
        self._memory_lock = threading.Lock()
        self.memory = GroundMemory() if cfg.memory else None
        self._count = 0
        self.problems: Counter[str] = Counter()
        self.last_problem = ""
        self.dropped_frames = 0  # frames replaced by a newer one before segmentation
        self.segmented = 0
        self._closed = False
        self._wake = threading.Condition(self._lock)
        self._thread: threading.Thread | None = None
        self._timers: list[threading.Thread] = []
        if threaded:
            self._thread = threading.Thread(target=self._segment_loop, name="intentnav-segment", daemon=True)
            self._thread.start()

    # -- inputs -----------------------------------------------------------------------------
    def _problem(self, kind: str, text: str) -> None:
        self.problems[kind] += 1
        self.last_problem = text

    def _reset(self, kind: str, text: str) -> None:
        self._poses.clear()
        self._epoch += 1
        self._frame = None
        self._pending = None
        if self.memory is not None:  # the world frame itself may have changed
            with self._memory_lock:
                self.memory = GroundMemory(self.memory.cfg)
        self._problem(kind, text + "; history reset")

    def set_camera_info(self, K: np.ndarray, width: int, height: int) -> bool:
        """Intrinsics (3, 3) and image size, pixels. A change invalidates the frames taken
        with the old ones. Returns False (and records the problem) for unusable values."""
        try:
            K = np.asarray(K, dtype=np.float64).reshape(3, 3)
            width, height = int(width), int(height)
        except (TypeError, ValueError) as exc:
            with self._lock:
                self._problem("camera_info", f"camera_info unusable: {one_line(str(exc))}")
            return False
        with self._lock:
            if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0 or width < 1 or height < 1:
                self._problem("camera_info", f"camera_info unusable (K {K.ravel().tolist()}, {width} x {height})")
                return False
            if self._info is not None and (self._info[1:] == (width, height) and np.array_equal(self._info[0], K)):
                return True
            if self._info is not None:
                self._problem("camera_info", "camera_info changed; frames taken with the old one dropped")
                self._frame = None
                self._pending = None
            self._info = (K, width, height)
            self._info_version += 1
            return True

    def add_pose(self, stamp: float, position: np.ndarray, orientation: np.ndarray) -> bool:
        """One odometry pose: position (3,) or (2,) metres, orientation (x, y, z, w), world
        frame. Returns False when the pose was dropped (NaN, a duplicate stamp)."""
        p = np.zeros(3)
        try:
            pos = np.asarray(position, dtype=np.float64).ravel()
            q = np.asarray(orientation, dtype=np.float64).ravel()
            stamp = float(stamp)
            if pos.size not in (2, 3) or q.size != 4:
                raise ValueError(f"position has {pos.size} values and orientation {q.size}")
            p[: pos.size] = pos
            if not (np.isfinite(p).all() and np.isfinite(stamp)) or np.abs(p).max() > checks.MAX_COORDINATE:
                raise ValueError("non-finite or out-of-range position or stamp")
            T = np.eye(4)
            T[:3, :3] = quaternion_to_matrix(*q)
            T[:3, 3] = p
        except (TypeError, ValueError, DataError) as exc:
            with self._lock:
                self._problem("bad_pose", f"pose dropped: {one_line(str(exc))}")
            return False
        with self._lock:
            if self._poses:
                last_t, last_T = self._poses[-1]
                if stamp == last_t:
                    self._problem("duplicate_pose", f"pose at {stamp:.3f} s repeats the last stamp; dropped")
                    return False
                if stamp < last_t:
                    self._reset("time_backwards", f"odometry went back in time by {last_t - stamp:.3f} s")
                elif stamp - last_t > self.cfg.max_pose_gap:
                    self._reset("pose_gap", f"odometry silent for {stamp - last_t:.2f} s")
                else:
                    jump = float(np.linalg.norm(p[:2] - last_T[:2, 3]))
                    if jump > self.cfg.max_speed * (stamp - last_t):
                        self._reset("pose_jump", f"pose jumped {jump:.2f} m in {stamp - last_t:.3f} s")
            self._poses.append((stamp, T))
            keep_from = stamp - self.horizon - self.cfg.max_image_age - 2 * self.cfg.max_pose_gap
            while len(self._poses) > 2 and self._poses[1][0] < keep_from:
                self._poses.popleft()
            self._pose_arrival = time.perf_counter()
            return True

    def _vehicle_at(self, stamp: float) -> np.ndarray | None:
        """4 x 4 vehicle pose at ``stamp`` (translation interpolated, rotation of the nearer
        pose), or None outside the odometry's span (beyond ``pose_tolerance``). Lock held."""
        if not self._poses:
            return None
        times = np.fromiter((t for t, _ in self._poses), float, len(self._poses))
        if stamp < times[0] - self.cfg.pose_tolerance or stamp > times[-1] + self.cfg.pose_tolerance:
            return None
        j = int(np.searchsorted(times, stamp))
        if j == 0 or j == len(times):
            return self._poses[0 if j == 0 else -1][1].copy()
        (t0, T0), (t1, T1) = self._poses[j - 1], self._poses[j]
        a = (stamp - t0) / (t1 - t0)
        T = (T0 if a < 0.5 else T1).copy()
        T[:3, 3] = (1 - a) * T0[:3, 3] + a * T1[:3, 3]
        return T

    def add_encoded_image(self, stamp: float, data: bytes, fmt: str) -> bool:
        """A frame as a ROS message carries it: CompressedImage bytes and format, or raw
        Image bytes with ``fmt = "raw:<encoding>:<height>:<width>"``. Undecodable frames are
        dropped (False) with the reason."""
        arrival = time.perf_counter()  # decoding counts towards the latency
        try:
            image = decode_image(data, fmt, "image")
        except (TypeError, ValueError, DataError) as exc:
            with self._lock:
                self._problem("bad_image", f"image dropped: {one_line(str(exc))}")
            return False
        return self.add_image(stamp, image, arrival)

    def add_image(self, stamp: float, image: np.ndarray, arrival: float | None = None) -> bool:
        """One RGB frame (H, W, 3) uint8 taken at ``stamp``. Returns False when it was
        dropped (wrong size or encoding, no camera_info, older than the limit or far ahead of
        the odometry). ``arrival``: its ``time.perf_counter()`` on arrival (default now)."""
        arrival = time.perf_counter() if arrival is None else arrival
        try:
            image = check_image(image)
            stamp = float(stamp)
            if not np.isfinite(stamp):
                raise DataError("image stamp is not finite")
        except (TypeError, ValueError, DataError) as exc:
            with self._lock:
                self._problem("bad_image", f"image dropped: {one_line(str(exc))}")
            return False
        with self._lock:
            if self._info is None:
                self._problem("no_camera_info", "image dropped: no camera_info yet")
                return False
            K, width, height = self._info
            if image.shape[:2] != (height, width):
                self._problem(
                    "bad_image",
                    f"image dropped: {image.shape[1]} x {image.shape[0]} pixels, camera_info says {width} x {height}",
                )
                return False
            if self._poses and stamp < self._poses[-1][0] - self.cfg.max_image_age:
                self._problem("stale_image", f"image at {stamp:.3f} s dropped: older than the limit on arrival")
                return False
            if self._poses and stamp > self._poses[-1][0] + self.cfg.max_pose_gap:
                self._problem("no_pose", f"image at {stamp:.3f} s dropped: far ahead of the odometry")
                return False
            pending = _Pending(stamp, image, K, arrival, self._epoch, self._info_version)
            if self._thread is not None:
                self.dropped_frames += self._pending is not None
                self._pending = pending
                self._wake.notify()
                return True
        self._segment(pending)
        return True

    # -- segmentation ---------------------------------------------------------------------
    def _segment(self, job: _Pending) -> None:
        try:
            trav, free = self.estimator.segment(job.image)
        except IntentNavError as exc:
            with self._lock:
                self._problem("segmenter", f"segmentation failed: {one_line(str(exc))}")
            return
        with self._lock:
            if job.epoch != self._epoch or job.info != self._info_version:
                return  # a reset or new intrinsics arrived meanwhile
            # The newest arrival, whatever its stamp: a stray stamp cannot hold the stream back.
            self._frame = _Frame(job.stamp, job.image, job.K, job.arrival, job.epoch, job.info, trav, free)
            self.segmented += 1
            vehicle = None if self.memory is None else self._vehicle_at(job.stamp)
        if vehicle is not None:
            self._remember(job, trav, free, vehicle)
        if self.on_frame is not None:
            self.on_frame()

    def _remember(self, job: _Pending, trav: np.ndarray, free: np.ndarray | None, vehicle: np.ndarray) -> None:
        """Add a segmented frame to the ground memory (a frame whose pose had not arrived
        when it was segmented, or that is older than the memory's newest, is not added)."""
        assert self._info is not None
        pose = vehicle @ self.mount
        _, width, height = self._info
        try:
            camera = Camera.from_matrices(job.K, pose[:3, :3], pose[:3, 3], width, height)
            with self._memory_lock:
                if self.memory is not None and job.stamp >= self.memory.time:
                    self.memory.add(trav, camera, job.stamp, free, self.cfg.occlusion_margin)
        except DataError as exc:
            with self._lock:
                self._problem("memory", f"frame not remembered: {one_line(str(exc))}")

    def _segment_loop(self) -> None:
        while True:
            with self._wake:
                while self._pending is None and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                job, self._pending = self._pending, None
            assert job is not None
            self._segment(job)

    def every(self, rate: float, callback: Callable[[OnlineEstimate], None]) -> None:
        """Estimate ``rate`` times a second (Hz) on a thread of its own, handing each result
        (ready or not) to ``callback``, until ``close``. Ticks missed while an estimate ran
        are skipped, not queued."""
        if not (np.isfinite(rate) and rate > 0):
            raise DataError(f"the estimate rate must be a positive number of Hz, got {rate}")

        def loop() -> None:
            period, tick = 1.0 / rate, time.perf_counter()
            while not self._closed:
                callback(self.estimate())
                tick += period
                now = time.perf_counter()
                tick = max(tick, now - period)  # skip missed ticks
                time.sleep(max(0.0, tick - now))

        t = threading.Thread(target=loop, name="intentnav-every", daemon=True)
        self._timers.append(t)
        t.start()

    def close(self) -> None:
        """Stop the segmenting and periodic threads (pending frames are dropped)."""
        with self._wake:
            self._closed = True
            self._wake.notify()
        for t in [self._thread, *self._timers]:
            if t is not None:
                t.join(timeout=10)

    def __enter__(self) -> IntentStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- output -----------------------------------------------------------------------------
    def status(self) -> str:
        """Why an estimate would not be ready now ('' when it would be)."""
        with self._lock:
            return self._not_ready()[0]

    def _not_ready(self) -> tuple[str, np.ndarray | None, Camera | None]:
        """(reason, past (M, 2) metres, the frame's camera) with the lock held; reason ''
        when ready. The frame's camera comes from the vehicle pose at its stamp, which may
        have arrived after the frame itself."""
        reason, past = self._history()
        if reason:
            return reason, None, None
        assert self._frame is not None and self._info is not None
        vehicle = self._vehicle_at(self._frame.stamp)
        if vehicle is None:
            return f"no odometry at the newest frame's time ({self._frame.stamp:.3f} s)", None, None
        pose = vehicle @ self.mount
        _, width, height = self._info
        try:
            camera = Camera.from_matrices(self._frame.K, pose[:3, :3], pose[:3, 3], width, height).require_ground()
        except DataError as exc:
            return f"camera pose unusable: {one_line(str(exc))}", None, None
        return "", past, camera

    def _history(self) -> tuple[str, np.ndarray | None]:
        if not self._poses:
            return "waiting for odometry", None
        now = self._poses[-1][0]
        span = now - self._poses[0][0]
        if span < self.horizon - 1e-9:
            return f"odometry covers {span:.1f} s of the {self.horizon:.1f} s of history needed", None
        if self._info is None:
            return "waiting for camera_info", None
        if self._frame is None:
            return "waiting for a segmented camera frame", None
        age = now - self._frame.stamp
        if age > self.cfg.max_image_age:
            return f"newest segmented frame is {age:.2f} s old (limit {self.cfg.max_image_age:g} s)", None
        if age < -self.cfg.pose_tolerance:
            return f"newest frame is {-age:.2f} s ahead of the odometry", None
        times, poses = self._pose_arrays()
        xy = poses[:, :2, 3]
        grid = now - self.cfg.dt * np.arange(self.obs_len - 1, -1, -1)
        past = np.stack([np.interp(grid, times, xy[:, 0]), np.interp(grid, times, xy[:, 1])], axis=1)
        return "", past

    def _pose_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The buffered odometry: stamps (T,) s and vehicle poses (T, 4, 4). Lock held."""
        times = np.fromiter((t for t, _ in self._poses), float, len(self._poses))
        return times, np.stack([T for _, T in self._poses])

    def _kinematics(self, now: float) -> np.ndarray:
        """(3,) the vehicle's yaw, yaw rate and forward speed at ``now`` from the odometry,
        computed as the dataset computes them (``odometry_kinematics``). Lock held."""
        times, poses = self._pose_arrays()
        yaw = np.arctan2(poses[:, 1, 0], poses[:, 0, 0])
        return odometry_kinematics(times, poses[:, :2, 3], yaw, np.array([now]))[0]

    def estimate(self) -> OnlineEstimate:
        """The current k intentions from the newest pose and frame, or not-ready with the
        reason. Estimate i of this stream is seeded with ``cfg.seed + i``."""
        t0 = time.perf_counter()
        with self._lock:
            reason, past, camera = self._not_ready()
            if reason:
                return OnlineEstimate(ready=False, reason=reason)
            assert past is not None and camera is not None and self._frame is not None
            frame, now = self._frame, self._poses[-1][0]
            kinematics = self._kinematics(now) if self.estimator.motion.kinematics else None
            pose_age = t0 - self._pose_arrival
            seed = self.cfg.seed + self._count
            self._count += 1
        try:
            with self._memory_lock:
                out = self.estimator.estimate(
                    past,
                    None,
                    camera,
                    traversability=frame.traversability,
                    seed=seed,
                    memory=self.memory,
                    free_space=frame.free_space,
                    prior=self.prior,
                    kinematics=kinematics,
                )
        except DataError as exc:  # e.g. a resampled step longer than any walk allows
            with self._lock:
                self._problem("estimate", f"estimate refused: {one_line(str(exc))}")
            return OnlineEstimate(ready=False, reason=f"inconsistent input: {one_line(str(exc))}")
        done = time.perf_counter()
        return OnlineEstimate(
            ready=True,
            stamp=now,
            trajectories=out.trajectories,
            likelihood=out.likelihood,
            rejected=out.rejected,
            past=past,
            proposals=out.proposals,
            accepted=out.accepted,
            acceptance_rate=out.acceptance_rate,
            capped=out.capped,
            image_stamp=frame.stamp,
            image_age=now - frame.stamp,
            pose_age=pose_age,
            latency=done - frame.arrival,
            compute=done - t0,
            image=frame.image,
            camera=camera,
            traversability=frame.traversability,
        )
