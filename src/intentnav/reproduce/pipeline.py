"""``intentnav reproduce``: the paper end to end, stage by stage, with a report.

Stages (each cached in ``<out>/<stage>/`` with a ``stage.json`` fingerprint of its inputs and
skipped when unchanged; ``--force`` redoes them; an interrupted run resumes at the stage it
stopped in, GAN training from its last checkpoint):

1. simulate   six bags of the wheelchair driving the embedded city
2. dataset    split 4/1/1 by bag, 0.5 s, M = N = 8
3. train      the paper's conditional GAN and intentnav's flow-matching motion model, one
              run per model and seed, all in one pool (``train/<model>/seed<s>/``)
4. segmenter  the shipped weights (or trained with ``--train-segmenter``)
5. segment    P(traversable) of the test images: built-in network and the oracle labels
6. evaluate   Table 1 and the min_k curves, with and without scene information, per model
              and seed, and the two baselines (constant velocity, noisy constant velocity)
7. ablation   the scene model's options beside the paper's rule (evaluation.ablation), for
              the first flow seed, and the windows the pictures of recovered failures show
8. report     report.md, report.html and the figures (Figs. 1, 3, 4, 5, recovered failures)
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from intentnav import __version__
from intentnav.io import write_json

if TYPE_CHECKING:
    from intentnav.data.bags.cache import BagDataset, BuildConfig
    from intentnav.model.training import ModelConfig
    from intentnav.sim.recorder import RecordConfig
from intentnav.reproduce.config import FLOW_LR, MIOU_IMAGES, MODELS, STEP_SECONDS
from intentnav.reproduce.engine import Engine, Stage, file_hash, fingerprint
from intentnav.reproduce.workers import (
    ablation_options,
    cache_ok,
    evaluate_seeds,
    segment_part,
    train_model,
    versions,
)


class Pipeline(Engine):
    """The eight stages and what each hands the next."""

    def run(self) -> dict[str, Any]:
        from intentnav.data.bags.cache import BagDataset, BuildConfig
        from intentnav.model.config import GanConfig
        from intentnav.model.flow import FlowConfig
        from intentnav.scene.traversability import TraversabilityConfig
        from intentnav.sim.recorder import RecordConfig

        cfg = self.cfg
        self._preflight()
        record = RecordConfig(minutes=cfg.minutes)
        sim = self._run(
            "simulate",
            {"bags": cfg.bags, "record": asdict(record), "seed": 0},
            self._simulate(record),
            valid=lambda p: all(Path(b).exists() for b in self.layout.stage_outputs("simulate")["bags"]),
        )
        build = BuildConfig()
        data = self._run(
            "dataset",
            {"sim": fingerprint(sim.inputs), "build": asdict(build)},
            self._dataset(sim, build),
            valid=lambda p: cache_ok(self.layout.cache),
        )
        ds = BagDataset(self.layout.cache)
        paper = GanConfig.paper(obs_len=build.obs_len, pred_len=build.pred_len, k=cfg.k)
        gan_steps = cfg.gan_steps or paper.epoch_steps(data.outputs["train"]["windows"])
        cfgs: dict[str, dict[int, ModelConfig]] = {
            # The paper's proposal: the SGAN-20V-20 replica with the departures the ETH/UCY
            # ablation adopted (DEVELOPERS.md), on sgan's schedule
            "gan": {s: paper.replace(steps=gan_steps, seed=s) for s in cfg.seeds},
            "flow": {
                # The chair's odometry kinematics (DEVELOPERS.md: chosen on the validation bag)
                s: FlowConfig(
                    obs_len=build.obs_len,
                    pred_len=build.pred_len,
                    k=cfg.k,
                    seed=s,
                    kinematics=True,
                    reverse=False,
                    steps=cfg.flow_steps,
                    lr=FLOW_LR,
                )
                for s in cfg.seeds
            },
        }
        trained = self._run(
            "train",
            {
                "data": fingerprint(data.inputs),
                "configs": {kind: {s: c.to_dict() for s, c in cfgs[kind].items()} for kind in MODELS},
            },
            self._train(cfgs),
            valid=lambda p: all(self.layout.checkpoint(kind, s).exists() for kind in MODELS for s in cfg.seeds),
        )
        seg = self._segmenter_stage(data)
        segd = self._run(
            "segment",
            {
                "data": fingerprint(data.inputs),
                "segmenter": seg.outputs["hash"],
                # the free-space rows' classes (scene.traversability's occlusion awareness)
                "free_space": {
                    "ground": list(TraversabilityConfig.ground),
                    "structures": list(TraversabilityConfig.structures),
                },
            },
            self._segment(ds),
            valid=lambda p: all(
                (p / s / f"{f}_test.npy").exists() for s in ("builtin", "oracle") for f in ("trav", "free")
            ),
        )
        ev = self._run(
            "evaluate",
            {
                "train": fingerprint(trained.inputs),
                "segment": fingerprint(segd.inputs),
                "k": cfg.k,
                "calibration_windows": cfg.calibration_windows,
                "calibration": ("no_scene", "scene"),  # what it calibrates: older outputs lack the scene part
            },
            self._evaluate(ds, cfg.seeds),
            valid=lambda p: self.layout.results.exists(),
        )
        abl = self._run(
            "ablation",
            {
                "train": fingerprint(trained.inputs),
                "segment": fingerprint(segd.inputs),
                "k": cfg.k,
                "options": {name: asdict(o) for name, o in ablation_options().items()},
                "cases": 2,  # cases.npz records each case's kind
            },
            self._ablation(ds, cfg.seeds[0]),
            valid=lambda p: self.layout.ablation.exists() and self.layout.ablation_cases.exists(),
        )
        rep = self._run(
            "report",
            {
                "evaluate": fingerprint(ev.inputs),
                "ablation": fingerprint(abl.inputs),
                "version": __version__,
                "examples": cfg.examples,
            },
            self._report(ds, seg),
        )
        return {"report": rep.outputs["report"], "results": ev.outputs["results"]}

    def _simulate(self, record: RecordConfig) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            from intentnav.sim.simulate import simulate

            summary = simulate(self.layout.bags, self.cfg.bags, record, seed=0, jobs=self.cfg.jobs, force=True)
            return {"bags": summary["bags"], "images": summary["images"], "bytes": summary["bytes"]}

        return fn

    def _dataset(self, sim: Stage, build: BuildConfig) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            from intentnav.data.bags.cache import build_dataset
            from intentnav.process import progress_bar

            bags = [Path(b) for b in sim.outputs["bags"]]
            with progress_bar(len(bags), "read bags", "bag") as bar:
                meta = build_dataset(bags, self.layout.cache, build, progress=bar.update)
            return {s: {"windows": v["windows"], "difficulty": v["difficulty"]} for s, v in meta["splits"].items()}

        return fn

    def _train(self, cfgs: dict[str, dict[int, ModelConfig]]) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            from intentnav.process import map_with_progress

            # One pool for both models, longest runs first: two stages of five runs on two
            # processes each left a core idle for a third of their last round.
            runs = sorted(
                ((kind, s, c) for kind in MODELS for s, c in cfgs[kind].items()),
                key=lambda r: -r[2].steps * STEP_SECONDS[r[0]],
            )
            jobs = [(str(self.layout.cache), str(self.layout.run(kind, s)), kind, c.to_dict()) for kind, s, c in runs]
            total = sum(c.steps * STEP_SECONDS[kind] for kind, _, c in runs)
            counts = {kind: len(cfgs[kind]) for kind in MODELS}
            desc = f"train {counts['gan']} GANs and {counts['flow']} flow models (estimated CPU s)"
            results = map_with_progress(train_model, jobs, self.cfg.jobs, total, desc, "cpu-s")
            out: dict[str, Any] = {kind: {} for kind in MODELS}
            for (kind, s, _), r in zip(runs, results, strict=True):
                out[kind][str(s)] = r
            return out

        return fn

    def _segmenter_stage(self, data: Stage) -> Stage:
        from intentnav.scene.weights import default_weights

        if not self.cfg.train_segmenter:
            w = default_weights()
            # The path too: a reinstalled package moves the file, and a reused stage must not
            # point later stages at where it used to be.
            return self._run(
                "segmenter",
                {"shipped": file_hash(w), "path": str(w)},
                lambda folder: {"weights": str(w), "hash": file_hash(w), "trained": False},
            )

        def fn(folder: Path) -> dict[str, Any]:
            import torch

            from intentnav.data.bags.cache import BagDataset
            from intentnav.process import training_bar
            from intentnav.scene.training import SegTrainConfig, load_split, train_segmenter

            ds = BagDataset(self.layout.cache)
            tcfg = SegTrainConfig(steps=self.cfg.segmenter_steps)
            train = load_split(ds, "train", tcfg.every)
            torch.set_num_threads(self.cfg.jobs)  # as the shipped weights were trained: one process, jobs threads
            try:
                bar, progress = training_bar(tcfg.steps, "train segmenter")
                with bar:
                    val = load_split(ds, "val", limit=tcfg.val_images)
                    resume = (folder / "state.pt").exists()  # an interrupted stage continues
                    best = train_segmenter(tcfg, train, val, folder, progress, resume=resume)
            finally:
                torch.set_num_threads(1)
            w = folder / "best.pt"
            return {
                # relative to the output folder, so a moved folder still finds its own weights
                "weights": str(w.relative_to(self.out)),
                "hash": file_hash(w),
                "trained": True,
                "val_miou": best["miou"],
            }

        return self._run(
            "segmenter",
            {"data": fingerprint(data.inputs), "steps": self.cfg.segmenter_steps},
            fn,
        )

    def _segment(self, ds: BagDataset) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            from intentnav.process import map_with_progress
            from intentnav.scene.network import NetworkSegmenter
            from intentnav.scene.segment import segment_split
            from intentnav.scene.segmenters import OracleSegmenter

            # The network's chunks shared by --jobs processes (one thread each, so the numbers do
            # not depend on --jobs), then the oracle's and the segmenter's test mIoU, one job each;
            # the splits are assembled here.
            n, parts = ds.num_images("test"), self.cfg.jobs
            common = (str(ds.cache), str(self.out))
            jobs = [
                *((*common, "network", str(self.layout.segmentation("builtin")), (p, parts)) for p in range(parts)),
                (*common, "oracle", str(self.layout.segmentation("oracle")), (0, 1)),
                (*common, "miou", "", (0, 1)),
            ]
            done = map_with_progress(
                segment_part, jobs, self.cfg.jobs, 2 * n + MIOU_IMAGES, "segment test images (network, oracle)", "img"
            )
            segment_split(
                ds, "test", NetworkSegmenter(self.layout.segmenter_weights()), self.layout.segmentation("builtin")
            )
            segment_split(ds, "test", OracleSegmenter(), self.layout.segmentation("oracle"), oracle=True)
            metrics = done[-1]
            return {
                "builtin_s_per_image": sum(d["seconds"] for d in done[:parts]) / n,  # one thread's time per image
                "test_miou": metrics["miou"],
                "test_iou": metrics["iou"],
            }

        return fn

    def _evaluate(self, ds: BagDataset, seeds: tuple[int, ...]) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            results = evaluate_seeds(ds, self.out, seeds, self.cfg.k, self.cfg.calibration_windows, self.cfg.jobs)
            write_json(results, self.layout.results)
            return {"results": str(self.layout.results)}

        return fn

    def _ablation(self, ds: BagDataset, seed: int) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            import numpy as np

            from intentnav.evaluation import ablation
            from intentnav.io import atomic_path
            from intentnav.process import map_with_progress

            names = list(ablation_options())
            parts = ablation.split_options(names, self.cfg.jobs)
            seg = self.layout.stage("segment")
            jobs = [
                (
                    str(self.out),
                    str(seg),
                    "test",
                    "flow",
                    seed,
                    self.cfg.k,
                    part,
                    i == 0,
                    ("paper", "all") if i == 0 else ("all",),
                )
                for i, part in enumerate(parts)
            ]
            got = map_with_progress(
                ablation.run_reproduce_part,
                jobs,
                self.cfg.jobs,
                len(names) + len(parts) - 1,  # every part runs the paper's rule
                f"ablation of the scene options (flow seed {seed})",
                "option",
            )
            rows = {name: r for part_rows, _ in got for name, r in part_rows.items()}
            rows = {name: rows[name] for name in names}
            kept = {name: a for _, part_kept in got for name, a in part_kept.items()}
            test = ds.load("test")
            scene = ds.scene_inputs("test", test, seg / "builtin")
            oracle = ds.scene_inputs("test", test, seg / "oracle")
            hidden = ablation.hidden_truth(test, oracle, ablation.HIDDEN_MARGIN)
            cases, kinds = ablation.recovered_cases(test, scene, rows["paper"], rows["all"], hidden)
            with atomic_path(self.layout.ablation_cases) as tmp:
                np.savez(tmp, index=cases, kind=kinds, paper=kept["paper"][cases], all=kept["all"][cases])
            summary = {
                "seed": seed,
                "model": "flow",
                "windows": len(test),
                "out_of_view_windows": int(ablation.out_of_view(test, scene).sum()),
                "hidden_truth_waypoints": float(hidden.mean()),
                "hidden_truth_windows": float(hidden.any(1).mean()),
                "options": {name: ablation.summary([row]) for name, row in rows.items()},
            }
            write_json(summary, self.layout.ablation)
            return {"ablation": str(self.layout.ablation)}

        return fn

    def _report(self, ds: BagDataset, seg: Stage) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            from intentnav.report import write_report

            results = json.loads(self.layout.results.read_text())
            stages = [
                {"name": s.name, "wall_s": s.wall_s, "cached": s.cached, "resumed": s.resumed} for s in self.stages
            ]
            info = {
                "config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(self.cfg).items()},
                "stages": stages,
                "versions": versions(),
                "dataset": self.layout.stage_outputs("dataset"),
                "segment": self.layout.stage_outputs("segment"),
                "segmenter": seg.outputs,
            }
            path = write_report(folder, ds, self.out, results, info, self.cfg.examples)
            return {"report": str(path)}

        return fn
