import numpy as np
import pytest

from intentnav.errors import DataError
from intentnav.geometry.camera import Camera, look_at
from intentnav.scene.memory import GroundMemory, MemoryConfig
from intentnav.scene.traversability import TraversabilityConfig, waypoint_likelihood

K = np.array([[160.0, 0, 160], [0, 160, 120], [0, 0, 1]])


def _cam(x: float, y: float, yaw: float) -> Camera:
    return Camera.from_matrices(K, *look_at([x, y, 1.2], yaw, 0.3), 320, 240)


def _left_half_blocked() -> np.ndarray:
    m = np.ones((240, 320), np.float32)
    m[:, :160] = 0.0  # the left half of the image: world +y side when looking along +x
    return m


def test_remembers_what_was_seen_and_nothing_else():
    mem = GroundMemory(MemoryConfig(resolution=0.1))
    mem.add(_left_half_blocked(), _cam(0, 0, 0.0), 0.0)
    val, known = mem.lookup(np.array([[5.0, 1.0], [5.0, -1.0], [-5.0, 0.0], [500.0, 0.0]]))
    assert known.tolist() == [True, True, False, False]
    np.testing.assert_allclose(val[:2], [0.0, 1.0])


def test_newer_views_outweigh_old_ones_and_recentring_keeps_them():
    cfg = MemoryConfig(resolution=0.1, radius=20.0, half_life=1.0)
    mem = GroundMemory(cfg)
    mem.add(np.zeros((240, 320), np.float32), _cam(0, 0, 0.0), 0.0)
    mem.add(np.ones((240, 320), np.float32), _cam(0, 0, 0.0), 10.0)  # 10 half-lives later
    val, _ = mem.lookup(np.array([[5.0, 0.0]]))
    assert val[0] > 0.99
    mem.add(np.ones((240, 320), np.float32), _cam(8.0, 0, 0.0), 11.0)  # moved: recentred
    val, known = mem.lookup(np.array([[5.0, 0.0], [15.0, 0.0]]))
    assert known.all() and val[0] > 0.99
    with pytest.raises(DataError, match="time order"):
        mem.add(np.ones((240, 320), np.float32), _cam(8.0, 0, 0.0), 5.0)


def test_out_of_view_waypoints_are_scored_from_memory():
    """The chair saw the left side blocked, then turned right: a waypoint on the left is now
    outside the view; the paper's rule gives it 0.5, the memory its remembered 0."""
    from intentnav.estimator import IntentEstimator
    from intentnav.fusion.rejection import FusionConfig
    from intentnav.model.baselines import ConstantVelocity

    mem = GroundMemory(MemoryConfig(resolution=0.1))
    mem.add(_left_half_blocked(), _cam(0, 0, 0.0), 0.0)
    now = _cam(0, 0, -1.2)  # turned right
    trav = np.ones((1, 240, 320), np.float32)
    left = np.array([[[[4.0, 2.0]]]])
    paper = waypoint_likelihood(left, now.relative_to([0, 0]), trav, cfg=TraversabilityConfig())
    assert paper[0, 0, 0] == 0.5
    est = IntentEstimator(ConstantVelocity(8, 1), None, fusion=FusionConfig(k=1, max_proposals=1))
    past = np.stack([np.linspace(-28.0, 0, 8), np.linspace(-14.0, 0, 8)], 1)  # next waypoint: (4, 2)
    with_mem = est.estimate_batch(past[None], trav, [now], memory=mem)
    without = est.estimate_batch(past[None], trav, [now])
    assert without.likelihood[0, 0] == 0.5 and with_mem.likelihood[0, 0] == 0.0


def test_ground_behind_an_occluder_is_not_remembered_as_the_occluder():
    """A person 3 m ahead fills the image's centre columns above their foot: without the
    free-space rows the memory writes the person onto the ground behind them (a blocked shadow);
    with them, that ground stays unknown, and only the margin beyond the foot is the person's."""
    cam = _cam(0, 0, 0.0)
    ((foot_u, foot_v),) = cam.project(np.array([[3.0, 0.0]]))[0]
    band = slice(int(foot_u) - 10, int(foot_u) + 10)
    row = int(np.floor(foot_v))  # the first non-ground pixel from the bottom: the foot's
    trav = np.ones((240, 320), np.float32)
    trav[: row + 1, band] = 0.0
    free = np.full(320, -1.0, np.float32)
    free[band] = row
    points = np.array([[6.0, 0.0], [3.2, 0.0], [2.0, 0.0], [6.0, 2.0]])
    plain = GroundMemory(MemoryConfig(resolution=0.1))
    plain.add(trav, cam, 0.0)
    val, known = plain.lookup(points)
    assert known.all() and val[0] == 0.0  # the shadow
    aware = GroundMemory(MemoryConfig(resolution=0.1))
    aware.add(trav, cam, 0.0, free, margin=0.5)
    val, known = aware.lookup(points)
    assert known.tolist() == [False, True, True, True]
    np.testing.assert_allclose(val[1:], [0.0, 1.0, 1.0])
    with pytest.raises(DataError, match="free-space rows"):
        aware.add(trav, cam, 1.0, free[:10], margin=0.5)
