"""Running the options on one bag's windows: fusion in time order, paired seeds, and each row's
scores (see ``evaluation.ablation``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from intentnav.data.windows import SceneInputs, WindowSet
from intentnav.estimator import IntentEstimator
from intentnav.evaluation.ablation.options import Option, options
from intentnav.evaluation.experiments import evaluate
from intentnav.fusion.rejection import FusionConfig
from intentnav.metrics import scene_violations
from intentnav.model.motion import MotionModel
from intentnav.scene.memory import GroundMemory
from intentnav.scene.prior import PriorConfig, TrackPrior
from intentnav.scene.traversability import TraversabilityConfig, waypoint_likelihood

if TYPE_CHECKING:
    pass


def training_prior(train: WindowSet, floor: float, bandwidth: float = 0.5) -> TrackPrior:
    """Where the training bags' rider went: each training window's current position (windows
    are one step apart, so these are the drives' tracks), bag by bag."""
    return TrackPrior.from_tracks(train.tracks("bag"), PriorConfig(floor=floor, bandwidth=bandwidth))


def fuse_in_time_order(
    est: IntentEstimator,
    windows: WindowSet,
    scene: SceneInputs,
    seed: int,
    memory: GroundMemory | None,
    prior: TrackPrior | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rejection sampling window by window in time order (window i seeded seed * 100003 + i,
    the same for every option: paired comparisons). With ``memory``, each window sees a
    GroundMemory of the frames of the windows before it. Returns samples (W, k, N, 2) metres,
    each window's acceptance rate (W,) and the scene likelihood of each true waypoint (W, N)."""
    samples = np.zeros((len(windows), est.fusion.k, windows.pred_len, 2))
    acceptance = np.zeros(len(windows))
    truth = np.zeros((len(windows), windows.pred_len))
    free = scene.free_space if est.trav_cfg.occlusion else None
    for i in np.argsort(windows.extras["time"], kind="stable"):
        current = windows.past[i, -1]
        truth[i] = waypoint_likelihood(
            (windows.future[i] - current)[None, None],
            scene.cameras[i].relative_to(current)[None],
            scene.maps,
            scene.map_index[i : i + 1],
            est.trav_cfg,
            memory,
            current[None],
            free,
            prior,
        )[0, 0]
        res = est.estimate_batch(
            windows.past[i : i + 1],
            scene.maps,
            [scene.cameras[i]],
            scene.map_index[i : i + 1],
            seed=seed * 100_003 + int(i),
            memory=memory,
            free_space=free,
            prior=prior,
            kinematics=None if windows.kinematics is None else windows.kinematics[i : i + 1],
        )
        samples[i], acceptance[i] = res.samples[0], res.acceptance_rate[0]
        if memory is not None:
            rows = None if free is None else free[scene.map_index[i]]
            stamp = float(windows.extras["time"][i])
            memory.add(scene.map(i), scene.cameras[i], stamp, rows, est.trav_cfg.occlusion_margin)
    return samples, acceptance, truth


def out_of_view(windows: WindowSet, scene: SceneInputs) -> np.ndarray:
    """(W,) bool: the true future has a waypoint outside the camera's view (not at the foot,
    not in the blind zone below the image where the scene has one)."""
    res = []
    for i in range(len(windows)):
        cam = scene.cameras[i]
        pix, _, vis = cam.project(windows.future[i])
        below = np.isfinite(pix).all(-1) & (pix[:, 1] >= cam.height - 0.5) & scene.blind_zone
        near = np.linalg.norm(windows.future[i] - windows.past[i, -1], axis=-1) <= 0.5
        res.append(bool((~(vis | below | near)).any()))
    return np.array(res)


def hidden_truth(windows: WindowSet, oracle: SceneInputs, margin: float) -> np.ndarray:
    """(W, N) bool: true waypoints that the ground-truth labels (``oracle``, with free-space
    rows) show hidden behind a non-ground object that is not a structure (``TraversabilityConfig.structures``),
    more than ``margin`` metres beyond its foot."""
    if oracle.free_space is None:
        raise ValueError("the oracle scene inputs need free-space rows")
    # With outside_value 1 an occluded waypoint scores max(pixel, 1) = 1 where the unaware
    # rule reads the occluder's pixel: the difference marks exactly the occluded ones.
    aware = TraversabilityConfig(occlusion=True, occlusion_margin=margin, outside_value=1.0)
    plain = TraversabilityConfig(outside_value=1.0)
    cur = windows.past[:, -1]
    offsets = (windows.future - cur[:, None])[:, None]
    g = np.stack([oracle.cameras[i].relative_to(cur[i]) for i in range(len(windows))])
    a = waypoint_likelihood(offsets, g, oracle.maps, oracle.map_index, aware, free_space=oracle.free_space)
    b = waypoint_likelihood(offsets, g, oracle.maps, oracle.map_index, plain)
    return np.asarray(a[:, 0] > b[:, 0])


def run_options(
    motion: MotionModel,
    windows: WindowSet,
    scene: SceneInputs,
    train: WindowSet,
    seed: int,
    chosen: dict[str, Option],
    blocked: Callable[[np.ndarray], np.ndarray] | None = None,
    hidden: np.ndarray | None = None,
    k: int = 20,
    keep: tuple[str, ...] = (),
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, dict[str, Any]], dict[str, np.ndarray]]:
    """Every option of ``chosen`` for one motion model and seed. ``blocked`` (world points
    -> bool, where the world is known) gives the violation rates; ``hidden`` (W, N) the
    occluded true waypoints. Returns a row per option (the first must be "paper": recovery is
    measured against it) and the samples of the options named in ``keep``."""
    if next(iter(chosen)) != "paper":
        raise ValueError("the first option must be the paper's rule")
    outside = out_of_view(windows, scene)
    priors: dict[tuple[float, float], TrackPrior] = {}
    rows: dict[str, dict[str, Any]] = {}
    kept: dict[str, np.ndarray] = {}
    paper_truth = np.zeros(0)
    for name, o in chosen.items():
        est = IntentEstimator(
            motion, None, o.traversability(scene.blind_zone), FusionConfig(k=k, seed=seed, beta=o.beta)
        )
        prior = None
        if o.prior:
            key = (o.prior_floor, o.prior_bandwidth)
            if key not in priors:
                priors[key] = training_prior(train, *key)
            prior = priors[key]
        samples, acceptance, truth = fuse_in_time_order(
            est, windows, scene, seed, GroundMemory() if o.memory else None, prior
        )
        if name == "paper":
            paper_truth = truth
        if name in keep:
            kept[name] = samples
        zero = paper_truth <= 0
        row = option_row(samples, acceptance, windows, outside, blocked)
        row.update(
            seed=seed,
            truth_zero=float((truth <= 0).mean()),
            truth_recovered=float((truth[zero] > 0).mean()) if zero.any() else float("nan"),
            truth_hidden_recovered=float("nan"),
            min_k_ade_per_window=np.linalg.norm(samples - windows.future[:, None], axis=-1).mean(-1).min(1),
        )
        if hidden is not None and (hidden & zero).any():
            row["truth_hidden_recovered"] = float((truth[hidden & zero] > 0).mean())
        rows[name] = row
        if progress is not None:
            progress(f"{name}: min_{k} ADE {row['metrics']['min_k_per_agent']['ade']:.3f}")
    return rows, kept


def option_row(
    samples: np.ndarray,
    acceptance: np.ndarray,
    windows: WindowSet,
    outside: np.ndarray,
    blocked: Callable[[np.ndarray], np.ndarray] | None = None,
) -> dict[str, Any]:
    """What an option did to ``windows``: the metrics of its samples (W, k, N, 2) metres, its
    mean acceptance rate (``acceptance`` (W,)), min_k ADE on the windows ``outside`` (W,) bool
    whose true future leaves the view, and with ``blocked`` (world points -> bool, where the
    world is known) the shares of accepted waypoints and segments on blocked ground."""
    sub = evaluate(samples[outside], windows.subset(np.flatnonzero(outside))) if outside.any() else None
    row: dict[str, Any] = {
        "metrics": evaluate(samples, windows)["metrics"],
        "acceptance_rate": float(acceptance.mean()),
        "out_of_view_min_k_ade": float("nan") if sub is None else sub["metrics"]["min_k_per_agent"]["ade"],
    }
    if blocked is not None:
        row["violations"] = scene_violations(samples, windows.past[:, -1], blocked)
    return row


def summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Means over seeds of one option's rows (``runs``), the rows themselves kept (without
    their per-window arrays)."""

    def mean(*path: str) -> float:
        vals = []
        for r in runs:
            v: Any = r
            for key in path:
                v = v[key]
            vals.append(float(v))
        vals = [v for v in vals if np.isfinite(v)]
        return float(np.mean(vals)) if vals else float("nan")

    out: dict[str, Any] = {"runs": [{k: v for k, v in r.items() if not isinstance(v, np.ndarray)} for r in runs]}
    for proto in ("random", "mean", "min_k_per_agent"):
        for m in ("ade", "fde"):
            out[f"{proto}_{m}"] = mean("metrics", proto, m)
    for key in ("acceptance_rate", "out_of_view_min_k_ade", "truth_zero", "truth_recovered", "truth_hidden_recovered"):
        if all(key in r for r in runs):  # where the truth's scores were measured (the bags)
            out[key] = mean(key)
    if all("violations" in r for r in runs):
        out["violations_waypoints"] = mean("violations", "waypoints")
        out["violations_segments"] = mean("violations", "segments")
    return out


def beta_sweep(rows: dict[str, dict[str, Any]]) -> dict[str, list[float]]:
    """The soft-acceptance trade-off: the options of ``rows`` (option -> summary) that change
    only beta (the paper's rule is beta 1, no scene beta 0), in order of beta, with their
    random / mean / min_k ADE (m), acceptance rate and share of accepted waypoints violating
    the world (nan where the world is not known)."""
    pure = {name: o.beta for name, o in options().items() if replace(o, beta=1.0) == Option()}
    present = sorted((b, name) for name, b in pure.items() if name in rows)
    keys = ("random_ade", "mean_ade", "min_k_per_agent_ade", "acceptance_rate", "violations_waypoints")
    return {
        "beta": [b for b, _ in present],
        **{key: [float(rows[name].get(key, float("nan"))) for _, name in present] for key in keys},
    }


RECOVERED_KINDS = ("its true future passes behind an occluder", "its true future leaves the view")


def recovered_cases(
    windows: WindowSet, scene: SceneInputs, paper: dict[str, Any], other: dict[str, Any], hidden: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Up to two windows where the paper's rule fails and ``other`` (an option's row of
    ``run_options``) recovers: the true future passing behind an occluder, and leaving the
    view; each the one whose per-window min_k ADE improves most. Returns their indices and
    their kinds (indices into ``RECOVERED_KINDS``); a kind with no such window is left out."""
    gain = paper["min_k_ade_per_window"] - other["min_k_ade_per_window"]
    out: list[int] = []
    kinds: list[int] = []
    for kind, pool in enumerate((hidden.any(1), out_of_view(windows, scene))):
        score = np.where(pool & (gain > 0), gain, -np.inf)
        score[out] = -np.inf
        if np.isfinite(score).any():
            out.append(int(np.argmax(score)))
            kinds.append(kind)
    return np.asarray(out, dtype=np.int64), np.asarray(kinds, dtype=np.int64)


def fuse_by_moment(
    est: IntentEstimator,
    windows: WindowSet,
    scene: SceneInputs,
    seed: int,
    base: TrackPrior | None = None,
    timed: list[np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Rejection sampling of the windows sharing a present (extras ``time``, s, and ``file``)
    together, seeded per moment (seed * 100 003 + its first window: paired across options).
    With ``base``, a prior that learns as the recording goes on: window w sees ``base`` (e.g.
    other recordings of the same place) plus every position of its own recording observed up to
    its present, ``timed[file]`` rows (time s, x, y metres); nothing after. Returns samples
    (W, k, N, 2) metres and each window's acceptance rate (W,)."""
    if base is not None and timed is None:
        raise ValueError("a causal prior needs the recordings' timed positions")
    samples = np.zeros((len(windows), est.fusion.k, windows.pred_len, 2))
    acceptance = np.zeros(len(windows))
    time, file = windows.extras["time"], windows.extras["file"]
    for f in np.unique(file):
        prior = None if base is None else base.copy()
        rows = np.zeros((0, 3)) if timed is None else timed[int(f)][np.argsort(timed[int(f)][:, 0], kind="stable")]
        added = 0
        for t in np.unique(time[file == f]):
            upto = int(np.searchsorted(rows[:, 0], t, side="right"))
            if prior is not None:
                prior.add(rows[added:upto, 1:])
            added = upto
            idx = np.flatnonzero((file == f) & (time == t))
            res = est.estimate_batch(
                windows.past[idx],
                scene.maps,
                [scene.cameras[i] for i in idx],
                scene.map_index[idx],
                seed=seed * 100_003 + int(idx[0]),
                prior=prior,
                group=windows.group[idx],  # a model with neighbours sees the others of the moment
                kinematics=None if windows.kinematics is None else windows.kinematics[idx],
            )
            samples[idx], acceptance[idx] = res.samples, res.acceptance_rate
    return samples, acceptance
