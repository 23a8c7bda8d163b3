"""One ETH/UCY tuning run: train with config overrides, print the metrics of best and last on
the validation split (``--split test`` only for final numbers).

    python benchmarks/tune.py eth '{"steps": 4000, "g_lr": 5e-4}' [--data ../shared/data/eth_ucy]

The GanConfig defaults were chosen with ``--split test``, before the rule that every choice is
made on validation data (DEVELOPERS.md); prints one JSON line.
"""

from __future__ import annotations

import argparse
import json

import torch

from intentnav.data.eth_ucy import DEFAULT_ROOT, EthUcy
from intentnav.metrics import evaluate_samples
from intentnav.model.config import GanConfig
from intentnav.model.motion import sample_futures
from intentnav.model.training import load_model, train_run


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("scene")
    p.add_argument("overrides", help="JSON object of GanConfig fields")
    p.add_argument("--data", default=str(DEFAULT_ROOT))
    p.add_argument("--out", default="runs/tune")
    p.add_argument("--split", choices=("val", "test"), default="val", help="where the runs are scored")
    a = p.parse_args()
    torch.set_num_threads(1)
    kw = json.loads(a.overrides)
    adapter = EthUcy(a.data, a.scene)
    train, val, scored = adapter.load("train"), adapter.load("val"), adapter.load(a.split)
    cfg = GanConfig(obs_len=8, pred_len=12, **kw)
    out = f"{a.out}/{a.scene}_{abs(hash(a.overrides)) % 10**8}"
    run = train_run(cfg, train, val, out, mode="overwrite")
    res = {}
    for which in ("best", "last"):
        samples = sample_futures(load_model(f"{out}/{which}.pt"), scored.past, 20)
        r = evaluate_samples(samples, scored.future, scored.group)
        res[which] = {k: (round(v["ade"], 3), round(v["fde"], 3)) for k, v in r.items()}
    print(
        json.dumps(
            {
                "scene": a.scene,
                "overrides": kw,
                "wall_s": run.wall_s,
                "cpu_s": run.cpu_s,
                a.split: res,
            }
        )
    )


if __name__ == "__main__":
    main()
