"""Results do not depend on where the world frame's origin lies (map / UTM frames sit 10^5 to
10^7 m from theirs): translating everything by up to 10^7 m changes outputs by < 1e-6 m."""

import numpy as np
import pytest
import torch

from intentnav.errors import DataError
from intentnav.estimator import IntentEstimator
from intentnav.fusion.rejection import FusionConfig
from intentnav.geometry.camera import Camera, look_at
from intentnav.model.config import GanConfig
from intentnav.model.generator import Generator
from intentnav.model.motion import sample_futures

OFFSETS = [np.array(o) for o in ([3e3, -2e3], [5e5, 6e6], [-1e6, 1e6], [1e7 - 100, 100 - 1e7])]  # positions <= 10^7 m
K = np.array([[160.0, 0, 160], [0, 160, 120], [0, 0, 1]])


@pytest.fixture(scope="module")
def generator():
    torch.manual_seed(0)
    return Generator(GanConfig()).eval()


def _past(n=4):
    steps = np.random.default_rng(0).normal([1.0, 0.2], 0.1, (n, 8, 2))
    return np.cumsum(steps, axis=1) - np.cumsum(steps, axis=1)[:, -1:]  # current position at 0


@pytest.mark.parametrize("off", OFFSETS, ids=lambda o: f"{o[0]:g},{o[1]:g}")
def test_samples_are_translation_invariant(generator, off):
    past = _past()
    a = sample_futures(generator, past, 20, seed=1)
    b = sample_futures(generator, past + off, 20, seed=1) - off
    assert np.abs(a - b).max() < 1e-6


@pytest.mark.parametrize("off", OFFSETS, ids=lambda o: f"{o[0]:g},{o[1]:g}")
def test_estimates_are_translation_invariant(generator, off):
    rng = np.random.default_rng(2)
    trav = (rng.random((240, 320)) > 0.3).astype(np.float32)
    est = IntentEstimator(generator, None, fusion=FusionConfig(k=20, seed=4))
    R, t = look_at([0.0, 0.0, 1.2], 0.2, 0.3)
    near = Camera.from_matrices(K, R, t, 320, 240)
    far = Camera.from_matrices(K, R, t + [off[0], off[1], 0.0], 320, 240)
    past = _past(1)[0]
    a = est.estimate(past, None, near, traversability=trav)
    b = est.estimate(past + off, None, far, traversability=trav)
    assert (a.proposals, a.accepted) == (b.proposals, b.accepted)
    assert np.abs(a.trajectories - (b.trajectories - off)).max() < 1e-6
    np.testing.assert_array_equal(a.likelihood, b.likelihood)


def test_far_cameras_are_valid_and_project_like_near_ones():
    R, t = look_at([0.0, 0.0, 1.2], 1.0, 0.25)
    near = Camera.from_matrices(K, R, t, 320, 240)
    pts = np.random.default_rng(3).uniform(-10, 10, (200, 2))
    for off in OFFSETS:
        far = Camera.from_matrices(K, R, t + [*off, 0.0], 320, 240)  # used to be "singular" at 3 km
        assert far.sees_ground()
        pa, wa, va = near.project(pts)
        pb, wb, vb = far.project(pts + off)
        np.testing.assert_array_equal(va, vb)
        # In the image: the input's own rounding at 10^7 m (2e-9 m) is all that differs.
        assert np.abs(pa[va] - pb[vb]).max() < 1e-5 and np.abs(wa - wb).max() < 1e-8


def test_cameras_must_be_above_the_ground_and_within_range():
    R, _ = look_at([0.0, 0.0, 1.0], 0.0, 0.3)
    with pytest.raises(DataError, match="above the ground"):
        Camera.from_matrices(K, R, [0, 0, -0.5], 320, 240)
    with pytest.raises(DataError, match="above the ground"):
        Camera.from_matrices(K, R, [0, 0, 0.0], 320, 240)
    with pytest.raises(DataError, match="from the origin"):
        Camera.from_matrices(K, R, [2e7, 0, 1.0], 320, 240)
    # The singularity test is scale-free: a tiny camera 1 mm up is fine, a flat one is not.
    assert Camera.from_matrices(K, R, [0, 0, 1e-3], 320, 240).sees_ground()
    with pytest.raises(DataError, match="singular"):
        Camera.from_homography(np.array([[1.0, 0, 0], [2.0, 0, 0], [0, 0, 1.0]]), 320, 240)
