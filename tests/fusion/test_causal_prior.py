from types import SimpleNamespace

import numpy as np

from intentnav.data.windows import WindowSet
from intentnav.evaluation.ablation import fuse_by_moment
from intentnav.scene.prior import TrackPrior


class _Recorder:
    """Stands in for an IntentEstimator: records what the prior held at each call."""

    def __init__(self):
        self.fusion = SimpleNamespace(k=2)
        self.calls = []

    def estimate_batch(self, past, maps, cameras, map_index, seed=None, prior=None, group=None, kinematics=None):
        self.calls.append((past.shape[0], None if prior is None else float(prior.visits.sum()), seed, list(group)))
        n = past.shape[0]
        return SimpleNamespace(samples=np.zeros((n, 2, 1, 2)), acceptance_rate=np.full(n, 0.25 * len(self.calls)))


def test_a_causal_prior_holds_only_what_was_observed_up_to_each_present():
    # two files; windows at times 1, 1, 2 (file 0) and 5 (file 1)
    past = np.zeros((4, 2, 2))
    windows = WindowSet(
        past, np.zeros((4, 1, 2)), np.array([7, 7, 8, 9]), 0.4, "t",
        {"time": np.array([1.0, 1.0, 2.0, 5.0]), "file": np.array([0, 0, 0, 1])},
    )  # fmt: skip
    scene = SimpleNamespace(maps=np.ones((1, 2, 2)), cameras=[None] * 4, map_index=np.zeros(4, int))
    base = TrackPrior((0, 0, 10, 10))
    base.add(np.array([[5.0, 5.0]]))
    one = float(base.visits.sum())  # what one position adds (all of its kernel is on the grid)
    timed = [
        np.array([[0.5, 1, 1], [1.0, 2, 2], [1.5, 3, 3], [3.0, 4, 4]]),  # time, x, y
        np.array([[4.0, 6, 6], [6.0, 7, 7]]),
    ]
    est = _Recorder()
    out, acceptance = fuse_by_moment(est, windows, scene, 0, base, timed)
    assert out.shape == (4, 2, 1, 2)
    sizes = [c[0] for c in est.calls]
    held = [round(c[1] / one) for c in est.calls]
    # time 1: base + 2 rows; time 2: base + 3; file 1 at time 5: base + 1 (its own rows only)
    assert sizes == [2, 1, 1] and held == [3, 4, 2]
    assert [c[3] for c in est.calls] == [[7, 7], [8], [9]]  # a model with neighbours gets the windows' groups
    assert float(base.visits.sum()) == one  # the base prior itself is untouched
    np.testing.assert_array_equal(acceptance, [0.25, 0.25, 0.5, 0.75])  # each window its moment's rate
    # without a prior the same moments, the same seeds (paired across options), no prior
    bare = _Recorder()
    fuse_by_moment(bare, windows, scene, 0)
    assert [(c[0], c[1], c[2]) for c in bare.calls] == [(c[0], None, c[2]) for c in est.calls]
