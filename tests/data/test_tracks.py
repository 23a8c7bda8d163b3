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
