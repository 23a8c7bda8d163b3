import numpy as np
import pytest
import torch

from intentnav.errors import DataError
from intentnav.estimator import IntentEstimator
from intentnav.fusion.rejection import FusionConfig
from intentnav.geometry.camera import Camera, look_at
from intentnav.labels import CITYSCAPES_PALETTE
from intentnav.model.config import GanConfig
from intentnav.model.generator import Generator
from intentnav.scene.segmenters import OracleSegmenter
from intentnav.scene.traversability import TraversabilityConfig


def _setup():
    K = np.array([[160.0, 0, 160], [0, 160, 120], [0, 0, 1]])
    cam = Camera.from_matrices(K, *look_at([0, 0, 1.2], 0.0, 0.3), 320, 240)
    labels = np.full((240, 320), 2, dtype=np.int64)  # building everywhere...
    labels[:, 160:] = 1  # ...but the right half of the image is sidewalk
    torch.manual_seed(0)
    gen = Generator(GanConfig(obs_len=8, pred_len=8))
    est = IntentEstimator(gen, OracleSegmenter(), TraversabilityConfig(foot_radius=0.3), FusionConfig(k=10, seed=0))
    past = np.stack([np.linspace(-3.5, 0, 8), np.zeros(8)], 1)  # driving along +x at 0.5 m/step
    return est, cam, CITYSCAPES_PALETTE[labels], past


def test_estimate_is_scene_compliant_with_diagnostics():
    est, cam, image, past = _setup()
    out = est.estimate(past, image, cam, seed=1)
    assert out.trajectories.shape == (10, 8, 2)
    assert out.proposals >= 10 and out.accepted == 10 and not out.capped
    assert out.acceptance_rate * out.proposals >= 10  # every acceptance counts, beyond k too
    assert out.acceptance_rate < 1  # the untrained GAN also proposes into the building
    assert out.traversability.shape == (240, 320)
    assert (out.likelihood > 0).all()
    # Accepted waypoints that are visible land on the traversable half (u >= 160).
    pix, _, vis = cam.project(out.trajectories)
    assert (pix[vis][:, 0] >= 159.5).all()
    # Same seed, same answer.
    again = est.estimate(past, image, cam, seed=1)
    np.testing.assert_array_equal(out.trajectories, again.trajectories)
    # A precomputed map gives the same result without segmentation.
    pre = est.estimate(past, None, cam, traversability=out.traversability, seed=1)
    np.testing.assert_array_equal(out.trajectories, pre.trajectories)


def test_nothing_traversable_hits_the_cap_and_says_so():
    est, cam, image, past = _setup()
    blocked = np.zeros((240, 320), dtype=np.float32)
    est.fusion = FusionConfig(k=10, max_proposals=64)
    far = past + np.array([0.0, 50.0])  # far from the foot radius, the window starts elsewhere
    out = est.estimate(far, None, cam, traversability=blocked)
    assert out.proposals == 64 and out.capped and out.trajectories.shape == (10, 8, 2)
    assert np.isfinite(out.trajectories).all()


def test_bad_inputs():
    est, cam, image, past = _setup()
    with pytest.raises(DataError, match="image is 160 x 120 pixels but the camera is 320 x 240"):
        est.estimate(past, image[:120, :160], cam)
    with pytest.raises(DataError, match=r"past must be \(8 x 2\) metres"):
        est.estimate(past[:5], image, cam)
    sky = Camera.from_matrices(cam.K, *look_at([0, 0, 1.2], 0.0, -1.2), 320, 240)
    with pytest.raises(DataError, match="sees no ground"):
        est.estimate(past, image, sky)
    with pytest.raises(DataError, match="grayscale"):
        est.estimate(past, image[..., 0], cam)


def test_inputs_are_checked_at_the_boundary():
    """Each bad input gets the project's own error with one line, never NaN or a traceback."""
    from intentnav.errors import ConfigError

    est, cam, image, past = _setup()
    trav = np.ones((240, 320), np.float32)
    bad_past = {
        "huge": past * 1e39,
        "nan": np.where(np.arange(16).reshape(8, 2) == 3, np.nan, past),
        "teleport": past + np.r_[np.zeros((7, 2)), [[100.0, 0.0]]],
        "text": [["a", "b"]] * 8,
    }
    for name, p in bad_past.items():
        with pytest.raises(DataError) as err:
            est.estimate(p, None, cam, traversability=trav)
        assert "\n" not in str(err.value), name
    # Maps: float in [0, 1], uint8 = P x 255, bool; a uint8 map of ones is ambiguous.
    ones = np.ones((240, 320), np.uint8)
    with pytest.raises(DataError, match="ambiguous"):
        est.estimate(past, None, cam, traversability=ones)
    a = est.estimate(past, None, cam, traversability=ones.astype(bool), seed=1)
    b = est.estimate(past, None, cam, traversability=ones * 255, seed=1)
    c = est.estimate(past, None, cam, traversability=ones.astype(np.float32).tolist(), seed=1)  # a list
    assert a.acceptance_rate == b.acceptance_rate == c.acceptance_rate > 0
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    with pytest.raises(DataError, match=r"\[0, 1\]"):
        est.estimate(past, None, cam, traversability=trav * 2)
    with pytest.raises(DataError, match="empty"):
        est.estimate(past, np.zeros((0, 0, 3), np.uint8), cam)
    for seed in (-1, 1.5, 2**70, True):
        with pytest.raises(ConfigError, match="seed"):
            est.estimate(past, None, cam, traversability=trav, seed=seed)
    for k in (0, -3, 2.5):
        with pytest.raises(ConfigError, match="k must"):
            FusionConfig(k=k)
    with pytest.raises(DataError, match="is empty"):
        est.estimate_batch(np.zeros((0, 8, 2)), trav[None], [])
    with pytest.raises(DataError, match="k must hold 9 numbers"):
        Camera.from_camera_info({"k": [1, 0, 0, 1], "width": 320, "height": 240}, np.eye(4))


def test_batch_estimates_give_a_social_model_the_whole_batch_as_neighbours():
    from intentnav.model.flow import FlowConfig, FlowNet

    _, cam, _, past = _setup()
    torch.manual_seed(0)
    flow = FlowNet(FlowConfig(obs_len=8, pred_len=8, hidden_dim=16, layers=1, neighbours=2))
    est = IntentEstimator(flow, None, TraversabilityConfig(foot_radius=0.3), FusionConfig(k=5, seed=0))
    pasts = np.stack([past, past + [0.0, 1.0], past + [0.0, -2.0]])
    maps = np.ones((1, 240, 320), np.float32)  # everything traversable: the proposals are accepted as drawn

    def run(group):
        return est.estimate_batch(pasts, maps, [cam] * 3, np.zeros(3, int), seed=1, group=group).samples

    alone = run(None)
    np.testing.assert_array_equal(run(np.arange(3)), alone)  # a group of one has no neighbours
    together = run(np.zeros(3, int))
    assert not np.allclose(together, alone)  # the network sees the other two
    np.testing.assert_array_equal(est.propose(pasts, 5, 1, np.arange(3)), est.propose(pasts, 5, 1))


def test_segment_gives_free_space_rows_that_skip_structures():
    """With occlusion awareness the estimator's segmentation also gives the free-space rows:
    a building's columns occlude nothing (-1), a person's columns start at its foot."""
    _, cam, _, _ = _setup()
    labels = np.full((240, 320), 1, dtype=np.int64)  # sidewalk...
    labels[:100, :160] = 2  # ...a building's face on the left, up to row 99
    labels[:150, 200:210] = 11  # ...a person on the right, feet at row 149
    est = IntentEstimator(
        Generator(GanConfig()), OracleSegmenter(), TraversabilityConfig(occlusion=True), FusionConfig(k=2)
    )
    trav, free = est.segment(CITYSCAPES_PALETTE[labels], cam)
    assert free is not None and trav.shape == (240, 320)
    np.testing.assert_array_equal(free[:160], -1)
    np.testing.assert_array_equal(free[200:210], 149)
    np.testing.assert_array_equal(free[210:], -1)  # all ground: nothing in front occludes


def test_scene_calibration_scores_the_accepted_samples_where_the_truth_goes():
    """A fan of proposals (noisy CV, 40° heading noise) and a scene whose right half is
    sidewalk: with the scene, a truth veering right is more likely (lower NLL), one veering
    left into the building less, and fewer samples turn back."""
    from intentnav.data.windows import SceneInputs, WindowSet
    from intentnav.evaluation.experiments import calibration, scene_calibration, scene_estimator
    from intentnav.model.baselines import NoisyConstantVelocity

    _, cam, image, past = _setup()
    trav = (np.asarray(image) == CITYSCAPES_PALETTE[1]).all(-1).astype(np.float32)[None]  # (1, H, W)
    heading = np.cumsum(np.full(8, np.radians(12.0)))  # turning 12° a step
    futures = {}
    for side, sign in (("right", -1.0), ("left", 1.0)):
        steps = 0.5 * np.stack([np.cos(sign * heading), np.sin(sign * heading)], -1)
        futures[side] = np.cumsum(steps, 0)
    pasts = np.repeat(past[None], 6, 0)
    model = NoisyConstantVelocity(8, 8, angle_std_deg=40.0, log_speed_std=0.2)
    scene = SceneInputs(trav, (cam,) * 6, np.zeros(6, dtype=np.int64), blind_zone=True)
    est = scene_estimator(model, scene, k=20)
    nll = {}
    for side, fut in futures.items():
        ws = WindowSet(pasts, np.repeat(fut[None], 6, 0), np.arange(6), 0.5)
        plain, fused = calibration(model, ws, 0, 400), scene_calibration(est, ws, scene, 0, 400)
        assert fused["windows"] == 6 and fused["samples"] == 400 and fused["capped_windows"] == 0
        assert fused["backwards_share"] < plain["backwards_share"]
        nll[side] = (plain["kde_nll"], fused["kde_nll"])
        assert scene_calibration(est, ws, scene, 0, 400) == fused  # seeded
    assert nll["right"][1] < nll["right"][0] - 0.1 and nll["left"][1] > nll["left"][0] + 0.1


def test_estimate_batch_takes_neighbour_features_computed_elsewhere():
    from intentnav.model.flow import FlowConfig, FlowNet
    from intentnav.model.motion import neighbour_features

    torch.manual_seed(0)
    net = FlowNet(FlowConfig(obs_len=8, pred_len=8, hidden_dim=32, layers=2, neighbours=2))
    est = IntentEstimator(net, None, TraversabilityConfig(foot_radius=0.3), FusionConfig(k=5, seed=0))
    _, cam, image, past = _setup()
    trav = (np.asarray(image) == CITYSCAPES_PALETTE[1]).all(-1).astype(np.float32)[None]
    pasts = past[None] + np.array([[0.0, 0.0], [1.0, 0.5], [0.0, -0.5], [2.0, 0.0]])[:, None]
    group = np.array([0, 0, 1, 1])

    def fused(**kw):
        return est.estimate_batch(pasts, trav, [cam] * 4, np.zeros(4, dtype=np.int64), seed=3, **kw).samples

    together = fused(group=group)
    assert np.array_equal(fused(neighbours=neighbour_features(pasts, group, 2)), together)
    assert not np.array_equal(fused(group=np.arange(4)), together)  # alone, the flow sees no one
