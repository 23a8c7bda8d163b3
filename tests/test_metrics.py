import numpy as np
import pytest

from intentnav.metrics import (
    KDE_LOG_PDF_FLOOR,
    evaluate_samples,
    joint_min,
    kde_nll,
    min_k_curve,
    sample_errors,
    scene_violations,
    share_backwards,
)


def _case():
    # 2 agents (one window group), 2 samples, 2 steps; truth is the origin line.
    truth = np.zeros((2, 2, 2))
    samples = np.zeros((2, 2, 2, 2))
    samples[0, 0] = [[3, 4], [0, 0]]  # agent 0, sample 0: errors 5, 0 -> ADE 2.5, FDE 0
    samples[0, 1] = [[1, 0], [1, 0]]  # errors 1, 1 -> ADE 1, FDE 1
    samples[1, 0] = [[0, 1], [0, 1]]  # agent 1: ADE 1, FDE 1
    samples[1, 1] = [[0, 2], [0, 4]]  # ADE 3, FDE 4
    return samples, truth


def test_sample_errors_by_hand():
    ade, fde = sample_errors(*_case())
    np.testing.assert_allclose(ade, [[2.5, 1.0], [1.0, 3.0]])
    np.testing.assert_allclose(fde, [[0.0, 1.0], [1.0, 4.0]])


def test_protocols_by_hand():
    samples, truth = _case()
    m = evaluate_samples(samples, truth, group=np.array([7, 7]))
    assert m["random"] == pytest.approx({"ade": (2.5 + 1.0) / 2, "fde": (0.0 + 1.0) / 2})
    # Per agent: min ADE 1 and 1; min FDE 0 and 1.
    assert m["min_k_per_agent"] == pytest.approx({"ade": 1.0, "fde": 0.5})
    # Joint: ADE sums per sample 3.5, 4.0 -> 3.5 / 2 agents; FDE sums 1, 5 -> 1 / 2.
    assert m["min_k_joint_window"] == pytest.approx({"ade": 1.75, "fde": 0.5})
    # Mean of samples: agent 0 [[2,2],[0.5,0]] -> errors sqrt(8), 0.5.
    assert m["mean"]["fde"] == pytest.approx((0.5 + 2.5) / 2)
    assert m["mean"]["ade"] == pytest.approx((np.sqrt(8) + 0.5 + 1.5 + 2.5) / 4)


def test_joint_equals_per_agent_for_singleton_groups():
    rng = np.random.default_rng(1)
    err = rng.random((6, 5))
    assert joint_min(err, np.arange(6)) == pytest.approx(err.min(1).mean())
    assert joint_min(err, np.zeros(6)) >= err.min(1).mean()


def test_min_k_curve_is_monotone_and_ends_at_min_k():
    rng = np.random.default_rng(2)
    samples, truth = rng.normal(size=(10, 20, 12, 2)), rng.normal(size=(10, 12, 2))
    group = np.repeat(np.arange(5), 2)
    curve = min_k_curve(samples, truth, group)
    m = evaluate_samples(samples, truth, group)
    for key in ("ade_per_agent", "fde_per_agent", "ade_joint_window", "fde_joint_window"):
        assert all(np.diff(curve[key]) <= 1e-12)
    assert curve["ade_per_agent"][-1] == pytest.approx(m["min_k_per_agent"]["ade"])
    assert curve["fde_joint_window"][-1] == pytest.approx(m["min_k_joint_window"]["fde"])
    assert curve["ade_per_agent"][0] == pytest.approx(m["random"]["ade"])


def test_shape_checks():
    with pytest.raises(ValueError, match=r"\(W, K, N, 2\)"):
        sample_errors(np.zeros((2, 3, 2)), np.zeros((2, 3, 2)))
    with pytest.raises(ValueError, match="truth"):
        sample_errors(np.zeros((2, 3, 4, 2)), np.zeros((2, 5, 2)))


def test_kde_nll_of_a_gaussian():
    """Samples of N(0, I): the NLL at the mean approaches log(2 pi) (the KDE widens it a bit)."""
    rng = np.random.default_rng(0)
    samples = rng.normal(size=(40, 2000, 3, 2))
    nll = kde_nll(samples, np.zeros((40, 3, 2)))
    assert np.log(2 * np.pi) < nll < np.log(2 * np.pi) + 0.2
    # far from every sample the density is floored
    assert kde_nll(samples, np.full((40, 3, 2), 100.0)) == pytest.approx(-KDE_LOG_PDF_FLOOR)
    # a sharper model that is right scores better
    assert kde_nll(0.5 * samples, np.zeros((40, 3, 2))) < nll


def test_share_backwards():
    past = np.array([[[0.0, 0.0], [1.0, 0.0]]])  # heading +x
    ends = np.array([[2.0, 0.0], [0.0, 0.0], [1.0, 3.0], [-1.0, 0.5], [1.0, 0.01]])
    samples = np.repeat(ends[None, :, None], 2, axis=2)  # (1, 5, 2, 2)
    # counted: +x (ahead), -x (behind), +y (90 deg: not more), (-2, 0.5) behind; the last stays put
    assert share_backwards(samples, past) == pytest.approx(2 / 4)
    assert np.isnan(share_backwards(samples, np.zeros((1, 2, 2))))


def test_scene_violations_in_blocks_count_every_point_once():
    """50 windows with one 100 m segment make blocks of 20 windows: the shares equal those of
    every point checked at once."""
    rng = np.random.default_rng(0)
    samples = rng.normal(0, 3, (50, 20, 12, 2))
    samples[7, 3, 5] = [100.0, 0.0]
    current = rng.normal(0, 1, (50, 2))
    wall = lambda p: p[..., 0] > 2.0  # noqa: E731
    got = scene_violations(samples, current, wall)
    start = np.concatenate([current[:, None, None].repeat(20, 1), samples[:, :, :-1]], 2)
    m = int(np.ceil(np.sqrt(((samples - start) ** 2).sum(-1)).max() / 0.25))
    pts = start[..., None, :] + (np.arange(1, m + 1) / m)[:, None] * (samples - start)[..., None, :]
    bad = wall(pts)
    assert got == {"waypoints": float(bad[..., -1].mean()), "segments": float(bad.any(-1).mean())}
    assert 0 < got["waypoints"] < got["segments"] < 1
