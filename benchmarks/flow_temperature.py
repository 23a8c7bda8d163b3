"""Would a sharper (or wider) flow be better calibrated? A reproduce flow's noise drawn at
temperatures tau (noise x tau), scored on the wheelchair's *validation* bag (DEVELOPERS.md,
"A sharper sampler is not a calibrated one"):

    python benchmarks/flow_temperature.py <reproduce out> 0 1.1,1.0,0.9,0.8,0.7

Per tau, one JSON line: per-agent min_20 ADE / FDE, mean and random-sample ADE (20 samples per
window, seed 0), Trajectron++'s KDE NLL of the truth (1000 samples on 300 windows, seed 1) and
the share of samples heading more than 90 degrees from the last observed heading. The KDE NLL
is a proper score: the tau it prefers is the calibrated one, whatever the selections say.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from intentnav.data.factory import make_adapter
from intentnav.layout import ReproduceLayout
from intentnav.metrics import evaluate_samples, kde_nll, sample_errors, share_backwards
from intentnav.model.motion import MotionModel, sample_futures
from intentnav.model.training import load_model


class Tempered:
    """A motion model whose noise is the wrapped one's times ``tau``; the rest is delegated."""

    def __init__(self, model: MotionModel, tau: float) -> None:
        self.model, self.tau = model, tau

    def __getattr__(self, name: str) -> object:
        return getattr(self.model, name)

    def noise(self, count: int, k: int, generator: torch.Generator) -> torch.Tensor:
        return self.tau * self.model.noise(count, k, generator)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("reproduce_out", type=Path)
    p.add_argument("seed", type=int, help="the flow seed of the reproduce run")
    p.add_argument("temperatures", help="comma-separated, e.g. 1.1,1.0,0.9")
    a = p.parse_args()
    torch.set_num_threads(1)
    val = make_adapter("bags", a.reproduce_out / "dataset" / "cache").load("val")
    model = load_model(ReproduceLayout(a.reproduce_out).checkpoint("flow", a.seed))
    sub = np.sort(np.random.default_rng(0).choice(len(val.past), min(300, len(val.past)), replace=False))
    kin = val.kinematics
    for tau in (float(t) for t in a.temperatures.split(",")):
        m = Tempered(model, tau)
        s = sample_futures(m, val.past, 20, seed=0, group=val.group, kinematics=kin)
        r = evaluate_samples(s, val.future, val.group)
        ade, _ = sample_errors(s, val.future)
        big = sample_futures(m, val.past[sub], 1000, seed=1, kinematics=None if kin is None else kin[sub])
        row = {
            "tau": tau,
            "per_agent_min20": [round(r["min_k_per_agent"]["ade"], 3), round(r["min_k_per_agent"]["fde"], 3)],
            "mean_ade": round(r["mean"]["ade"], 3),
            "random_ade": round(float(ade.mean()), 3),
            "kde_nll": round(kde_nll(big, val.future[sub]), 3),
            "backwards": round(share_backwards(s, val.past), 4),
        }
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
