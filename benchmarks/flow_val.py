"""One flow training on an ETH/UCY leave-one-out scene's training split, scored on its
*validation* split (never the test scene): how the flow's steps were chosen (DEVELOPERS.md).

    python benchmarks/flow_val.py eth 50000 '{"batch_size": 512}' [--data ../shared/data/eth_ucy]
    python benchmarks/flow_val.py bags 30000 '{}' --data <reproduce out>/dataset/cache

``bags`` scores the wheelchair's validation bag of an `intentnav dataset build` cache instead.

With ``--place hotel|zara|univ`` the flow trains on the fold's training files of the other
places only and is scored on that place's validation files: leave-one-place-out inside the
fold's own data, the same kind of shift (speeds, layouts) that separates a test scene from the
training scenes, which the fold's validation split (the same recordings as training) cannot show.

Prints one JSON line: per-agent and joint min_20 ADE / FDE, random-sample and mean ADE on the
validation windows, and the training's CPU seconds (one thread).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from intentnav.data.eth_ucy import DEFAULT_ROOT, EthUcy
from intentnav.data.factory import make_adapter
from intentnav.data.windows import WindowSet
from intentnav.metrics import evaluate_samples, sample_errors
from intentnav.model.flow import FlowConfig
from intentnav.model.motion import sample_futures
from intentnav.model.training import FlowTrainer

PLACES = {"hotel": ("biwi_hotel",), "zara": ("crowds_zara",), "univ": ("students", "uni_examples")}


def at_place(adapter: EthUcy, split: str, windows: WindowSet, place: str) -> np.ndarray:
    """(W,) bool: the windows of ``split`` recorded at ``place``."""
    names = [f.name for f in adapter.files(split)]
    inside = np.array([n.startswith(PLACES[place]) for n in names])
    if not inside.any():
        raise SystemExit(f"{adapter.name}/{split} has no recording at {place}")
    return inside[windows.extras["file"]]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("scene")
    p.add_argument("steps", type=int)
    p.add_argument("overrides", nargs="?", default="{}", help="FlowConfig fields as JSON")
    p.add_argument("--data", default=str(DEFAULT_ROOT))
    p.add_argument("--place", choices=sorted(PLACES), help="hold this place out of training, score on it")
    a = p.parse_args()
    torch.set_num_threads(1)
    adapter = make_adapter("bags", Path(a.data)) if a.scene == "bags" else EthUcy(a.data, a.scene, 8, 12)
    train, val = adapter.load("train"), adapter.load("val")
    if a.place:
        if not isinstance(adapter, EthUcy):
            p.error("--place is for ETH/UCY folds, not bags")
        train = train.subset(~at_place(adapter, "train", train, a.place))
        val = val.subset(at_place(adapter, "val", val, a.place))
    extra = json.loads(a.overrides)
    cfg = FlowConfig(obs_len=adapter.obs_len, pred_len=adapter.pred_len, steps=a.steps, val_every=a.steps, **extra)
    t0 = time.process_time()
    with tempfile.TemporaryDirectory() as out:
        trainer = FlowTrainer(cfg, train, val, out)
        for _ in range(a.steps):
            trainer.step()
    cpu = time.process_time() - t0
    model = trainer.net.eval()
    samples = sample_futures(model, val.past, 20, seed=0, group=val.group, kinematics=val.kinematics)
    r = evaluate_samples(samples, val.future, val.group)
    ade, _ = sample_errors(samples, val.future)

    def pair(proto: str) -> list[float]:
        return [round(r[proto]["ade"], 3), round(r[proto]["fde"], 3)]

    print(
        json.dumps(
            {
                "scene": a.scene,
                "place": a.place,
                "steps": a.steps,
                **extra,
                "per_agent_min20": pair("min_k_per_agent"),
                "joint_min20": pair("min_k_joint_window"),
                "random_ade": round(float(ade.mean()), 3),
                "mean_ade": round(r["mean"]["ade"], 3),
                "train_cpu_s": round(cpu),
            }
        )
    )


if __name__ == "__main__":
    main()
