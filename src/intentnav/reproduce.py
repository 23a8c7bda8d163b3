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

import hashlib
import json
import platform
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from intentnav import __version__
from intentnav.errors import ConfigError, IntentNavError
from intentnav.io import claim_folder, remove_owned, write_json

if TYPE_CHECKING:
    from intentnav.data.bags.cache import BagDataset, BuildConfig
    from intentnav.model.training import ModelConfig
    from intentnav.sim.recorder import RecordConfig

MODELS = ("gan", "flow")  # the paper's proposal and intentnav's
# Single-thread seconds per training step of reproduce's configs on the bags (measured:
# DEVELOPERS.md): only their ratio matters, it orders the pool longest first and weighs the ETA.
STEP_SECONDS = {"gan": 0.024, "flow": 0.018}
MIOU_IMAGES = 300  # test images the segmenter's mIoU is measured on
# The flow's steps and peak lr on the bags, chosen on the validation bag (DEVELOPERS.md): a third
# of FlowConfig's 30 000 steps at 5x its lr, as good on every score, for a third of the cost.
FLOW_STEPS, FLOW_LR = 10_000, 5e-3


@dataclass(frozen=True)
class ReproduceConfig:
    out: Path = Path("runs/reproduce")
    bags: int = 6
    minutes: float = 10.0
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    gan_steps: int | None = None  # None: Social-GAN's 200 epochs of the training windows
    flow_steps: int = FLOW_STEPS  # the flow's training steps
    k: int = 20
    calibration_windows: int = 300  # test windows with 1000 samples each for the KDE NLL
    train_segmenter: bool = False
    segmenter_steps: int = 4500
    jobs: int = 2
    examples: int = 3
    quick: bool = False

    @classmethod
    def quick_run(cls, out: Path, **kw: Any) -> ReproduceConfig:
        """A small version for tests and CI: short bags, few steps."""
        kw.setdefault("seeds", (0, 1, 2))
        return cls(
            out=out,
            minutes=0.5,
            gan_steps=150,
            flow_steps=150,
            segmenter_steps=60,
            examples=2,
            calibration_windows=20,
            quick=True,
            **kw,
        )


def _fingerprint(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


@dataclass
class Stage:
    name: str
    inputs: dict[str, Any]
    outputs: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    cached: bool = False
    resumed: bool = False  # it continued an interrupted attempt: wall_s misses that attempt's time


class Pipeline:
    def __init__(self, cfg: ReproduceConfig, force: bool = False, log: Callable[[str], None] = print) -> None:
        self.cfg, self.force, self.log = cfg, force, log
        self.out = Path(cfg.out)
        self.stages: list[Stage] = []
        self.total = 8

    # -- bookkeeping ---------------------------------------------------------------------
    def _preflight(self) -> None:
        claim_folder(self.out, "reproduce output")
        need = 0.2e9 if self.cfg.quick else 1.5e9
        free = shutil.disk_usage(self.out).free
        if free < need:
            raise ConfigError(f"{self.out}: {free / 1e9:.1f} GB free, the run needs about {need / 1e9:.1f} GB")

    def _run(
        self,
        name: str,
        inputs: dict[str, Any],
        fn: Callable[[Path], dict[str, Any]],
        valid: Callable[[Path], bool] = lambda p: True,
    ) -> Stage:
        folder = self.out / name
        marker = folder / "stage.json"
        fp = _fingerprint(inputs)
        n = len(self.stages) + 1
        stage = Stage(name, inputs)
        if not self.force and marker.exists():
            try:
                done = json.loads(marker.read_text())
                if done["fingerprint"] == fp and valid(folder):
                    stage.outputs, stage.wall_s, stage.cached = done["outputs"], done["wall_s"], True
                    stage.resumed = bool(done.get("resumed", False))
                    self.log(f"[{n}/{self.total}] {name}: unchanged, reused ({folder})")
                    self.stages.append(stage)
                    return stage
            except (OSError, ValueError, KeyError, IntentNavError):
                pass  # a corrupt or stale marker: redo the stage
            self.log(f"[{n}/{self.total}] {name}: inputs changed or cache invalid, redoing")
        self.log(f"[{n}/{self.total}] {name}: running")
        if self.force or marker.exists():
            # Forced, or finished with other inputs: start clean (a stage folder of the owned
            # output folder). Without a marker the stage was interrupted, and what it left
            # (e.g. the GAN's last.pt) lets it resume.
            remove_owned(folder, "reproduce stage")
        stage.resumed = folder.is_dir() and any(folder.iterdir())
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        stage.outputs = fn(folder)
        stage.wall_s = time.perf_counter() - t0
        write_json(
            {
                "fingerprint": fp,
                "inputs": inputs,
                "outputs": stage.outputs,
                "wall_s": stage.wall_s,
                "resumed": stage.resumed,
            },
            marker,
        )
        self.log(f"[{n}/{self.total}] {name}: done in {_fmt_s(stage.wall_s)}")
        self.stages.append(stage)
        return stage

    # -- stages --------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        from intentnav.data.bags.cache import BagDataset, BuildConfig
        from intentnav.evaluation.experiments import reproduce_checkpoint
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
            valid=lambda p: all(
                Path(b).exists() for b in json.loads((p / "stage.json").read_text())["outputs"]["bags"]
            ),
        )
        build = BuildConfig()
        data = self._run(
            "dataset",
            {"sim": _fingerprint(sim.inputs), "build": asdict(build)},
            self._dataset(sim, build),
            valid=lambda p: _cache_ok(p / "cache"),
        )
        ds = BagDataset(self.out / "dataset" / "cache")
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
                "data": _fingerprint(data.inputs),
                "configs": {kind: {s: c.to_dict() for s, c in cfgs[kind].items()} for kind in MODELS},
            },
            self._train(cfgs),
            valid=lambda p: all(reproduce_checkpoint(self.out, kind, s).exists() for kind in MODELS for s in cfg.seeds),
        )
        seg = self._segmenter_stage(data)
        segd = self._run(
            "segment",
            {
                "data": _fingerprint(data.inputs),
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
                "train": _fingerprint(trained.inputs),
                "segment": _fingerprint(segd.inputs),
                "k": cfg.k,
                "calibration_windows": cfg.calibration_windows,
                "calibration": ("no_scene", "scene"),  # what it calibrates: older outputs lack the scene part
            },
            self._evaluate(ds, cfg.seeds),
            valid=lambda p: (p / "results.json").exists(),
        )
        abl = self._run(
            "ablation",
            {
                "train": _fingerprint(trained.inputs),
                "segment": _fingerprint(segd.inputs),
                "k": cfg.k,
                "options": {name: asdict(o) for name, o in ablation_options().items()},
                "cases": 2,  # cases.npz records each case's kind
            },
            self._ablation(ds, cfg.seeds[0]),
            valid=lambda p: (p / "ablation.json").exists() and (p / "cases.npz").exists(),
        )
        rep = self._run(
            "report",
            {
                "evaluate": _fingerprint(ev.inputs),
                "ablation": _fingerprint(abl.inputs),
                "version": __version__,
                "examples": cfg.examples,
            },
            self._report(ds, seg),
        )
        return {"report": rep.outputs["report"], "results": ev.outputs["results"]}

    def _simulate(self, record: RecordConfig) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            from intentnav.sim.simulate import simulate

            summary = simulate(folder / "bags", self.cfg.bags, record, seed=0, jobs=self.cfg.jobs, force=True)
            return {"bags": summary["bags"], "images": summary["images"], "bytes": summary["bytes"]}

        return fn

    def _dataset(self, sim: Stage, build: BuildConfig) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            from intentnav.data.bags.cache import build_dataset
            from intentnav.process import progress_bar

            bags = [Path(b) for b in sim.outputs["bags"]]
            with progress_bar(len(bags), "read bags", "bag") as bar:
                meta = build_dataset(bags, folder / "cache", build, progress=bar.update)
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
            jobs = [
                (str(self.out / "dataset" / "cache"), str(folder / kind / f"seed{s}"), kind, c.to_dict())
                for kind, s, c in runs
            ]
            total = sum(c.steps * STEP_SECONDS[kind] for kind, _, c in runs)
            counts = {kind: len(cfgs[kind]) for kind in MODELS}
            desc = f"train {counts['gan']} GANs and {counts['flow']} flow models (estimated CPU s)"
            results = map_with_progress(_train_model, jobs, self.cfg.jobs, total, desc, "cpu-s")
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
                {"shipped": _file_hash(w), "path": str(w)},
                lambda folder: {"weights": str(w), "hash": _file_hash(w), "trained": False},
            )

        def fn(folder: Path) -> dict[str, Any]:
            import torch

            from intentnav.data.bags.cache import BagDataset
            from intentnav.process import training_bar
            from intentnav.scene.training import SegTrainConfig, load_split, train_segmenter

            ds = BagDataset(self.out / "dataset" / "cache")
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
                "hash": _file_hash(w),
                "trained": True,
                "val_miou": best["miou"],
            }

        return self._run(
            "segmenter",
            {"data": _fingerprint(data.inputs), "steps": self.cfg.segmenter_steps},
            fn,
        )

    def _segment(self, ds: BagDataset) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            from intentnav.evaluation.experiments import reproduce_segmenter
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
                *((*common, "network", str(folder / "builtin"), (p, parts)) for p in range(parts)),
                (*common, "oracle", str(folder / "oracle"), (0, 1)),
                (*common, "miou", "", (0, 1)),
            ]
            done = map_with_progress(
                _segment_part, jobs, self.cfg.jobs, 2 * n + MIOU_IMAGES, "segment test images (network, oracle)", "img"
            )
            segment_split(ds, "test", NetworkSegmenter(reproduce_segmenter(self.out)), folder / "builtin")
            segment_split(ds, "test", OracleSegmenter(), folder / "oracle", oracle=True)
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
            write_json(results, folder / "results.json")
            return {"results": str(folder / "results.json")}

        return fn

    def _ablation(self, ds: BagDataset, seed: int) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            import numpy as np

            from intentnav.evaluation import ablation
            from intentnav.io import atomic_path
            from intentnav.process import map_with_progress

            names = list(ablation_options())
            parts = ablation.split_options(names, self.cfg.jobs)
            seg = self.out / "segment"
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
            with atomic_path(folder / "cases.npz") as tmp:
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
            write_json(summary, folder / "ablation.json")
            return {"ablation": str(folder / "ablation.json")}

        return fn

    def _report(self, ds: BagDataset, seg: Stage) -> Callable[[Path], dict[str, Any]]:
        def fn(folder: Path) -> dict[str, Any]:
            from intentnav.report import write_report

            results = json.loads((self.out / "evaluate" / "results.json").read_text())
            stages = [
                {"name": s.name, "wall_s": s.wall_s, "cached": s.cached, "resumed": s.resumed} for s in self.stages
            ]
            info = {
                "config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(self.cfg).items()},
                "stages": stages,
                "versions": _versions(),
                "dataset": json.loads((self.out / "dataset" / "stage.json").read_text())["outputs"],
                "segment": json.loads((self.out / "segment" / "stage.json").read_text())["outputs"],
                "segmenter": seg.outputs,
            }
            path = write_report(folder, ds, self.out, results, info, self.cfg.examples)
            return {"report": str(path)}

        return fn


def ablation_options() -> dict[str, Any]:
    """The scene options the report's ablation compares (evaluation.ablation.options)."""
    from intentnav.evaluation.ablation import options

    return options("test")


def _cache_ok(cache: Path) -> bool:
    from intentnav.data.bags.cache import BagDataset

    try:
        ds = BagDataset(cache)
        for split in ("train", "val", "test"):
            ds.arrays(split)
        return True
    except IntentNavError:
        return False


def _train_model(job: tuple[str, str, str, dict[str, Any]]) -> dict[str, Any]:
    """One training run (``kind`` gan or flow) in its own process; resumes from last.pt when
    the config matches."""
    import torch

    from intentnav.data.bags.cache import BagDataset
    from intentnav.model.training import CONFIGS, train_run
    from intentnav.process import report_progress

    torch.set_num_threads(1)
    cache, out, kind, cfg_d = job
    ds = BagDataset(cache)
    weight = STEP_SECONDS[kind]  # the progress bar counts estimated CPU seconds

    def progress(first_step: int) -> Callable[[int, dict[str, float]], None]:
        report_progress(first_step * weight, resumed=True)
        return lambda step, values: report_progress(weight)

    run = train_run(CONFIGS[kind].from_dict(cfg_d), ds.load("train"), ds.load("val"), out, "auto", progress)
    return {"best_val_ade": run.state.best_val_ade, "cpu_s": run.cpu_s, "steps": run.state.step}


def _segment_part(job: tuple[str, str, str, str, tuple[int, int]]) -> dict[str, Any]:
    """In a worker (one thread), for the test bag, ``task``: ``network``, the reproduce output's
    network segmenter on the chunks ``part`` into ``folder``; ``oracle``, every chunk of the
    ground-truth labels; ``miou``, the network's mIoU on the first ``MIOU_IMAGES`` images.
    Returns the seconds it took (and the metrics)."""
    import torch

    from intentnav.data.bags.cache import BagDataset
    from intentnav.evaluation.experiments import reproduce_segmenter
    from intentnav.process import report_progress
    from intentnav.scene.network import NetworkSegmenter
    from intentnav.scene.segment import segment_chunks
    from intentnav.scene.segmenters import OracleSegmenter
    from intentnav.scene.training import evaluate_segmenter, load_split

    torch.set_num_threads(1)
    cache, out, task, folder, part = job
    ds = BagDataset(cache)
    t0 = time.perf_counter()
    result: dict[str, Any] = {}
    if task == "oracle":
        segment_chunks(ds, "test", OracleSegmenter(), folder, oracle=True, progress=report_progress)
    else:
        net = NetworkSegmenter(reproduce_segmenter(Path(out)))
        if task == "miou":
            images, labels = load_split(ds, "test", limit=MIOU_IMAGES)
            result = evaluate_segmenter(net.model, images, labels)
            report_progress(MIOU_IMAGES)
        else:
            segment_chunks(ds, "test", net, folder, progress=report_progress, part=part)
    return {**result, "seconds": time.perf_counter() - t0}


SCENE_SOURCES = ("builtin", "oracle")
EVAL_PARTS = (*SCENE_SOURCES, "calibration", "scene_calibration")  # of every run of ``evaluate_seeds``
# Single-thread seconds of those parts per model (measured on the bags: DEVELOPERS.md): only
# their ratios matter, they order the pool longest first and weigh the ETA.
EVAL_SECONDS = {
    "flow": {"scene_calibration": 44.0, "calibration": 13.4, "builtin": 4.6, "oracle": 6.0},
    "gan": {"scene_calibration": 5.0, "calibration": 2.0, "builtin": 0.8, "oracle": 0.8},
    "noisy_cv": {"scene_calibration": 0.9, "calibration": 0.4, "builtin": 0.6, "oracle": 0.5},
    "cv": {"scene_calibration": 0.0, "calibration": 0.05, "builtin": 0.4, "oracle": 0.5},
}


def evaluate_seeds(
    ds: BagDataset, out: Path, seeds: tuple[int, ...], k: int, calibration_windows: int = 300, jobs: int = 1
) -> dict[str, Any]:
    """Table 1 and min_k curves, without scene, with the built-in segmenter and with the
    oracle labels: per model and seed, and for the two baselines (noisy constant velocity
    fitted on the validation bag, its noise drawn with each seed; constant velocity once).
    Each also gets the calibration measures of its scene-free proposals and (a sampler) of its
    scene-compliant samples with the built-in segmentation, and both its sample
    sets the shares of waypoints and segments on ground the simulated world calls not
    traversable (``metrics.scene_violations``). The parts of every run go to ``jobs``
    processes, longest first; each draws from its own seed, so the numbers do not depend on
    ``jobs`` or the order."""
    from intentnav.evaluation.ablation import reproduce_world
    from intentnav.metrics import scene_violations
    from intentnav.model.baselines import fit_noisy_cv
    from intentnav.process import map_with_progress

    val = ds.load("val")
    ncv = fit_noisy_cv(val, k)
    runs: list[tuple[str, int, int]] = [(kind, seed, k) for kind in (*MODELS, "noisy_cv") for seed in seeds]
    runs.append(("cv", seeds[0], 1))
    parts = sorted(
        ((name, seed, kk, part) for name, seed, kk in runs for part in EVAL_PARTS),
        key=lambda r: -EVAL_SECONDS[r[0]][r[3]],
    )
    jobs_ = [
        (str(ds.cache), str(out), name, seed, kk, part, calibration_windows, ncv.to_dict())
        for name, seed, kk, part in parts
    ]
    total = sum(EVAL_SECONDS[name][part] for name, _, _, part in parts)
    results = map_with_progress(_evaluate_part, jobs_, jobs, total, "fuse and evaluate (estimated CPU s)", "cpu-s")
    done = {(name, seed, part): r for (name, seed, _, part), r in zip(parts, results, strict=True)}
    models: dict[str, Any] = {}
    for name, seed, _ in runs:
        entry = {source: done[name, seed, source] for source in SCENE_SOURCES}
        entry["calibration"] = done[name, seed, "calibration"]
        if done[name, seed, "scene_calibration"] is not None:
            entry["builtin"]["with_scene"]["calibration"] = done[name, seed, "scene_calibration"]
        models.setdefault(name, {"seeds": {}})["seeds"][str(seed)] = entry
    models["noisy_cv"]["fitted"] = {**ncv.to_dict(), "on": val.name}
    test = ds.load("test")
    truth = scene_violations(test.future[:, None], test.past[:, -1], reproduce_world(out).blocked)
    return {"k": k, "windows": len(test), "models": models, "truth_violations": truth}


_EVAL_INPUTS: dict[tuple[str, str], Any] = {}  # per worker: the test windows and scenes, loaded once


def _evaluate_part(job: tuple[str, str, str, int, int, str, int, dict[str, Any]]) -> dict[str, Any] | None:
    """One part (``EVAL_PARTS``) of one model's (or baseline's) seed in ``evaluate_seeds``, in
    a worker process: its report with one scene source (``builtin``, ``oracle``), the
    calibration of its proposals, or that of its samples with the built-in segmentation
    (None for a deterministic model, which has no spread to calibrate)."""
    import torch

    from intentnav.data.bags.cache import BagDataset
    from intentnav.evaluation.ablation import reproduce_world
    from intentnav.evaluation.experiments import (
        calibration,
        evaluate_with_scene,
        reproduce_checkpoint,
        scene_calibration,
        scene_estimator,
    )
    from intentnav.metrics import scene_violations
    from intentnav.model.baselines import ConstantVelocity, NoisyConstantVelocity
    from intentnav.model.motion import MotionModel
    from intentnav.model.training import load_model
    from intentnav.process import report_progress

    torch.set_num_threads(1)
    cache, out, name, seed, k, part, calibration_windows, ncv = job
    if (cache, out) not in _EVAL_INPUTS:
        ds = BagDataset(Path(cache))
        test = ds.load("test")
        scenes = {src: ds.scene_inputs("test", test, Path(out) / "segment" / src) for src in SCENE_SOURCES}
        _EVAL_INPUTS[cache, out] = (test, scenes, reproduce_world(Path(out)).blocked)
    test, scenes, blocked = _EVAL_INPUTS[cache, out]
    model: MotionModel
    if name in MODELS:
        model = load_model(reproduce_checkpoint(Path(out), name, seed))
    elif name == "noisy_cv":
        model = NoisyConstantVelocity(test.obs_len, test.pred_len, **ncv)
    else:
        model = ConstantVelocity(test.obs_len, test.pred_len)
    result: dict[str, Any] | None = None
    if part == "calibration":
        result = calibration(model, test, seed, max_windows=calibration_windows)
    elif part == "scene_calibration":
        if not model.deterministic:  # the shipped segmentation's, Table 1's headline source
            est = scene_estimator(model, scenes["builtin"], k=k, seed=seed)
            result = scene_calibration(est, test, scenes["builtin"], seed, max_windows=calibration_windows)
    else:
        est = scene_estimator(model, scenes[part], k=k, seed=seed)
        result, plain, fused = evaluate_with_scene(est, test, scenes[part], seed=seed)
        # Where the samples go against the simulated world (the ground truth of traversability)
        for key, samples in (("no_scene", plain), ("with_scene", fused.samples)):
            result[key]["violations"] = scene_violations(samples, test.past[:, -1], blocked)
    report_progress(EVAL_SECONDS[name][part])
    return result


def _versions() -> dict[str, str]:
    import numpy
    import torch

    return {
        "intentnav": __version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "machine": platform.machine(),
    }


def _fmt_s(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min"
