"""The scene options the ablation compares: one ``Option`` per row, the tuned presets and the
grids they were chosen from."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from intentnav.errors import ConfigError
from intentnav.scene.traversability import TraversabilityConfig

if TYPE_CHECKING:
    pass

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
