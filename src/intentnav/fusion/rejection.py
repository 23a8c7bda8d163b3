"""Probabilistic fusion by rejection sampling (the paper's § III-C).

Target: P(X~ | X, I) ∝ P(X~ | X) L(X~), with the GAN as the proposal P(X~ | X) and the scene
likelihood L(X~) = P(X~ | I) (geometry + traversability). A proposal is accepted with
probability L / B. The bound B = 1 is valid because L is a product of per-waypoint values in
[0, 1], so L <= 1 = B * 1 everywhere: rejection sampling with envelope B * proposal is then
exact, and every accepted sample is an independent draw from the normalised target; the
acceptance rate is E_proposal[L]. (Rejection sampling is scale invariant, so the unknown
normalisation of L does not matter; a smaller valid bound would only raise the rate.)

With ``beta`` (soft acceptance) the target is P(X~ | X) L(X~)^beta, still exact with bound 1
since L^beta <= 1: beta < 1 trusts the scene less (0: the proposals unchanged), beta > 1
more; the returned likelihoods stay L.

Proposals are drawn in rounds of ``batch`` per window that still needs samples, vectorised over
windows and samples, until ``k`` are accepted or ``max_proposals`` were drawn for a window
(with ``grow``, rounds after the first are sized by the acceptance so far, so that a window
with low acceptance needs two or three rounds, not dozens: the online estimator's setting).
The samples are the first k accepted in proposal order whatever the round sizes, so they
stay exact draws.
Fallback when the cap is hit: the missing samples are the most likely of that window's
rejected proposals (earliest first among ties; with L = 0 everywhere, simply the first
proposals), and the result flags the window. Seeded and repeatable.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from intentnav import checks

# propose(window_indices (A,), n) -> (A, n, N, 2) proposals; likelihood(window_indices,
# proposals) -> (A, n) values in [0, 1].
Propose = Callable[[np.ndarray, int], np.ndarray]
Likelihood = Callable[[np.ndarray, np.ndarray], np.ndarray]
BOUND = 1.0


@dataclass(frozen=True)
class FusionConfig:
    k: int = 20  # accepted samples per window
    batch: int = 32  # proposals per window per round
    max_proposals: int = 2000  # cap per window, so that sampling always terminates
    seed: int = 0
    grow: bool = False  # later rounds draw what the acceptance so far says is missing (x 1.5): fewer rounds
    beta: float = 1.0  # soft acceptance: accept with probability L^beta (1: the paper's; 0: the proposals)

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {"beta": (0.0, 100.0)}

    def __post_init__(self) -> None:
        checks.in_ranges(self)
        checks.whole(self.k, "k")
        checks.whole(self.batch, "batch")
        checks.whole(self.max_proposals, "max_proposals", self.k)
        checks.seed(self.seed)


@dataclass
class FusionResult:
    """What rejection sampling produced, per window b of B.

    samples: (B, k, N, 2) metres: accepted samples first, then any fallback fill.
    likelihood: (B, k) scene likelihood of each returned sample.
    accepted: (B,) int, genuinely accepted samples among ``samples`` (k unless the cap hit).
    proposals: (B,) int, proposals drawn.
    acceptance_rate: (B,) float, acceptances / proposals over every proposal drawn, counting
        acceptances beyond the k kept in the last round: an unbiased estimate of E[L].
    capped: (B,) bool, the cap was hit before k acceptances (fallback applied).
    rejected: per window, the rejected proposals (R_b, N, 2), if kept.
    """

    samples: np.ndarray
    likelihood: np.ndarray
    accepted: np.ndarray
    proposals: np.ndarray
    acceptance_rate: np.ndarray
    capped: np.ndarray
    rejected: list[np.ndarray] | None = None


def rejection_sample(
    propose: Propose,
    likelihood: Likelihood,
    num_windows: int,
    cfg: FusionConfig = FusionConfig(),
    keep_rejected: bool = False,
) -> FusionResult:
    """Draw ``cfg.k`` samples per window from proposal x likelihood (see module docstring)."""
    rng = np.random.default_rng(cfg.seed)
    k = cfg.k
    kept: list[list[np.ndarray]] = [[] for _ in range(num_windows)]
    kept_l: list[list[np.ndarray]] = [[] for _ in range(num_windows)]
    rej: list[list[np.ndarray]] = [[] for _ in range(num_windows)]
    rej_l: list[list[np.ndarray]] = [[] for _ in range(num_windows)]
    n_acc = np.zeros(num_windows, dtype=np.int64)
    drawn = np.zeros(num_windows, dtype=np.int64)
    active = np.arange(num_windows)
    while active.size:
        n = cfg.batch
        if cfg.grow and drawn[active].max() > 0:  # exactness does not depend on the round sizes
            rate = np.maximum(n_acc[active], 1) / drawn[active]
            n = max(n, int(np.ceil(((k - n_acc[active]) / rate).max() * 1.5)))
        n = int(min(n, (cfg.max_proposals - drawn[active]).max()))
        props = propose(active, n)
        lik = np.asarray(likelihood(active, props), dtype=np.float64)
        if lik.shape != props.shape[:2] or not np.isfinite(lik).all():
            raise ValueError("likelihood must return finite (A, n) values")
        if (lik < 0).any() or (lik > BOUND + 1e-9).any():
            raise ValueError(f"likelihood outside [0, {BOUND}]: the bound would be invalid")
        accept = rng.random(lik.shape) < (lik / BOUND if cfg.beta == 1.0 else (lik / BOUND) ** cfg.beta)
        # A window may not draw past its cap in this round.
        allowed = np.arange(n)[None, :] < (cfg.max_proposals - drawn[active])[:, None]
        accept &= allowed
        for row, b in enumerate(active):
            ok = accept[row]
            kept[b].append(props[row, ok])
            kept_l[b].append(lik[row, ok])
            bad = allowed[row] & ~ok
            rej[b].append(props[row, bad])
            rej_l[b].append(lik[row, bad])
        n_acc[active] += accept.sum(axis=1)
        drawn[active] += allowed.sum(axis=1)
        active = active[(n_acc[active] < k) & (drawn[active] < cfg.max_proposals)]

    samples, liks, rejected = [], [], []
    for w in range(num_windows):
        acc = np.concatenate(kept[w])
        acc_l = np.concatenate(kept_l[w])
        r = np.concatenate(rej[w])
        r_l = np.concatenate(rej_l[w])
        shape = acc.shape[1:] if acc.size else r.shape[1:]
        if acc.shape[0] >= k:
            acc, acc_l = acc[:k], acc_l[:k]
        else:
            fill = np.argsort(-r_l, kind="stable")[: k - acc.shape[0]]
            acc = np.concatenate([acc, r[fill]])
            acc_l = np.concatenate([acc_l, r_l[fill]])
        samples.append(acc.reshape(k, *shape))
        liks.append(acc_l)
        rejected.append(r)
    return FusionResult(
        samples=np.stack(samples),
        likelihood=np.stack(liks),
        accepted=np.minimum(n_acc, k),
        proposals=drawn,
        acceptance_rate=n_acc / np.maximum(drawn, 1),
        capped=n_acc < k,
        rejected=rejected if keep_rejected else None,
    )
