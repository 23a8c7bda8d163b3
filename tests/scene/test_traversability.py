import numpy as np
import pytest

from intentnav.errors import ConfigError
from intentnav.geometry.camera import Camera, look_at
from intentnav.labels import CITYSCAPES
from intentnav.scene.traversability import (
    TraversabilityConfig,
    trajectory_likelihood,
    traversability_map,
    traversable_indices,
    waypoint_likelihood,
)


def test_map_is_sum_of_traversable_probabilities():
    probs = np.zeros((19, 2, 2), dtype=np.float32)
    probs[0] = [[0.5, 0.0], [1.0, 0.2]]  # road
    probs[1] = [[0.25, 0.0], [0.0, 0.3]]  # sidewalk
    probs[2] = 1 - probs[0] - probs[1]  # building
    idx = traversable_indices(CITYSCAPES, ("road", "sidewalk"))
    np.testing.assert_allclose(traversability_map(probs, idx), [[0.75, 0.0], [1.0, 0.5]])
    with pytest.raises(ConfigError, match="not in the segmenter's labels"):
        traversable_indices(CITYSCAPES, ("lava",))


def _vehicle_camera():
    K = np.array([[160.0, 0, 160], [0, 160, 120], [0, 0, 1]])
    return Camera.from_matrices(K, *look_at([0, 0, 1.2], 0.0, 0.3), 320, 240)


def test_waypoint_rules():
    cam = _vehicle_camera()
    trav = np.zeros((1, 240, 320), dtype=np.float32)
    trav[0, :, 160:] = 1.0  # right half of the image traversable
    # current position (0, 0); waypoints: foot (0.2 m), right-ahead (visible, traversable),
    # left-ahead (visible, blocked), behind (outside), just ahead of the wheels (blind zone).
    pts = np.array([[[[0.2, 0.0], [4.0, -0.5], [4.0, 0.5], [-4.0, 0.0], [0.8, -0.05]]]])
    cfg = TraversabilityConfig(foot_radius=0.3)
    pix, _, vis = cam.project(pts[0, 0])
    assert vis.tolist() == [False, True, True, False, False] and pix[4, 1] > 239.5
    lik = waypoint_likelihood(pts, cam.relative_to([0, 0]), trav, cfg=cfg)
    np.testing.assert_allclose(lik[0, 0], [1.0, 1.0, 0.0, 0.5, 1.0])
    no_blind = TraversabilityConfig(foot_radius=0.3, blind_zone=False)
    lik = waypoint_likelihood(pts, cam.relative_to([0, 0]), trav, cfg=no_blind)
    assert lik[0, 0, 4] == 0.5
    assert trajectory_likelihood(lik)[0, 0] == 0.0


def test_nearest_pixel_lookup_and_map_index():
    # A homography camera where world metres are pixels: (x, y) -> (u, v) = (x, y).
    cam = Camera.from_homography(np.eye(3), 4, 3)
    maps = np.stack([np.arange(12, dtype=np.float32).reshape(3, 4) / 12, np.ones((3, 4))])
    pts = np.array([[[[1.4, 0.6], [3.49, 2.49], [3.6, 0.0]]]] * 2)
    cur = np.full(2, 100.0)  # the windows' current position: offsets are taken from it
    lik = waypoint_likelihood(pts - cur, cam.relative_to(cur), maps, np.array([0, 1]))
    np.testing.assert_allclose(lik[0, 0], [5 / 12, 11 / 12, 0.5])  # (1, 1), (3, 2), outside
    np.testing.assert_allclose(lik[1, 0], [1.0, 1.0, 0.5])


def test_uint8_maps_read_as_value_over_255():
    cam = Camera.from_homography(np.eye(3), 4, 3)
    maps = np.full((1, 3, 4), 51, dtype=np.uint8)
    lik = waypoint_likelihood(np.array([[[[1.0, 1.0]]]]) - 100, cam.relative_to([100, 100]), maps)
    assert lik[0, 0, 0] == pytest.approx(0.2)
