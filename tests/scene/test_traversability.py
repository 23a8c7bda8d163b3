from dataclasses import replace

import numpy as np
import pytest

from intentnav.errors import ConfigError, DataError
from intentnav.geometry.camera import Camera, look_at
from intentnav.labels import CITYSCAPES
from intentnav.scene.prior import PriorConfig, TrackPrior
from intentnav.scene.traversability import (
    TraversabilityConfig,
    free_space_rows,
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


def _pole_scene():
    """The vehicle camera and a map where a pole stands 4 m ahead: its pixels, from its foot
    up, are neither traversable nor ground; everything else is sidewalk."""
    cam = _vehicle_camera()
    (pix,), _, _ = cam.project(np.array([[4.0, 0.0]]))
    foot_row = int(np.floor(pix[1] + 0.5))
    trav = np.ones((1, 240, 320), dtype=np.float32)
    trav[0, : foot_row + 1, 150:171] = 0.0
    return cam, trav, free_space_rows(trav[0])[None]


def test_free_space_rows_are_the_first_non_ground_pixel_from_the_bottom():
    ground = np.ones((5, 3))
    ground[1, 0] = ground[3, 0] = 0.0  # column 0: first non-ground from the bottom is row 3
    ground[0, 1] = 0.2  # column 1: row 0; column 2: all ground
    np.testing.assert_array_equal(free_space_rows(ground), [3, 0, -1])
    # a structure at the boundary (column 0's row 3) is no occluder; one above it (row 1) does not matter
    structure = np.zeros((5, 3))
    structure[3, 0] = 0.9
    structure[1, 1] = 1.0
    np.testing.assert_array_equal(free_space_rows(ground, structure), [-1, 0, -1])
    with pytest.raises(DataError, match="structure map"):
        free_space_rows(ground, structure[:4])


def test_a_waypoint_behind_a_structure_keeps_the_papers_reading():
    """A building's face is the first non-ground pixel like a pole, but the ground behind it
    is the building: with the structure map its columns occlude nothing."""
    cam, trav, _ = _pole_scene()
    face = np.zeros_like(trav[0])
    face[trav[0] == 0] = 1.0  # the same pixels, now a building's
    cfg = TraversabilityConfig(occlusion=True, occlusion_margin=0.5)
    pts = np.array([[[[7.0, 0.0], [7.0, 2.0]]]])
    g = cam.relative_to([0, 0])
    lik = waypoint_likelihood(pts, g, trav, cfg=cfg, free_space=free_space_rows(trav[0], face)[None])
    np.testing.assert_allclose(lik[0, 0], [0.0, 1.0])


def test_occlusion_lifts_waypoints_behind_an_occluder_to_unknown():
    cam, trav, free = _pole_scene()
    # behind the pole (7 m), at its foot (4.2 m, within the margin), beside it (visible, 7 m)
    pts = np.array([[[[7.0, 0.0], [4.2, 0.0], [7.0, 2.0]]]])
    g = cam.relative_to([0, 0])
    paper = waypoint_likelihood(pts, g, trav)
    np.testing.assert_allclose(paper[0, 0], [0.0, 0.0, 1.0])
    cfg = TraversabilityConfig(occlusion=True, occlusion_margin=0.5)
    aware = waypoint_likelihood(pts, g, trav, cfg=cfg, free_space=free)
    np.testing.assert_allclose(aware[0, 0], [0.5, 0.0, 1.0])
    # an occluded waypoint takes the memory's value like one outside the view
    from intentnav.scene.memory import GroundMemory

    class Seen(GroundMemory):
        def lookup(self, points):
            return np.full(points.shape[:-1], 0.9), np.ones(points.shape[:-1], bool)

    remembered = waypoint_likelihood(pts, g, trav, cfg=cfg, free_space=free, memory=Seen(), origins=np.zeros((1, 2)))
    np.testing.assert_allclose(remembered[0, 0], [0.9, 0.0, 1.0])
    # a partly trusted memory lies between what it saw and the unseen value
    half = replace(cfg, memory_trust=0.25)
    blended = waypoint_likelihood(pts, g, trav, cfg=half, free_space=free, memory=Seen(), origins=np.zeros((1, 2)))
    np.testing.assert_allclose(blended[0, 0], [0.25 * 0.9 + 0.75 * 0.5, 0.0, 1.0])
    with pytest.raises(ValueError, match="free-space"):
        waypoint_likelihood(pts, g, trav, cfg=cfg)


def test_a_footprint_of_structures_only_passes_beside_a_pole_but_not_beside_a_building():
    """The circle around a waypoint beside a pole reads the pole; with structures only it is no
    evidence there, but a building's face (its columns occlude nothing) still zeroes it."""
    cam, trav, free = _pole_scene()
    face = np.zeros_like(trav[0])
    face[trav[0] == 0] = 1.0
    building = free_space_rows(trav[0], face)[None]
    pts = np.array([[[[4.3, 0.3], [4.3, 0.5], [4.3, 2.0]]]])  # beside the pole; clear of it
    g = cam.relative_to([0, 0])
    cfg = TraversabilityConfig(occlusion=True, occlusion_margin=0.5, footprint_radius=0.35)
    only = replace(cfg, footprint_structures_only=True)
    np.testing.assert_array_equal(waypoint_likelihood(pts, g, trav, cfg=cfg, free_space=free)[0, 0], [0, 0, 1])
    np.testing.assert_array_equal(waypoint_likelihood(pts, g, trav, cfg=only, free_space=free)[0, 0], [1, 1, 1])
    np.testing.assert_array_equal(waypoint_likelihood(pts, g, trav, cfg=only, free_space=building)[0, 0], [0, 0, 1])
    # the waypoint itself still reads the pole
    on = np.array([[[[4.0, 0.0]]]])
    assert waypoint_likelihood(on, g, trav, cfg=only, free_space=free)[0, 0, 0] == 0.0
    with pytest.raises(ConfigError, match="occlusion"):
        TraversabilityConfig(footprint_radius=0.35, footprint_structures_only=True)


def test_unseen_ground_scores_its_value_which_a_prior_of_floor_1_equals():
    cam, trav, _ = _pole_scene()
    pts = np.array([[[[-3.5, 0.0], [-3.5, 6.0], [5.0, 3.0]]]])  # two behind the camera, one in view
    g, o = cam.relative_to([0, 0]), np.zeros((1, 2))
    paper = waypoint_likelihood(pts, g, trav)
    lifted = waypoint_likelihood(pts, g, trav, cfg=TraversabilityConfig(outside_value=1.0))
    np.testing.assert_array_equal(paper[0, 0, :2], [0.5, 0.5])
    np.testing.assert_array_equal(lifted[0, 0], [1.0, 1.0, paper[0, 0, 2]])
    flat = TrackPrior.from_tracks([np.array([[-3.5, 0.0]])], PriorConfig(floor=1.0))
    np.testing.assert_array_equal(waypoint_likelihood(pts, g, trav, prior=flat, origins=o), lifted)


def test_prior_fills_unknown_waypoints_and_combines_in_view():
    cam, trav, _ = _pole_scene()
    trav[0, :, :100] = 0.25  # the left of the image: a doubtful reading
    prior = TrackPrior.from_tracks(
        [np.array([[-4.0, 0.0], [-3.0, 0.0]]), np.array([[5.0, 3.0]])], PriorConfig(floor=0.2)
    )
    # behind the camera on a track, behind off any track, in view where a track passed (left)
    pts = np.array([[[[-3.5, 0.0], [-3.5, 6.0], [5.0, 3.0]]]])
    (pix,), _, vis = cam.project(pts[0, 0, 2:])
    assert vis[0] and pix[0] < 100
    g, o = cam.relative_to([0, 0]), np.zeros((1, 2))
    on_track = prior.lookup(np.array([-3.5, 0.0]))
    assert on_track > 0.6 and prior.lookup(np.array([-3.5, 6.0])) == pytest.approx(0.2)
    fallback = waypoint_likelihood(pts, g, trav, prior=prior, origins=o)
    np.testing.assert_allclose(fallback[0, 0], [on_track, 0.2, 0.25])
    here = prior.lookup(np.array([5.0, 3.0]))
    for mode, want in (("max", max(0.25, here)), ("product", 0.25 * here)):
        lik = waypoint_likelihood(pts, g, trav, cfg=TraversabilityConfig(prior_combine=mode), prior=prior, origins=o)
        np.testing.assert_allclose(lik[0, 0, 2], want)
    with pytest.raises(ConfigError, match="prior_combine"):
        TraversabilityConfig(prior_combine="sum")


def test_path_and_footprint_points_read_the_prior_combined_with_the_map():
    # world metres are pixels; column 10 is blocked on the map, but a track walked along it
    cam = Camera.from_homography(np.eye(3), 20, 20)
    trav = np.ones((1, 20, 20), dtype=np.float32)
    trav[0, :, 10] = 0.0
    prior = TrackPrior.from_tracks([np.stack([np.full(20, 10.0), np.arange(20.0)], 1)], PriorConfig(floor=0.2))
    cur = np.array([5.0, 5.0])
    circle = np.array([9.0, 5.0]) + np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], 1)
    interior = np.stack([5.0 + np.arange(1, 20) / 2, np.full(19, 5.0)], 1)  # 0.5 m apart from (5, 5) to (15, 5)

    def lowest_on_column(points):  # the lowest prior value of the checked points on column 10
        on = points[np.floor(points[:, 0] + 0.5) == 10]
        assert len(on) >= 2
        return prior.lookup(on).min()

    cases = (
        (np.array([[[[4.0, 0.0]]]]), TraversabilityConfig(footprint_radius=1.0), lowest_on_column(circle)),
        (np.array([[[[10.0, 0.0]]]]), TraversabilityConfig(path_spacing=0.5), lowest_on_column(interior)),
    )
    for pts, cfg, walked in cases:
        assert walked > 0.6
        alone = waypoint_likelihood(pts, cam.relative_to(cur), trav, cfg=cfg, prior=prior, origins=cur[None])
        assert alone[0, 0, 0] == 0.0  # fallback: the prior is not read in view
        lifted = replace(cfg, prior_combine="max")
        lik = waypoint_likelihood(pts, cam.relative_to(cur), trav, cfg=lifted, prior=prior, origins=cur[None])
        np.testing.assert_allclose(lik[0, 0, 0], walked)
        product = replace(cfg, prior_combine="product")
        lik = waypoint_likelihood(pts, cam.relative_to(cur), trav, cfg=product, prior=prior, origins=cur[None])
        assert lik[0, 0, 0] == 0.0


def test_prior_is_floor_far_from_tracks_and_grows_with_visits():
    cfg = PriorConfig(resolution=0.1, bandwidth=0.3, saturation=2.0, floor=0.1)
    prior = TrackPrior((0.0, 0.0, 10.0, 10.0), cfg)
    x = np.array([5.0, 5.0])
    assert prior.lookup(x) == pytest.approx(0.1)
    prior.add(x[None])
    once = prior.lookup(x)
    prior.add(x[None])
    twice = prior.lookup(x)
    assert 0.1 < once < twice < 1.0
    assert twice == pytest.approx(0.1 + 0.9 * (1 - np.exp(-2 * prior.visits.max() / 2 / cfg.saturation)), rel=0.05)
    assert prior.lookup(np.array([9.0, 9.0])) == pytest.approx(0.1)
    assert prior.lookup(np.array([500.0, 5.0])) == pytest.approx(0.1)  # off the grid
    assert prior.values().min() >= 0.1 and prior.values().max() < 1.0
    # the values are kept until the next visit, which the kernels then read
    before = prior.values()
    assert prior.values() is before and not before.flags.writeable
    prior.add(np.array([[2.0, 2.0]]))
    assert prior.values()[70, 70] > before[70, 70]  # (2, 2): the grid starts 5 m (the margin) below 0
