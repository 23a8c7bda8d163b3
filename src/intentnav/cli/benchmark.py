"""``benchmark <suite>``: one subcommand per suite, each with only its own options."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from intentnav.cli.common import common, use_threads
from intentnav.cli.fields import SEED, config_from, ranged

# Each benchmark's default motion model.
CHECKPOINTS = {
    "inference": Path("runs/benchmark/flow/zara1_s0/best.pt"),
    "soak": Path("runs/reproduce/train/gan/seed0/best.pt"),
    "online": Path("runs/reproduce/train/flow/seed0/best.pt"),
}

ETH_UCY = ("data", "scenes", "seeds", "steps", "results", "runs", "jobs", "models", "force", "rescore", "merge_only")
# The options of each suite (``_OPTIONS``' keys), in the order --help lists them.
SUITE_OPTIONS: dict[str, tuple[str, ...]] = {
    "eth-ucy": ETH_UCY,
    "eth-ucy-scene": ETH_UCY,
    "inference": ("data", "checkpoint", "results"),
    "simulation": ("results", "runs", "jobs"),
    "faults": ("results", "runs"),
    "fuzz": ("cases", "kinds", "results", "runs"),
    "soak": ("cache", "checkpoint", "minutes", "results"),
    "online": ("cache", "checkpoint", "ros_seconds", "results"),
    "scene-options": ("reproduce_out", "models", "seeds", "split", "segmentation", "jobs", "results"),
}
HELP = {
    "eth-ucy": "train and score motion models on ETH/UCY's five leave-one-out folds",
    "eth-ucy-scene": "the scene's walkable masks fused on ETH/UCY",
    "inference": "per-window latency of sampling and fusion",
    "simulation": "the embedded simulator's rendering speed and its bags",
    "faults": "kill and resume trainings at random moments (bit-identical?)",
    "fuzz": "generated bad inputs and hostile files through every public entry point",
    "soak": "estimate at 30 Hz for minutes: latency drift, memory, repeatability",
    "online": "a bag through the ROS 2 node at real time",
    "scene-options": "the scene options beyond the paper's rule on a reproduce run",
}


def _options() -> dict[str, Callable[[argparse.ArgumentParser, str], None]]:
    from intentnav.benchmarks.eth_ucy import CHOICES as BENCHMARK_MODELS
    from intentnav.data.eth_ucy import DEFAULT_ROOT, SCENES

    def checkpoint(p: argparse.ArgumentParser, suite: str) -> None:
        p.add_argument("--checkpoint", type=Path, default=None, help=f"the motion model (default {CHECKPOINTS[suite]})")

    def models(p: argparse.ArgumentParser, suite: str) -> None:
        if suite == "scene-options":
            p.add_argument("--models", nargs="+", default=["flow"], help="one of reproduce's models: flow or gan")
        else:
            p.add_argument(
                "--models",
                nargs="+",
                choices=BENCHMARK_MODELS,
                default=["flow"],
                help="motion models (default flow; sgan: Social-GAN's configuration; sgan-X: it with one of "
                "the GAN's departures, the ablation)",
            )

    def seeds(p: argparse.ArgumentParser, suite: str) -> None:
        what = "reproduce's models" if suite == "scene-options" else "training seeds"
        p.add_argument("--seeds", nargs="+", type=SEED, default=[0, 1, 2], help=f"{what} (>= 0; default 0 1 2)")

    def jobs(p: argparse.ArgumentParser, suite: str) -> None:
        p.add_argument(
            "--jobs", type=ranged(int, 1, 256), default=1, help="runs in parallel, one thread each (1 to 256)"
        )

    def flag(name: str, **kw: Any) -> Callable[[argparse.ArgumentParser, str], None]:
        def add(p: argparse.ArgumentParser, suite: str) -> None:
            p.add_argument(name, **kw)

        return add

    return {
        "data": flag("--data", type=Path, default=DEFAULT_ROOT, help="ETH/UCY root"),
        "scenes": flag("--scenes", nargs="+", choices=SCENES, default=list(SCENES), help="ETH/UCY scenes"),
        "seeds": seeds,
        "steps": flag("--steps", type=ranged(int, 1), default=None, help="training steps per run (>= 1)"),
        "results": flag("--results", type=Path, default=Path("benchmarks/results"), help="where tables are written"),
        "runs": flag("--runs", type=Path, default=Path("runs/benchmark"), help="where runs keep their files"),
        "jobs": jobs,
        "models": models,
        "force": flag("--force", action="store_true", help="redo runs that have results"),
        "rescore": flag(
            "--rescore", action="store_true", help="re-evaluate recorded runs from their checkpoints, no training"
        ),
        "merge_only": flag(
            "--merge-only", action="store_true", help="only rebuild the tables from the run records on disk"
        ),
        "cases": flag("--cases", type=ranged(int, 1), default=10_000, help="cases per input kind (default 10000)"),
        "kinds": flag("--kinds", nargs="+", default=None, help="input kinds (default all)"),
        "minutes": flag("--minutes", type=ranged(int, 1, 1440), default=10, help="minutes at 30 Hz (default 10)"),
        "cache": flag(
            "--cache",
            type=Path,
            default=Path("runs/reproduce/dataset/cache"),
            help="dataset cache (its test bag)",
        ),
        "checkpoint": checkpoint,
        "reproduce_out": flag(
            "--reproduce-out",
            type=Path,
            default=Path("runs/reproduce"),
            help="an `intentnav reproduce` output folder",
        ),
        "split": flag(
            "--split", choices=["val", "test"], default="test", help="the bag (val: where options are chosen)"
        ),
        "segmentation": flag(
            "--segmentation",
            type=Path,
            default=None,
            help="segment outputs with builtin/ and oracle/ (default <reproduce-out>/segment)",
        ),
        "ros_seconds": flag(
            "--ros-seconds",
            type=ranged(float, 1.0, 86_400.0),
            default=120.0,
            help="seconds of the bag published through ROS 2 (default 120)",
        ),
    }


def cmd_benchmark(args: argparse.Namespace) -> int:
    from intentnav.benchmarks import (
        eth_ucy,
        eth_ucy_scene,
        faults,
        fuzz,
        inference,
        online,
        scene_options,
        simulation,
        soak,
    )
    from intentnav.errors import ConfigError

    use_threads(args)
    suite = args.suite
    if suite in ("eth-ucy", "eth-ucy-scene"):
        runner = eth_ucy if suite == "eth-ucy" else eth_ucy_scene
        runner.run(
            config_from(
                args, eth_ucy.Pieces, scenes=tuple(args.scenes), seeds=tuple(args.seeds), models=tuple(args.models)
            )
        )
    elif suite == "simulation":
        simulation.run(args.results, args.runs, jobs=args.jobs)
    elif suite == "faults":
        faults.run(args.results, args.runs)
    elif suite == "fuzz":
        fuzz.run(args.results, args.runs, args.cases, tuple(args.kinds or fuzz.KINDS), cli=args.cli)
    elif suite == "soak":
        soak.run(args.results, args.cache, args.checkpoint or CHECKPOINTS["soak"], args.minutes)
    elif suite == "scene-options":
        if len(args.models) != 1 or args.models[0] not in ("flow", "gan"):
            raise ConfigError("scene-options takes one of reproduce's models: --models flow or --models gan")
        scene_options.run(
            args.results,
            args.reproduce_out,
            tuple(args.seeds),
            args.models[0],
            split=args.split,
            segmentation=args.segmentation,
            jobs=args.jobs,
        )
    elif suite == "online":
        online.run(args.results, args.cache, args.checkpoint or CHECKPOINTS["online"], args.ros_seconds)
    else:
        inference.run(args.results, args.data, args.checkpoint or CHECKPOINTS["inference"])
    return 0


def register(sub: Any, cli: tuple[Callable[[list[str]], int], Callable[[], argparse.ArgumentParser]]) -> None:
    """``cli``: the command line's (main, build_parser), which the fuzz suite drives."""
    from intentnav.benchmarks import SUITES

    p = sub.add_parser("benchmark", help="measured benchmarks, written under benchmarks/results")
    bsub = p.add_subparsers(dest="suite", required=True, metavar="{" + ",".join(SUITES) + "}")
    options = _options()
    for suite in SUITES:
        q = bsub.add_parser(suite, help=HELP[suite])
        for name in SUITE_OPTIONS[suite]:
            options[name](q, suite)
        common(q)
        q.set_defaults(func=cmd_benchmark, cli=cli)
