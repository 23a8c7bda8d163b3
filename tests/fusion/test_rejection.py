import numpy as np
import pytest

from intentnav.fusion.rejection import FusionConfig, rejection_sample


def _gaussian_problem(seed: int = 0):
    """Proposal x ~ N(0, 1) (1 waypoint, 2-D, second coordinate 0); L(x) = exp(-x^2 / 2).
    Target ∝ N(0, 1) L = N(0, 1/2); acceptance rate E[L] = 1 / sqrt(2)."""
    rng = np.random.default_rng(seed)

    def propose(active, n):
        x = rng.normal(size=(active.size, n, 1, 1))
        return np.concatenate([x, np.zeros_like(x)], axis=-1)

    def likelihood(active, props):
        return np.exp(-(props[:, :, 0, 0] ** 2) / 2)

    return propose, likelihood


def test_sampler_is_exact():
    propose, likelihood = _gaussian_problem()
    res = rejection_sample(propose, likelihood, 50, FusionConfig(k=400, batch=64, seed=1))
    x = res.samples[..., 0, 0].ravel()  # 20 000 accepted samples
    assert x.size == 20000 and not res.capped.any()
    # Acceptance rate = E[L] within 4 sigma.
    n = res.proposals.sum()
    rate = (res.acceptance_rate * res.proposals).sum() / n  # all acceptances, beyond k too
    p = 1 / np.sqrt(2)
    assert abs(rate - p) < 4 * np.sqrt(p * (1 - p) / n)
    # Histogram against N(0, 1/2): every bin within 4 sigma of its expected count.
    from math import erf

    edges = np.linspace(-2.5, 2.5, 21)
    cdf = np.array([0.5 * (1 + erf(e)) for e in edges])  # N(0, 1/2): erf(x / (sqrt(2) s)) = erf(x)
    expected = np.diff(cdf) * x.size
    counts, _ = np.histogram(x, edges)
    sigma = np.sqrt(expected * (1 - expected / x.size))
    assert (np.abs(counts - expected) < 4 * sigma).all()
    assert np.var(x) == pytest.approx(0.5, rel=0.05)


def test_cap_reports_and_falls_back_to_most_likely():
    def propose(active, n):
        base = np.arange(n, dtype=float)[None, :, None, None]
        return np.broadcast_to(np.concatenate([base, base], -1), (active.size, n, 1, 2)).copy()

    def likelihood(active, props):  # window 0: nothing acceptable; window 1: everything
        lik = np.zeros(props.shape[:2])
        lik[active == 1] = 1.0
        lik[(active[:, None] == 0) & (props[:, :, 0, 0] == 3)] = 1e-12  # window 0's best
        return lik

    res = rejection_sample(propose, likelihood, 2, FusionConfig(k=4, batch=5, max_proposals=12), keep_rejected=True)
    assert res.capped.tolist() == [True, False]
    assert res.accepted.tolist() == [0, 4]
    assert res.proposals.tolist() == [12, 5]
    assert res.acceptance_rate[1] == pytest.approx(1.0)
    assert res.samples[0, 0, 0, 0] == 3.0  # the fallback starts with the most likely
    assert len(res.rejected[0]) == 12 and len(res.rejected[1]) == 0


def test_seeded_and_repeatable():
    a = rejection_sample(*_gaussian_problem(3), 5, FusionConfig(k=10, seed=7))
    b = rejection_sample(*_gaussian_problem(3), 5, FusionConfig(k=10, seed=7))
    np.testing.assert_array_equal(a.samples, b.samples)
    np.testing.assert_array_equal(a.proposals, b.proposals)


def test_invalid_likelihood_is_refused():
    propose, _ = _gaussian_problem()
    with pytest.raises(ValueError, match="outside"):
        rejection_sample(propose, lambda a, p: np.full(p.shape[:2], 2.0), 1, FusionConfig(k=2))
    with pytest.raises(ValueError, match="finite"):
        rejection_sample(propose, lambda a, p: np.full(p.shape[:2], np.nan), 1, FusionConfig(k=2))
