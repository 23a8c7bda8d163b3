import numpy as np
import pytest

from intentnav.errors import DataError
from intentnav.online.safety import heading_distribution, probability_enters, probability_near


def _straight(k: int, speed: float, angles: np.ndarray) -> np.ndarray:
    t = 0.5 * np.arange(1, 9)  # 8 waypoints, 0.5 s apart
    return np.stack([np.c_[speed * t * np.cos(a), speed * t * np.sin(a)] for a in angles[:k]])


def _dense(traj, current, dt, horizon, steps=400):
    """Brute force: the paths sampled densely in time up to the horizon."""
    pts = np.concatenate([np.broadcast_to(current, (traj.shape[0], 1, 2)), traj], axis=1)
    times = np.linspace(0, min(horizon, dt * traj.shape[1]), steps)
    grid = dt * np.arange(traj.shape[1] + 1)
    return np.stack([np.stack([np.interp(times, grid, p[:, i]) for i in range(2)], -1) for p in pts])


def _inside(points, poly):
    from matplotlib.path import Path

    return Path(poly).contains_points(points.reshape(-1, 2)).reshape(points.shape[:-1])


def test_polygon_entry_counts_paths_and_respects_the_horizon():
    # Half the paths go straight ahead (+x), half to the left (+y), at 1 m/s.
    traj = _straight(10, 1.0, np.r_[np.zeros(5), np.full(5, np.pi / 2)])
    box = np.array([[2.5, -0.5], [3.5, -0.5], [3.5, 0.5], [2.5, 0.5]])  # 2.5 to 3.5 m ahead
    p = probability_enters(traj, np.zeros(2), [box, box, box], [2.0, 2.6, 4.0])
    np.testing.assert_allclose(p, [0.0, 0.5, 0.5])
    # Corner cutting between waypoints counts: one waypoint each side of a thin wall.
    wall = np.array([[1.2, -5.0], [1.3, -5.0], [1.3, 5.0], [1.2, 5.0]])  # between 1.0 and 1.5 m
    assert probability_enters(traj, np.zeros(2), [wall], 4.0)[0] == 0.5
    # Polygons of different vertex counts in one call, either orientation.
    tri = np.array([[0.0, 2.0], [1.0, 2.2], [-1.0, 2.2]])[::-1]
    np.testing.assert_allclose(probability_enters(traj, np.zeros(2), [box, tri], 4.0), [0.5, 0.5])


def test_polygon_entry_matches_dense_sampling():
    rng = np.random.default_rng(0)
    for _ in range(30):
        traj = np.cumsum(rng.normal(0.4, 0.5, (20, 8, 2)), axis=1)
        cur = np.zeros(2)
        centre = rng.uniform(-1, 4, 2)
        ang = np.sort(rng.uniform(0, 2 * np.pi, 5))
        poly = centre + np.c_[np.cos(ang), np.sin(ang)] * rng.uniform(0.3, 1.5)
        horizon = rng.uniform(0.3, 4.5)
        dense = _dense(traj, cur, 0.5, horizon, 4000)
        brute = _inside(dense, poly).any(1).mean()
        exact = probability_enters(traj, cur, [poly], horizon)[0]
        assert exact >= brute  # exact never misses what sampling finds
        assert exact - brute <= 0.05 + 1e-12  # and sampling misses at most a grazing path


def test_near_point_matches_dense_sampling():
    rng = np.random.default_rng(1)
    traj = np.cumsum(rng.normal(0.4, 0.5, (20, 8, 2)), axis=1)
    pts = rng.uniform(-1, 4, (50, 2))
    radius = rng.uniform(0.1, 1.0, 50)
    horizon = rng.uniform(0.2, 4.5, 50)
    p = probability_near(traj, np.zeros(2), pts, radius, horizon)
    for q in range(50):
        dense = _dense(traj, np.zeros(2), 0.5, horizon[q], 20000)
        d = np.linalg.norm(dense - pts[q], axis=-1).min(1)
        assert abs(p[q] - (d <= radius[q]).mean()) <= 0.05 + 1e-12


def test_heading_distribution():
    traj = _straight(10, 1.0, np.r_[np.zeros(6), np.full(3, np.pi / 2), [0.0]])
    traj[-1] = 0.01  # one intention standing still
    h = heading_distribution(traj, np.zeros(2), horizon=2.0, bins=8)
    assert h.probability.sum() + h.stationary == pytest.approx(1.0)
    assert h.stationary == pytest.approx(0.1)
    assert h.probability[4] == pytest.approx(0.6)  # [0, pi/4)
    assert h.probability[6] == pytest.approx(0.3)  # [pi/2, 3 pi/4)
    assert 0 < h.mean < np.pi / 2 and 0 < h.resultant < 1


def test_bad_queries_get_one_line_errors():
    traj = _straight(4, 1.0, np.zeros(4))
    with pytest.raises(DataError, match="intentions must be"):
        probability_near(traj[0], np.zeros(2), np.zeros((1, 2)), 1.0, 1.0)
    with pytest.raises(DataError, match="polygons"):
        probability_enters(traj, np.zeros(2), [np.zeros((2, 2))], 1.0)
    with pytest.raises(DataError, match="horizons"):
        probability_near(traj, np.zeros(2), np.zeros((1, 2)), 1.0, -1.0)
