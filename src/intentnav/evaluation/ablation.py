"""The scene model's options beside the paper's rule, on one bag's windows (the ablation of
``benchmark scene-options`` and of the reproduce report).

Options (each against the paper's rule on the same windows, seeds and proposals):
- ``path`` (``TraversabilityConfig.path_spacing``): each segment between waypoints checked too;
- ``memory`` (``scene.memory.GroundMemory``): waypoints outside the view scored from what the
  earlier frames of the bag saw there;
- ``footprint`` (``TraversabilityConfig.footprint_radius``): a circle as wide as the vehicle
  checked around each point, not only the point;
- ``occlusion`` (``TraversabilityConfig.occlusion``): waypoints behind the free-space boundary
  count as unseen, not blocked;
- ``prior`` (``scene.prior.TrackPrior``): where the training bags' rider went, combined with
  the segmentation (``prior_combine``);
- ``beta`` (``FusionConfig.beta``): soft acceptance with probability L^beta, from beta = 0 (no
  scene: the proposals) through 1 (the paper's) to 3 (``BETAS``; ``beta_sweep`` is the
  trade-off curve);
- ``all``: every option on.
Windows are fused one by one in time order (the memory needs the frames before each window)
with per-window seeds shared by every option, so the rows are paired.

Per option: ADE/FDE of the random, mean and min_k selections, the acceptance rate, the
*violation rate* (where the world is known, the simulator: the share of accepted waypoints,
and of their segments checked every 0.25 m, on ground that is not traversable), min_k ADE on
the windows whose true future leaves the camera's view, and how the option scores the *true*
futures: the share of true waypoints scored 0, and of those the paper's rule scores 0, the share
it recovers (scores above 0) — all of them, and those hidden behind an occluder.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from intentnav.data.windows import SceneInputs, WindowSet
from intentnav.errors import ConfigError
from intentnav.estimator import IntentEstimator
from intentnav.evaluation.experiments import evaluate
from intentnav.fusion.rejection import FusionConfig
from intentnav.metrics import scene_violations
from intentnav.model.motion import MotionModel
from intentnav.scene.memory import GroundMemory
from intentnav.scene.prior import PriorConfig, TrackPrior
from intentnav.scene.traversability import TraversabilityConfig, waypoint_likelihood

if TYPE_CHECKING:
    from intentnav.sim.world import World

PATH_SPACING = 0.25  # metres


@dataclass(frozen=True)
class Option:
    """What one row changes against the paper's rule."""

    path_spacing: float = 0.0
    footprint: float = 0.0  # metres
    footprint_structures: bool = False  # the footprint reads structures only, not what one passes (needs occlusion)
    beta: float = 1.0
    memory: bool = False
    memory_trust: float = 1.0
    occlusion: bool = False
    occlusion_margin: float = 0.5
    prior: str = ""  # "" (none) or TraversabilityConfig.prior_combine
    prior_floor: float = 0.2
    prior_bandwidth: float = 0.5  # metres
    unseen: float = 0.5  # what ground nothing knows scores without a prior (the paper's 0.5)

    def describe(self) -> str:
        """What the option turns on, e.g. "footprint 0.35 m + prior fallback floor 0.5"."""
        parts = [
            f"path {self.path_spacing:g} m" if self.path_spacing else "",
            (f"footprint {self.footprint:g} m" + (" of structures" if self.footprint_structures else ""))
            if self.footprint
            else "",
            ("memory" + (f" trust {self.memory_trust:g}" if self.memory_trust != 1.0 else "")) if self.memory else "",
            f"occlusion {self.occlusion_margin:g} m" if self.occlusion else "",
            (f"prior {self.prior} floor {self.prior_floor:g}" if self.prior else "")
            + (f" bandwidth {self.prior_bandwidth:g} m" if self.prior and self.prior_bandwidth != 0.5 else ""),
            f"unseen {self.unseen:g}" if self.unseen != 0.5 else "",
            f"beta {self.beta:g}" if self.beta != 1.0 else "",
        ]
        return " + ".join(p for p in parts if p) or "the paper's rule"

    def traversability(self, blind_zone: bool) -> TraversabilityConfig:
        return TraversabilityConfig(
            blind_zone=blind_zone,
            path_spacing=self.path_spacing,
            footprint_radius=self.footprint,
            footprint_structures_only=self.footprint_structures,
            occlusion=self.occlusion,
            occlusion_margin=self.occlusion_margin,
            prior_combine=self.prior or "fallback",
            memory_trust=self.memory_trust,
            outside_value=self.unseen,
        )


# The simulated chair's half-width: the world inflates solid footprints by it (sim.world), so a
# centre closer to a wall is a collision. On the validation bag 0.25 m gains 0.001 min_20 ADE over
# it and lets 1.10 % of waypoints violate (0.35 m: 0.81 %), 0.45 m 0.75 % with a worse random sample.
FOOTPRINT = 0.35  # metres

# Each option's constants were chosen on the validation bag (`benchmark scene-options --split
# val`, flow seeds 0-2, benchmarks/results/scene_options_val.md). On the bags with walkers
# the rider follows people and the true future runs behind and through them:
# occlusion at 0.25 m is the best single option (min_20 ADE +6.7 % against no scene, the
# paper's rule +12.9 %; 1 m +12.6 %), and every footprint reads the walker beside or ahead of a
# waypoint (+38 to +60 % alone), so the combination leaves it out. A fully trusted memory lets
# turn-backs out of view through, so it counts a quarter against what unseen ground scores, and
# the path check inside the combination only looks at segments longer than 1 m. The validation
# grid moves one constant at a time from GRID_CENTRE ("centre, ..." and "centre but ...") and
# ALL is its best row by the rule "no selection (random, mean, min_k) worse than the paper's
# rule, then the best min_k". Three grids ran in turn: the first, centred on beta 1, picked
# beta 0.5; the second, centred there, lets unseen ground score 1 (the track prior's fallback with
# floor 1 is exactly that, so the combination has no prior); the third, centred on that, drops the ground
# memory (with unseen ground at 1 a remembered value can only lower a waypoint's score; the lead
# over beta 0.25 is 0.00003 m, a coin the rule tosses). The footprint of structures (a circle
# that reads buildings, walls and fences, not the walkers and poles one passes) halves the
# violations and costs every selection. DEVELOPERS.md has the tables.
GRID_CENTRE = Option(
    path_spacing=1.0,
    memory=True,
    memory_trust=0.25,
    occlusion=True,
    occlusion_margin=0.25,
    unseen=1.0,
    beta=0.5,
)
ALL = replace(GRID_CENTRE, memory=False)
# The paper's GAN proposes far more futures the scene rules out (12 % of its waypoints against the
# flow's 4.5 % on the validation bag), many of them backwards and out of view, so scoring unseen
# ground 1 lets them through (random ADE +17 % against the paper's rule). Its own grid (GAN
# seeds 0-2) is centred on its two best single options there: occlusion at 0.1 m and the
# learned prior as a floor under every score (max, floor 0.2); with that floor, occlusion changes
# no score (an occluded waypoint gets the prior's value, as a blocked one does), but the footprint
# of structures needs it. On the GAN it then was (intentnav's settings) the rule added the path
# check at 1 m; on the paper's GAN as reproduce now trains it (the SGAN-20V-20 replica, session
# 29, the same grid) it picks the prior's floor at 0.5: min_20 0.297 against the centre's 0.311,
# random 1.085 against the paper's rule's 1.087 (DEVELOPERS.md).
GAN_CENTRE = Option(occlusion=True, occlusion_margin=0.1, prior="max", prior_floor=0.2)
ALL_GAN = replace(GAN_CENTRE, prior_floor=0.5)
# Per proposal kind: the validation grid's centre and the combination its rule picks ("all").
GRID_CENTRES = {"flow": GRID_CENTRE, "gan": GAN_CENTRE}
COMBINATIONS = {"flow": ALL, "gan": ALL_GAN}
# The learned prior's row on its own (as the first grid's combination had it).
PRIOR = Option(prior="fallback", prior_floor=0.5)


def with_footprint(o: Option) -> Option:
    """``o`` with the footprint of structures (the row that shows what halving the violations costs)."""
    return replace(o, footprint=FOOTPRINT, footprint_structures=True)


def grid_moves(model: str) -> list[tuple[str, Option]]:
    """The validation grid's rows around ``GRID_CENTRES[model]``, one constant moved each."""
    c = GRID_CENTRES[model]
    if model == "gan":
        return [
            *((f"beta {b:g}", replace(c, beta=b)) for b in (0.5, 1.5, 2.0)),
            *((f"occlusion {m:g} m", replace(c, occlusion_margin=m)) for m in (0.25, 0.5)),
            *((f"prior max floor {f:g}", replace(c, prior_floor=f)) for f in (0.1, 0.35, 0.5)),
            ("prior bandwidth 1.5 m", replace(c, prior_bandwidth=1.5)),
            ("prior fallback", replace(c, prior="fallback")),
            *((f"path {s:g} m", replace(c, path_spacing=s)) for s in (PATH_SPACING, 1.0)),
            *((f"memory trust {t:g}", replace(c, memory=True, memory_trust=t)) for t in (0.25, 1.0)),
            ("unseen 0.8", replace(c, unseen=0.8)),
            (f"footprint {FOOTPRINT:g} m of structures", with_footprint(c)),
        ]  # without occlusion or without the prior: the single rows "prior max floor 0.2", "occlusion 0.1 m"
    return [
        *((f"beta {b:g}", replace(c, beta=b)) for b in (0.25, 1.0, 2.0)),
        *((f"memory trust {t:g}", replace(c, memory_trust=t)) for t in (0.1, 0.5, 1.0)),
        *((f"path {s:g} m", replace(c, path_spacing=s)) for s in (PATH_SPACING, 0.5, 2.0)),
        *((f"occlusion {m:g} m", replace(c, occlusion_margin=m)) for m in (0.1, 0.5, 1.0)),
        *((f"footprint {r:g} m", replace(c, footprint=r)) for r in (0.15, FOOTPRINT)),
        *(
            (f"footprint {r:g} m of structures", replace(c, footprint=r, footprint_structures=True))
            for r in (0.25, FOOTPRINT, 0.45)
        ),
        *((f"unseen {u:g}", replace(c, unseen=u)) for u in (0.5, 0.8)),
        # what unseen ground scores, from the learned prior instead (its fallback's floor)
        *((f"prior {m} floor 0.5", replace(c, prior=m, prior_floor=0.5)) for m in ("fallback", "max")),
        ("but path", replace(c, path_spacing=0.0)),
        ("but memory", replace(c, memory=False)),
        ("but occlusion", replace(c, occlusion=False)),
    ]


# What counts as a true waypoint *hidden* behind an occluder (``hidden_truth``): more than this
# far beyond the occluder's foot, so a waypoint where a walker stands now is not counted. The
# definition of the measurement, not a constant of any option.
HIDDEN_MARGIN = 1.0  # metres


# Soft acceptance's trade-off curve: beside 0 (no scene) and 1 (the paper's rule).
BETAS = (0.25, 0.5, 1.5, 2.0, 3.0)


def options(split: str = "test", model: str = "flow") -> dict[str, Option]:
    """Option name -> Option; "paper" is the paper's rule, "all" every option on (the
    combination the validation bag picks for the ``model``'s proposals, ``COMBINATIONS``). The
    validation bag also gets the grid the combination is picked from ("centre":
    ``GRID_CENTRES[model]``; "all" is among its rows)."""
    if model not in COMBINATIONS:
        raise ConfigError(f"no scene-option combination for {model!r} proposals; use one of {', '.join(COMBINATIONS)}")
    c = ALL  # the single options' constants are the flow's combination's
    out = {
        "paper": Option(),
        "no scene (beta 0)": Option(beta=0.0),
        **{f"beta {b:g}": Option(beta=b) for b in BETAS},
        f"path {PATH_SPACING:g} m": Option(path_spacing=PATH_SPACING),
        f"footprint {FOOTPRINT:g} m": Option(footprint=FOOTPRINT),
        "memory": Option(memory=True),
        f"occlusion {c.occlusion_margin:g} m": Option(occlusion=True, occlusion_margin=c.occlusion_margin),
        PRIOR.describe(): PRIOR,
        f"unseen {c.unseen:g}": Option(unseen=c.unseen),
        "all": COMBINATIONS[model],
        f"all + footprint {FOOTPRINT:g} m of structures": with_footprint(COMBINATIONS[model]),
    }
    if split == "val":
        for m in (0.1, 0.25, 0.5, 1.0):
            out.setdefault(f"occlusion {m:g} m", Option(occlusion=True, occlusion_margin=m))
        out.pop(PRIOR.describe())  # in the grid below, in its order
        for mode in TraversabilityConfig.COMBINE:
            for floor in (0.2, 0.5, 0.8):
                for bw in (0.5, 1.5):
                    if mode != "product" and (floor == 0.8 or bw != 0.5):
                        continue  # max and fallback: the floor only matters where nothing else is known
                    name = f"prior {mode} floor {floor:g}" + (f" bandwidth {bw:g} m" if bw != 0.5 else "")
                    out.setdefault(name, Option(prior=mode, prior_floor=floor, prior_bandwidth=bw))
        for r in (0.15, 0.25, 0.45):
            out[f"footprint {r:g} m"] = Option(footprint=r)
        # every option on, one constant moved at a time from the grid's centre
        c = GRID_CENTRES[model]
        if c not in out.values():  # the centre is "all" until a move beats it
            out["centre"] = c
        rows = list(out.values())
        for name, o in grid_moves(model):
            if o not in rows:
                out[f"centre{'' if name.startswith('but ') else ','} {name}"] = o
    return out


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


def table_markdown(rows: dict[str, dict[str, Any]], k: int, base: str = "no scene (beta 0)") -> list[str]:
    """The ablation table, one line per option (``rows``: option -> summary); changes of
    min_k against the ``base`` row."""
    b = rows[base]
    lines = [
        f"| option | random ADE / FDE | mean ADE / FDE | min_{k} ADE / FDE | min_{k} change ADE / FDE | acceptance "
        f"| violations waypoints / segments | out-of-view min_{k} ADE | truth scored 0 | recovered all / hidden |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, o in rows.items():
        ca = 100 * (o["min_k_per_agent_ade"] / b["min_k_per_agent_ade"] - 1)
        cf = 100 * (o["min_k_per_agent_fde"] / b["min_k_per_agent_fde"] - 1)
        viol = (
            f"{o['violations_waypoints']:.2%} / {o['violations_segments']:.2%}" if "violations_waypoints" in o else "-"
        )
        lines.append(
            f"| {name} | {o['random_ade']:.3f} / {o['random_fde']:.3f} | {o['mean_ade']:.3f} / {o['mean_fde']:.3f} "
            f"| {o['min_k_per_agent_ade']:.3f} / {o['min_k_per_agent_fde']:.3f} | {ca:+.1f} % / {cf:+.1f} % "
            f"| {o['acceptance_rate']:.3f} | {viol} | {o['out_of_view_min_k_ade']:.3f} | {o['truth_zero']:.2%} "
            f"| {o['truth_recovered']:.1%} / {o['truth_hidden_recovered']:.1%} |"
        )
    return lines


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


def reproduce_world(out: Path) -> World:
    """The simulated city an ``intentnav reproduce`` output folder ``out`` recorded its bags in."""
    from intentnav.sim.world import WorldConfig, build_world

    record = json.loads((Path(out) / "simulate" / "stage.json").read_text())["inputs"]["record"]
    return build_world(WorldConfig(**record["world"]))


def run_reproduce_part(
    job: tuple[str, str, str, str, int, int, list[str], bool, tuple[str, ...]],
) -> tuple[dict[str, dict[str, Any]], dict[str, np.ndarray]]:
    """In a worker process (one thread, progress per option): the options ``names`` of
    ``options(split, model)`` (the paper's rule first) for the ``model`` of ``seed`` on the ``split``
    bag of the ``intentnav reproduce`` output ``out``, scored against its world, with the
    segmentations ``seg``/builtin and ``seg``/oracle (with free-space rows). ``job`` is (out,
    seg, split, model, seed, k, names, first, keep); the paper's row is returned by the part
    marked ``first`` only. Returns the rows and the samples of the options named in keep."""
    import torch

    from intentnav.data.bags.cache import BagDataset
    from intentnav.evaluation.experiments import reproduce_checkpoint
    from intentnav.model.training import load_model
    from intentnav.process import report_progress

    out_s, seg_s, split, model, seed, k, names, first, keep = job
    torch.set_num_threads(1)
    out, seg = Path(out_s), Path(seg_s)
    ds = BagDataset(out / "dataset" / "cache")
    windows = ds.load(split)
    scene = ds.scene_inputs(split, windows, seg / "builtin")
    oracle = ds.scene_inputs(split, windows, seg / "oracle")
    rows, kept = run_options(
        load_model(reproduce_checkpoint(out, model, seed)),
        windows,
        scene,
        ds.load("train"),
        seed,
        {name: o for name, o in options(split, model).items() if name in names},
        reproduce_world(out).blocked,
        hidden_truth(windows, oracle, HIDDEN_MARGIN),
        k,
        keep=keep,
        progress=lambda _: report_progress(),
    )
    if not first:
        rows.pop("paper")
    return rows, kept


def split_options(names: list[str], parts: int) -> list[list[str]]:
    """``names`` (the paper's rule first) in up to ``parts`` interleaved parts, each starting
    with the paper's rule (recovery is measured against it). Every option draws from the same
    seed, so how the options are split does not change a row."""
    rest = names[1:]
    return [[names[0], *rest[i::parts]] for i in range(max(1, min(parts, len(rest))))]
