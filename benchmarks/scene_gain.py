"""How much the scene can help on a simulator variant: simulate, build, train one GAN seed,
fuse with the *oracle* labels, print Table 1's improvements as one JSON line.

    python benchmarks/scene_gain.py runs/scene_gain/fast '{"cruise": [1.2, 2.2], "max_speed": 2.5}' \
        ['{"sidewalk_width": 3.0}'] [--jobs 1] [--steps 4000]

Used to choose the simulator's rider and world defaults (see DEVELOPERS.md).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import torch

from intentnav.data.bags.cache import BagDataset, BuildConfig, build_dataset
from intentnav.evaluation.experiments import evaluate_with_scene, scene_estimator
from intentnav.model.config import GanConfig
from intentnav.model.training import load_model, train_run
from intentnav.scene.segment import segment_split
from intentnav.scene.segmenters import OracleSegmenter
from intentnav.sim.recorder import RecordConfig
from intentnav.sim.rider import RiderConfig
from intentnav.sim.simulate import simulate
from intentnav.sim.world import WorldConfig


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("out")
    p.add_argument("rider", help="JSON object of RiderConfig fields")
    p.add_argument("world", nargs="?", default="{}", help="JSON object of WorldConfig fields")
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--seed", type=int, default=0, help="GAN seed")
    a = p.parse_args()
    torch.set_num_threads(1)
    out = Path(a.out)
    tup = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(a.rider).items()}
    rec = RecordConfig(rider=RiderConfig(**tup), world=WorldConfig(**json.loads(a.world)))
    w0 = time.time()
    sim = simulate(out / "bags", 6, rec, seed=0, jobs=a.jobs)
    if not (out / "cache" / "meta.json").exists():
        build_dataset([Path(b) for b in sim["bags"]], out / "cache", BuildConfig())
    ds = BagDataset(out / "cache")
    gan = out / f"gan_seed{a.seed}"
    if not (gan / "best.pt").exists():
        cfg = replace(GanConfig(), steps=a.steps, seed=a.seed)
        train_run(cfg, ds.load("train"), ds.load("val"), gan, mode="overwrite")
    if not (out / "oracle" / "trav_test.npy").exists():
        segment_split(ds, "test", OracleSegmenter(), out / "oracle", oracle=True)
    test = ds.load("test")
    scene = ds.scene_inputs("test", test, out / "oracle")
    est = scene_estimator(load_model(gan / "best.pt"), scene, k=20, seed=a.seed)
    report, _, _ = evaluate_with_scene(est, test, scene, seed=a.seed)
    summary = {
        "rider": a.rider,
        "seed": a.seed,
        "world": a.world,
        "no_scene": {k: v for k, v in report["no_scene"]["metrics"].items()},
        "change_pct": report["change_pct"],
        "fusion": report["fusion"],
        "wall_s": time.time() - w0,
    }
    print(json.dumps(summary))
    (out / f"summary_seed{a.seed}.json").write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
