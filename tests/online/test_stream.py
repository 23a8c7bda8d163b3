import time

import numpy as np
import pytest
import torch

from intentnav.errors import DataError
from intentnav.estimator import IntentEstimator
from intentnav.fusion.rejection import FusionConfig
from intentnav.geometry.camera import mount_matrix
from intentnav.labels import CITYSCAPES_PALETTE
from intentnav.model.config import GanConfig
from intentnav.model.generator import Generator
from intentnav.online.stream import IntentStream, OnlineConfig
from intentnav.scene.segmenters import OracleSegmenter

K = np.array([[160.0, 0, 160], [0, 160, 120], [0, 0, 1]])
IMAGE = CITYSCAPES_PALETTE[np.ones((240, 320), np.int64)]  # sidewalk everywhere
MOUNT = mount_matrix(0.3, 0.0, 1.2, 0.0, 0.3, 0.0)
YAW0 = np.array([0.0, 0.0, 0.0, 1.0])


def _stream(threaded: bool = False, **cfg) -> IntentStream:
    torch.manual_seed(0)
    est = IntentEstimator(Generator(GanConfig()), OracleSegmenter(), fusion=FusionConfig(k=10))
    s = IntentStream(est, MOUNT, OnlineConfig(**cfg), threaded=threaded)
    s.set_camera_info(K, 320, 240)
    return s


def _drive(s: IntentStream, t0: float, t1: float, x0: float = 0.0, rate: float = 20.0) -> float:
    """Poses along +x at 1 m/s from t0 to t1 (inclusive), an image every 0.5 s; returns x."""
    x = x0
    for t in np.arange(t0, t1 + 1e-9, 1 / rate):
        x = x0 + (t - t0)
        s.add_pose(t, [x, 0.0, 0.0], YAW0)
        if abs(t * 2 - round(t * 2)) < 1e-9:
            s.add_image(t, IMAGE)
    return x


def _wait_ready(s: IntentStream) -> None:
    for _ in range(500):
        if not s.status():
            return
        time.sleep(0.01)


def test_ready_after_history_and_a_frame_with_stamps_and_ages():
    s = _stream()
    assert "waiting for odometry" in s.estimate().reason
    _drive(s, 100.0, 102.0)
    out = s.estimate()
    assert not out.ready and "odometry covers 2.0 s of the 3.5 s" in out.reason
    x = _drive(s, 102.05, 104.0, x0=2.05)
    out = s.estimate()
    assert out.ready, out.reason
    assert out.trajectories.shape == (10, 8, 2) and out.stamp == pytest.approx(104.0)
    np.testing.assert_allclose(out.past[-1], [x, 0.0])
    np.testing.assert_allclose(np.diff(out.past[:, 0]), 0.5)  # resampled at dt
    assert out.image_stamp == pytest.approx(104.0) and out.image_age == pytest.approx(0.0)
    assert out.latency >= out.compute > 0 and out.accepted == 10
    assert s.problems.total() == 0


def test_threaded_segmentation_gives_the_same_intentions():
    sync = _stream()
    _drive(sync, 0.0, 4.0)
    with _stream(threaded=True) as threaded:
        _drive(threaded, 0.0, 4.0)
        _wait_ready(threaded)
        a, b = sync.estimate(), threaded.estimate()
    assert a.ready and b.ready
    np.testing.assert_array_equal(a.trajectories, b.trajectories)


def test_stale_frames_are_not_used():
    s = _stream(max_image_age=1.0)
    _drive(s, 0.0, 4.0)
    for t in np.arange(4.05, 5.6, 0.05):  # odometry goes on, the camera is silent
        s.add_pose(t, [t, 0, 0], YAW0)
    out = s.estimate()
    assert not out.ready and "old (limit 1 s)" in out.reason


@pytest.mark.parametrize(
    "fault, kind",
    [
        ("backwards", "time_backwards"),
        ("jump", "pose_jump"),
        ("gap", "pose_gap"),
    ],
)
def test_inconsistent_odometry_resets_and_old_frames_are_never_used(fault, kind):
    s = _stream()
    x = _drive(s, 0.0, 4.0)
    assert s.estimate().ready
    t = {"backwards": 3.0, "jump": 4.05, "gap": 6.0}[fault]
    pos = x + (50.0 if fault == "jump" else 0.05)
    s.add_pose(t, [pos, 0, 0], YAW0)
    out = s.estimate()
    assert not out.ready and s.problems[kind] == 1 and "history reset" in s.last_problem
    # Enough new odometry, but no frame since the reset: still not ready.
    for i in range(1, 80):
        s.add_pose(t + i * 0.05, [pos + i * 0.05, 0, 0], YAW0)
    out = s.estimate()
    assert not out.ready and out.reason == "waiting for a segmented camera frame"
    s.add_image(t + 79 * 0.05, IMAGE)
    assert s.estimate().ready


def test_bad_messages_are_dropped_with_a_reason_and_the_stream_goes_on():
    s = _stream()
    _drive(s, 0.0, 4.0)
    assert not s.add_pose(4.05, [np.nan, 0, 0], YAW0) and s.problems["bad_pose"] == 1
    assert not s.add_pose(4.05, [4.05, 0, 0], [0, 0, 0, 0]) and "quaternion" in s.last_problem
    assert not s.add_pose(4.0, [4.0, 0, 0], YAW0) and s.problems["duplicate_pose"] == 1
    assert not s.add_image(4.0, IMAGE[:120]) and "camera_info says 320 x 240" in s.last_problem
    assert not s.add_image(4.0, IMAGE[..., 0]) and "grayscale" in s.last_problem
    assert not s.add_image(4.0, IMAGE.astype(np.float32)) and "uint8" in s.last_problem
    assert not s.add_image(50.0, IMAGE) and "far ahead of the odometry" in s.last_problem
    assert not s.add_image(2.0, IMAGE) and "older than the limit" in s.last_problem
    assert not s.set_camera_info(np.full((3, 3), np.nan), 320, 240)
    assert s.estimate().ready  # none of it touched the consistent state
    # New intrinsics: the frame taken with the old ones is dropped.
    assert s.set_camera_info(K * [[1.1], [1.1], [1]], 320, 240)
    assert not s.estimate().ready and "camera_info changed" in s.last_problem
    s.add_image(4.0, IMAGE)
    assert s.estimate().ready


def test_a_frame_may_arrive_before_the_odometry_of_its_time():
    s = _stream()
    _drive(s, 0.0, 4.0)
    s.add_image(4.3, IMAGE)  # taken at 4.3 s; the odometry has reached 4.0 s
    out = s.estimate()
    assert not out.ready and "0.30 s ahead of the odometry" in out.reason
    for t in (4.05, 4.1, 4.15, 4.2, 4.25, 4.3):
        s.add_pose(t, [t, 0, 0], YAW0)
    out = s.estimate()
    assert out.ready and out.image_stamp == pytest.approx(4.3)


def test_no_camera_info_means_no_frames():
    torch.manual_seed(0)
    est = IntentEstimator(Generator(GanConfig()), OracleSegmenter(), fusion=FusionConfig(k=10))
    s = IntentStream(est, MOUNT, threaded=False)
    _drive(s, 0.0, 4.0)
    assert s.problems["no_camera_info"] == 9
    assert s.estimate().reason == "waiting for camera_info"


def test_estimates_at_a_set_rate():
    got = []
    with _stream(threaded=True) as s:
        _drive(s, 0.0, 4.0)
        _wait_ready(s)
        s.every(50.0, got.append)
        deadline = time.monotonic() + 60.0  # generous: a loaded machine slows the estimates, not the count
        while sum(e.ready for e in got) < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
    assert sum(e.ready for e in got) >= 5
    seeds_differ = not np.array_equal(got[-1].trajectories, got[-2].trajectories)
    assert seeds_differ  # each estimate is a new draw


def test_ground_memory_fills_from_frames_and_forgets_on_reset():
    s = _stream(memory=True)
    _drive(s, 0.0, 4.0)
    assert s.memory is not None and s.memory.weight.sum() > 0
    _, known = s.memory.lookup(np.array([[3.0, 0.0], [-50.0, 0.0]]))
    assert known.tolist() == [True, False]  # seen from the early frames; never seen
    assert s.estimate().ready
    s.add_pose(3.0, [3.0, 0, 0], YAW0)  # back in time: reset
    assert s.memory.weight.sum() == 0


def test_a_model_trained_with_kinematics_gets_them_from_the_odometry():
    """A flow conditioned on the vehicle's kinematics: the stream computes them from its poses
    as the dataset does (``odometry_kinematics``), so its estimate equals the estimator's on
    the same past, camera, kinematics and seed."""
    from intentnav.data.rosmsgs import yaw_quaternion
    from intentnav.data.tracks import odometry_kinematics
    from intentnav.model.flow import FlowConfig, FlowNet

    torch.manual_seed(0)
    flow = FlowNet(FlowConfig(hidden_dim=16, layers=1, kinematics=True, reverse=False)).eval()
    est = IntentEstimator(flow, OracleSegmenter(), fusion=FusionConfig(k=10))
    s = IntentStream(est, MOUNT, OnlineConfig(), threaded=False)
    s.set_camera_info(K, 320, 240)
    t = np.arange(0.0, 4.0 + 1e-9, 0.05)
    yaw = 0.3 * t  # turning left at 0.3 rad/s, 1 m/s
    xy = np.stack([np.sin(yaw), 1 - np.cos(yaw)], 1) / 0.3
    for ti, p, a in zip(t, xy, yaw, strict=True):
        s.add_pose(ti, [*p, 0.0], yaw_quaternion(a))
        if abs(ti * 2 - round(ti * 2)) < 1e-9:
            s.add_image(ti, IMAGE)
    out = s.estimate()
    assert out.ready, (out.reason, s.last_problem)
    kin = odometry_kinematics(t, xy, yaw, np.array([4.0]))[0]
    np.testing.assert_allclose(kin[1:], [0.3, 1.0], rtol=1e-3)
    assert out.camera is not None and out.traversability is not None
    direct = est.estimate(out.past, None, out.camera, traversability=out.traversability, seed=0, kinematics=kin)
    np.testing.assert_array_equal(out.trajectories, direct.trajectories)
    with pytest.raises(DataError, match="kinematics"):
        est.estimate(out.past, None, out.camera, traversability=out.traversability, seed=0)


def test_the_default_mount_is_the_simulators_camera():
    import numpy as np

    from intentnav.online.build import default_mount
    from intentnav.sim.recorder import camera_in_vehicle
    from intentnav.sim.renderer import CameraConfig

    assert np.array_equal(default_mount(), camera_in_vehicle(CameraConfig()))
