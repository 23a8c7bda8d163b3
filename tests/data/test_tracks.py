import numpy as np
import pytest

from intentnav.data.tracks import Track, resample, sliding_windows, to_absolute, to_relative
from intentnav.errors import DataError


def test_resample_regular_grid_interpolates_linearly():
    t = np.array([0.0, 0.3, 0.6, 0.9, 1.2])
    pos = np.stack([t * 2.0, -t], axis=1)  # 2 m/s in x, -1 m/s in y
    (piece,) = resample(Track(pos, t), dt=0.5, max_gap=0.5)
    np.testing.assert_allclose(piece.times, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(piece.positions, [[0, 0], [1, -0.5], [2, -1]])


def test_resample_splits_at_gaps_instead_of_interpolating():
    t = np.array([0.0, 0.5, 1.0, 3.0, 3.5])
    pos = np.arange(10, dtype=float).reshape(5, 2)
    pieces = resample(Track(pos, t, "a"), dt=0.5)
    assert [len(p) for p in pieces] == [3, 2]
    np.testing.assert_allclose(pieces[1].times, [3.0, 3.5])
    np.testing.assert_allclose(pieces[1].positions, pos[3:])
    assert pieces[1].agent_id == "a#1"


def test_track_rejects_bad_input():
    with pytest.raises(DataError, match="non-finite"):
        Track(np.array([[0.0, np.nan]]), np.array([0.0]))
    with pytest.raises(DataError, match="not strictly increasing at sample 2"):
        Track(np.zeros((3, 2)), np.array([0.0, 1.0, 1.0]))
    with pytest.raises(DataError, match=r"\(T, 2\)"):
        Track(np.zeros((3, 3)), np.arange(3.0))


def test_sliding_windows_hand_made():
    pos = np.stack([np.arange(6.0), np.zeros(6)], axis=1)
    past, fut = sliding_windows(pos, obs_len=3, pred_len=2)
    assert past.shape == (2, 3, 2) and fut.shape == (2, 2, 2)
    np.testing.assert_array_equal(past[1, :, 0], [1, 2, 3])
    np.testing.assert_array_equal(fut[1, :, 0], [4, 5])
    # Too short for one window: none, with the right trailing shapes.
    past, fut = sliding_windows(pos[:4], obs_len=3, pred_len=2)
    assert past.shape == (0, 3, 2) and fut.shape == (0, 2, 2)


def test_relative_roundtrip():
    rng = np.random.default_rng(0)
    traj = rng.normal(size=(4, 7, 2)).cumsum(1)
    rel = to_relative(traj)
    assert (rel[:, 0] == 0).all()
    np.testing.assert_allclose(to_absolute(rel[:, 1:], traj[:, 0]), traj[:, 1:])


def test_odometry_kinematics_of_a_circle_driven_forwards_and_backwards():
    """1.2 m/s on a circle at 0.4 rad/s, sampled at 20 Hz, with the yaw crossing +-pi."""
    from intentnav.data.tracks import odometry_kinematics

    t = np.arange(0, 12, 0.05)
    v, w, r = 1.2, 0.4, 3.0
    yaw = w * t + 2.5
    xy = np.stack([r * np.sin(yaw), -r * np.cos(yaw)], 1)  # heading yaw at radius v / w
    xy *= v / w / r
    wrapped = (yaw + np.pi) % (2 * np.pi) - np.pi
    at = np.array([2.0, 2.02, 5.0])  # 2.02: between odometry stamps
    kin = odometry_kinematics(t, xy, wrapped, at)
    np.testing.assert_allclose(kin[:, 0], (w * at + 2.5 + np.pi) % (2 * np.pi) - np.pi, atol=1e-3)
    np.testing.assert_allclose(kin[:, 1], w, atol=1e-9)  # across the wrap too
    np.testing.assert_allclose(kin[:, 2], v, rtol=1e-3)
    back = odometry_kinematics(t, xy[::-1], wrapped[::-1], at)  # the same path, driven in reverse
    np.testing.assert_allclose(back[:, 1:], np.tile([-w, -v], (3, 1)), rtol=1e-3)
    with pytest.raises(DataError, match="positions"):
        odometry_kinematics(t, xy[:-1], wrapped, at)


def test_quaternion_yaw_and_missing_orientations():
    from intentnav.data.bags.read import quaternion_yaw
    from intentnav.data.rosmsgs import yaw_quaternion

    q = np.array([yaw_quaternion(a) for a in (0.3, -2.0, 3.1)])
    np.testing.assert_allclose(quaternion_yaw(q), [0.3, -2.0, 3.1], atol=1e-12)
    np.testing.assert_allclose(quaternion_yaw(2 * q), [0.3, -2.0, 3.1], atol=1e-12)  # unnormalised
    assert np.isnan(quaternion_yaw(np.zeros((1, 4)))).all()  # odometry that leaves it zero
