from dataclasses import replace

import numpy as np
import pytest

from intentnav.errors import ConfigError
from intentnav.fusion.rejection import FusionConfig, rejection_sample
from intentnav.geometry.camera import Camera, look_at, unproject_ground
from intentnav.metrics import scene_violations
from intentnav.scene.traversability import TraversabilityConfig, waypoint_likelihood


def test_soft_acceptance_targets_the_tempered_likelihood():
    """Two proposals, L = 1 and L = 0.25, equally likely: accepted shares are
    1 / (1 + 0.25^beta)."""
    rng = np.random.default_rng(0)

    def propose(active, n):
        return rng.integers(0, 2, (len(active), n, 1, 2)).astype(float)

    def likelihood(active, props):
        return np.where(props[..., 0, 0] == 0, 1.0, 0.25)

    for beta in (0.0, 0.5, 1.0, 2.0):
        res = rejection_sample(
            propose, likelihood, 1, FusionConfig(k=20000, batch=4096, max_proposals=10**6, beta=beta)
        )
        share = float((res.samples[0, :, 0, 0] == 0).mean())
        assert share == pytest.approx(1 / (1 + 0.25**beta), abs=0.01), beta
    with pytest.raises(ConfigError):
        FusionConfig(beta=-1.0)


def _cam():
    K = np.array([[160.0, 0, 160], [0, 160, 120], [0, 0, 1]])
    return Camera.from_matrices(K, *look_at([0, 0, 1.2], 0.0, 0.3), 320, 240)


def test_whole_path_check_catches_a_corner_cut():
    cam = _cam()
    trav = np.ones((1, 240, 320), np.float32)
    # A wall across the view 3 m ahead: find its rows by projecting x = 2.9 .. 3.1.
    pix, _, _ = cam.project(np.array([[3.1, 0.0], [2.9, 0.0]]))
    trav[0, int(np.floor(pix[0, 1])) : int(np.ceil(pix[1, 1])) + 1] = 0.0
    # Waypoints at 2 m and 4 m: both on traversable ground, the segment between crosses the wall.
    offsets = np.array([[[[1.0, 0.0], [2.0, 0.0], [4.0, 0.0]]]])
    g = cam.relative_to([0.0, 0.0])
    paper = waypoint_likelihood(offsets, g, trav, cfg=TraversabilityConfig())
    path = waypoint_likelihood(offsets, g, trav, cfg=TraversabilityConfig(path_spacing=0.1))
    np.testing.assert_allclose(paper, 1.0)
    np.testing.assert_allclose(path[0, 0], [1.0, 1.0, 0.0])
    # A densely sampled segment keeps the scale: the minimum, not a product of many points.
    np.testing.assert_allclose(
        waypoint_likelihood(offsets[..., :2, :], g, trav * 0.9, cfg=TraversabilityConfig(path_spacing=0.01)),
        0.9 * 0.9,
        rtol=1e-6,
    )
    # Each segment has its own count: a trajectory scores the same beside a wild one.
    wild = np.concatenate([offsets, [[[[1.0, 0.0], [30.0, 0.0], [60.0, 0.0]]]]], axis=1)
    cfg = TraversabilityConfig(path_spacing=0.3)
    alone = waypoint_likelihood(offsets, g, trav * 0.9 + 0.05, cfg=cfg)
    np.testing.assert_array_equal(waypoint_likelihood(wild, g, trav * 0.9 + 0.05, cfg=cfg)[:, :1], alone)


def test_scene_violations_count_waypoints_and_segments():
    samples = np.array([[[[1.0, 0.0], [2.0, 0.0]], [[0.0, 1.0], [0.0, 2.0]]]])  # (1, 2, 2, 2)

    def wall(xy):  # a wall at 1.4 < x < 1.6, and y > 1.5 is off the pavement
        return ((xy[..., 0] > 1.4) & (xy[..., 0] < 1.6)) | (xy[..., 1] > 1.5)

    v = scene_violations(samples, np.zeros((1, 2)), wall, spacing=0.05)
    assert v["waypoints"] == pytest.approx(0.25)  # the second sample's last waypoint
    assert v["segments"] == pytest.approx(0.5)  # that one, and the first sample's wall crossing


def test_footprint_keeps_the_vehicle_off_ground_its_centre_misses():
    cam = _cam()
    g = cam.relative_to([0.0, 0.0])
    # Non-traversable ground for y < -0.5 and 3.5 < x < 4.5: a pillar's foot right of the axis.
    v, u = np.mgrid[0:240, 0:320]
    xy, z = unproject_ground(np.stack([u, v], -1).astype(float), g)  # pixel centres
    with np.errstate(invalid="ignore"):
        pillar = (xy[..., 1] < -0.5) & (xy[..., 0] > 3.5) & (xy[..., 0] < 4.5) & (z > 0)
    trav = np.where(pillar, 0.0, 1.0).astype(np.float32)[None]
    offsets = np.array([[[[4.0, 0.0], [4.0, -0.3]]]])  # 0.5 m and 0.2 m from the pillar
    np.testing.assert_allclose(waypoint_likelihood(offsets, g, trav), 1.0)
    wide = waypoint_likelihood(offsets, g, trav, cfg=TraversabilityConfig(footprint_radius=0.35))
    np.testing.assert_allclose(wide[0, 0], [1.0, 0.0])
    narrow = waypoint_likelihood(offsets, g, trav, cfg=TraversabilityConfig(footprint_radius=0.1))
    np.testing.assert_allclose(narrow[0, 0], [1.0, 1.0])
    # Passing the pillar 0.2 m off between waypoints clear of it: only the swept corridor (the
    # path check's interior points, each with its footprint) sees it.
    past = np.array([[[[2.0, -0.3], [6.0, -0.3]]]])
    for cfg, want in [
        (TraversabilityConfig(footprint_radius=0.35), 1.0),
        (TraversabilityConfig(path_spacing=0.1), 1.0),
        (TraversabilityConfig(footprint_radius=0.35, path_spacing=0.1), 0.0),
    ]:
        assert waypoint_likelihood(past, g, trav, cfg=cfg)[0, 0, 1] == want, cfg


def test_an_option_says_what_it_turns_on():
    from intentnav.evaluation.ablation import Option

    assert Option().describe() == "the paper's rule"
    assert Option(footprint=0.35, prior="fallback", prior_floor=0.5).describe() == (
        "footprint 0.35 m + prior fallback floor 0.5"
    )
    assert Option(beta=2.0, occlusion=True, occlusion_margin=1.0).describe() == "occlusion 1 m + beta 2"
    assert Option(prior="product", prior_bandwidth=1.5).describe() == "prior product floor 0.2 bandwidth 1.5 m"


@pytest.mark.parametrize("model", ["flow", "gan"])
def test_the_validation_grid_moves_one_constant_of_all_at_a_time_and_parts_keep_every_option(model: str):
    from dataclasses import asdict

    from intentnav.evaluation.ablation import COMBINATIONS, GRID_CENTRES, options, split_options

    centre = GRID_CENTRES[model]
    grid = options("val", model)
    assert grid["all"] == COMBINATIONS[model] and set(options("test", model)) <= set(grid)
    assert grid.get("centre", centre) == centre
    for name, o in grid.items():
        if name.startswith(("centre, ", "centre but ")) or name == "all":
            moved = {f for f, v in asdict(o).items() if v != asdict(centre)[f]}
            # one constant each: a prior with its floor is what unseen ground scores, a footprint of
            # structures, an option turned on with its constant (memory and its trust)
            assert len(moved) <= 1 or moved in (
                {"prior", "prior_floor"},
                {"footprint", "footprint_structures"},
                {"memory", "memory_trust"},
            ), (name, moved)
    with pytest.raises(ConfigError, match="combination"):
        options("val", "sgan")
    descriptions = [o.describe() for o in grid.values()]
    assert len(set(descriptions)) == len(descriptions)  # no row is another one again
    names = list(grid)
    for n in (1, 2, 3):
        parts = split_options(names, n)
        assert len(parts) == n and all(p[0] == "paper" for p in parts)
        assert sorted(x for p in parts for x in p[1:]) == sorted(names[1:])
    assert split_options(["paper"], 2) == [["paper"]]


def test_the_footprint_kernel_equals_scoring_each_circle_point():
    from intentnav.scene import traversability as tr

    cam = _cam()
    g = cam.relative_to([0.0, 0.0])
    rng = np.random.default_rng(0)
    trav = rng.uniform(0, 1, (1, 240, 320)).astype(np.float32)
    free = rng.integers(-1, 240, (1, 320)).astype(np.float32)
    offsets = rng.normal(0, 3, (2, 16, 5, 2)) + [4.0, 0.0]
    for occlusion, structures_only in [(False, False), (True, False), (True, True)]:
        cfg = TraversabilityConfig(
            occlusion=occlusion, footprint_radius=0.35, footprint_structures_only=structures_only
        )
        got = waypoint_likelihood(offsets, g, trav, np.zeros(2, int), cfg, free_space=free)
        plain = waypoint_likelihood(
            offsets, g, trav, np.zeros(2, int), replace(cfg, footprint_radius=0.0), free_space=free
        )
        ring = np.ascontiguousarray((offsets[:, :, :, None] + 0.35 * tr.FOOTPRINT_CIRCLE).reshape(2, 16, -1, 2))
        val, st = np.empty(ring.shape[:3]), np.empty(ring.shape[:3], np.int8)
        gg = np.ascontiguousarray(np.broadcast_to(g, (2, 3, 3)))
        view = (
            gg, np.linalg.inv(gg), trav, 1.0, np.zeros(2, np.int64), cfg.foot_radius**2, True,
            free if occlusion else np.full((1, 1), -1.0, np.float32), occlusion, cfg.occlusion_margin,
            *tr.NO_PRIOR,
        )  # fmt: skip
        tr._likelihood_kernel(ring, view, val, st)
        evidence = (st == tr.IN_VIEW) | ((st == tr.AT_OCCLUDER) & (not structures_only))
        low = np.where(evidence, val, 1.0).reshape(2, 16, 5, -1).min(-1)
        np.testing.assert_array_equal(got, plain * low)
        assert (st == tr.AT_OCCLUDER).any() == occlusion  # some circle points stand on an occluder


def test_the_path_kernel_equals_scoring_each_interior_and_corridor_point():
    from intentnav.scene import traversability as tr

    cam = _cam()
    g = cam.relative_to([0.0, 0.0])
    gg = np.ascontiguousarray(np.broadcast_to(g, (2, 3, 3)))
    rng = np.random.default_rng(1)
    trav = rng.uniform(0, 1, (1, 240, 320)).astype(np.float32)
    trav[trav < 0.1] = 0.0
    free = rng.integers(-1, 240, (1, 320)).astype(np.float32)
    offsets = rng.normal(0, 1.5, (2, 16, 5, 2)).cumsum(2) + [1.0, 0.0]

    def score(pts, occlusion, occluders=True):  # (P, 2) points of window 0 -> value where in view, else 1
        pts = np.ascontiguousarray(np.asarray(pts, float).reshape(1, 1, -1, 2))
        val, st = np.empty(pts.shape[:3]), np.empty(pts.shape[:3], np.int8)
        view = (
            gg[:1], np.linalg.inv(gg[:1]), trav, 1.0, np.zeros(1, np.int64), 0.25, True,
            free if occlusion else np.full((1, 1), -1.0, np.float32), occlusion, 0.5, *tr.NO_PRIOR,
        )  # fmt: skip
        tr._likelihood_kernel(pts, view, val, st)
        evidence = (st == tr.IN_VIEW) | ((st == tr.AT_OCCLUDER) & occluders)
        return np.where(evidence, val, 1.0).ravel()

    cases = [(False, 0.0, False), (True, 0.0, False), (False, 0.35, False), (True, 0.35, False), (True, 0.35, True)]
    for occlusion, radius, structures_only in cases:
        cfg = TraversabilityConfig(
            occlusion=occlusion, footprint_radius=radius, path_spacing=0.3, footprint_structures_only=structures_only
        )
        got = waypoint_likelihood(offsets, g, trav, np.zeros(2, int), cfg, free_space=free)
        without = waypoint_likelihood(
            offsets, g, trav, np.zeros(2, int), replace(cfg, path_spacing=0.0), free_space=free
        )
        low = np.ones(offsets.shape[:3])
        for b, k, n in np.ndindex(*offsets.shape[:3]):
            start = offsets[b, k, n - 1] if n else np.zeros(2)
            seg = offsets[b, k, n] - start
            length = float(np.hypot(*seg))
            count = min(tr.MAX_INTERIOR, max(0, int(np.ceil(length / 0.3)) - 1))
            pts = start + np.arange(1, count + 1)[:, None] / (count + 1) * seg
            if not count:
                continue
            value = score(pts, occlusion)
            if radius:
                side = np.array([-seg[1], seg[0]]) * radius / length
                edges = [score(pts + d, occlusion, not structures_only) for d in (side, -side)]
                value = value * np.minimum(*edges)
            low[b, k, n] = value.min()
        np.testing.assert_allclose(got, without * low, rtol=1e-12, atol=0)
        assert (low < 1).any() and (low == 0).any()  # the check did bite


def test_the_beta_sweep_takes_the_options_that_change_only_beta_in_order(tmp_path):
    from intentnav.evaluation.ablation import BETAS, beta_sweep, options
    from intentnav.viz.figures import beta_figure

    # every option gets numbers made from its beta and whether it changes anything else
    rows = {
        name: {
            "random_ade": 1.0 + o.beta + (o.footprint > 0),
            "mean_ade": 0.5 + o.beta,
            "min_k_per_agent_ade": 0.3 + 0.1 * o.beta,
            "acceptance_rate": 1.0 / (1.0 + o.beta),
        }
        for name, o in options().items()
    }
    curve = beta_sweep(rows)
    assert curve["beta"] == sorted([0.0, 1.0, *BETAS])  # not "all" (beta 1 with every option on)
    assert curve["random_ade"] == [1.0 + b for b in curve["beta"]] and curve["acceptance_rate"][0] == 1.0
    assert all(np.isnan(curve["violations_waypoints"]))  # no world known: nothing to draw there
    assert beta_figure(curve, tmp_path / "beta.png").stat().st_size > 10_000
    del rows["beta 0.25"]
    assert 0.25 not in beta_sweep(rows)["beta"]


def test_recovered_cases_name_their_kind_when_one_is_missing(monkeypatch):
    from intentnav.evaluation import ablation

    leaves = np.array([False, True, True, False])
    monkeypatch.setattr(ablation.runs, "out_of_view", lambda windows, scene: leaves)
    paper = {"min_k_ade_per_window": np.array([1.0, 1.0, 1.0, 1.0])}
    other = {"min_k_ade_per_window": np.array([1.2, 0.9, 0.5, 0.1])}
    hidden = np.zeros((4, 8), bool)
    hidden[0, 3] = True  # behind an occluder, but every option on does worse there
    idx, kinds = ablation.recovered_cases(None, None, paper, other, hidden)
    assert idx.tolist() == [2] and kinds.tolist() == [1]  # only the out-of-view case, named so
    hidden[3, 0] = True
    idx, kinds = ablation.recovered_cases(None, None, paper, other, hidden)
    assert idx.tolist() == [3, 2] and kinds.tolist() == [0, 1]
