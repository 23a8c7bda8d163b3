"""Command-line interface: ``intentnav <command>`` or ``python -m intentnav <command>``.

Parsing and dispatch only: every command reads its options and calls the library. Options of
a frozen config dataclass are generated from its fields (type, choices from ``Literal``,
one-line help from the field's comment), so a new field is a new flag with nothing to add here.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import inspect
import io
import math
import sys
import tokenize
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from intentnav.checks import describe
from intentnav.errors import IntentNavError, Interrupted, one_line
from intentnav.process import progress_bar, training_bar

if TYPE_CHECKING:
    from intentnav.data.windows import TrajectoryAdapter, WindowSet
    from intentnav.model.motion import MotionModel


# -- options from dataclass fields -------------------------------------------------------
@functools.cache
def field_comments(cls: type) -> dict[str, str]:
    """Each field's comment in the class source: the one after it on its line, else the
    comment lines right above it."""
    source = inspect.getsource(cls)
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    lines = source.splitlines()
    out: dict[str, str] = {}
    for no, line in enumerate(lines, start=1):
        name = line.strip().split(":", 1)[0]
        if not line.startswith("    ") or line.startswith("     ") or not name.isidentifier() or ":" not in line:
            continue
        if no in comments and not line.strip().startswith("#"):
            out[name] = comments[no]
            continue
        above: list[str] = []
        j = no - 1
        while j in comments and lines[j - 1].strip().startswith("#"):
            above.insert(0, comments[j])
            j -= 1
        if above:
            out[name] = " ".join(above)
    return out


def _flag(name: str, rename: Callable[[str], str] | None) -> str:
    return "--" + (rename(name) if rename else name).replace("_", "-")


def add_fields(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    skip: tuple[str, ...] = (),
    rename: Callable[[str], str] | None = None,
    defaults: dict[str, Any] | None = None,
) -> None:
    """One option per field of the dataclass ``cls`` (nested dataclasses and ``skip`` left
    out). Options default to None, meaning the config's own default (shown in the help);
    ``defaults`` overrides what the help shows for a command with other defaults."""
    hints = typing.get_type_hints(cls)
    helps = field_comments(cls)
    ranges = getattr(cls, "RANGES", {})
    for f in dataclasses.fields(cls):
        if f.name in skip or dataclasses.is_dataclass(hints[f.name]):
            continue
        tp = hints[f.name]
        args = typing.get_args(tp)
        if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
            tp = next(a for a in args if a is not type(None))
            args = typing.get_args(tp)
        default = (defaults or {}).get(f.name, f.default)
        valid = f"; {describe(*ranges[f.name])}" if f.name in ranges else ""
        text = f"{helps.get(f.name, f.name.replace('_', ' '))} (default {default}{valid})"
        kw: dict[str, Any] = {"default": None, "help": text, "dest": f.name}
        origin = typing.get_origin(tp)
        if tp is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif origin is typing.Literal:
            kw.update(choices=list(args), type=type(args[0]))
        elif origin is tuple:
            kw.update(type=args[0], nargs="+" if args[-1] is Ellipsis else len(args))
        else:
            kw["type"] = tp
        parser.add_argument(_flag(f.name, rename), **kw)


def config_from(args: argparse.Namespace, cls: type, base: Any = None, **fixed: Any) -> Any:
    """``cls`` built from the options that were given; the rest keep their defaults, or
    ``base``'s values when given (a preset)."""
    given = {
        f.name: getattr(args, f.name)
        for f in dataclasses.fields(cls)
        if f.name not in fixed and getattr(args, f.name, None) is not None
    }
    given = {k: tuple(v) if isinstance(v, list) else v for k, v in given.items()}
    return base.replace(**given, **fixed) if base is not None else cls(**given, **fixed)


def ranged(kind: type, low: float, high: float = math.inf) -> Callable[[str], Any]:
    """An argparse type: a ``kind`` (int or float) in [low, high], refused before any work."""

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'a whole number' if kind is int else 'a number'}"
            ) from None
        if not low <= value <= high or (kind is float and not math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"{text} is outside {describe(low, high)}")
        return value

    parse.__name__ = kind.__name__
    return parse


SEED = ranged(int, 0, 2**63 - 1)


class _Parser(argparse.ArgumentParser):
    """Errors in one line (the usage stays in --help)."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"intentnav: error: {self.prog}: {message}\n")


# -- shared pieces -----------------------------------------------------------------------
def _threads(args: argparse.Namespace) -> None:
    import torch

    torch.set_num_threads(args.threads)


def _device(name: str) -> str:
    """A torch device this machine has, or a ConfigError."""
    import torch

    from intentnav.errors import ConfigError

    try:
        device = torch.device(name)
    except RuntimeError:
        raise ConfigError(f"--device {name}: not a torch device (cpu, cuda, cuda:1, ...)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {name}: this torch has no CUDA (a CPU build, or no GPU); use --device cpu")
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"--device {name}: only cpu and cuda are supported")
    return name


def _adapter(args: argparse.Namespace, obs_len: int | None = None, pred_len: int | None = None) -> TrajectoryAdapter:
    from intentnav.data.factory import make_adapter

    return make_adapter(args.dataset, args.data, args.scene, obs_len or args.obs_len, pred_len or args.pred_len)


def _train(args: argparse.Namespace, out: Path, mode: str, steps: int | None = None) -> int:
    from intentnav.model.training import train_run

    device = _device(args.device)
    cfg = model_config(args)  # options checked before any data is read
    adapter = _adapter(args)
    cfg = cfg.replace(obs_len=adapter.obs_len, pred_len=adapter.pred_len)
    if steps is not None and args.steps is None:
        cfg = cfg.replace(steps=steps)
    train, val = adapter.load("train"), adapter.load("val")
    if args.model == "gan" and args.gan_preset == "paper" and args.steps is None and steps is None:
        cfg = cfg.replace(steps=cfg.epoch_steps(train.num_groups))
    print(f"{adapter.name}: {len(train)} train windows, {len(val)} validation windows")
    bars: list[Any] = []

    def progress(first_step: int) -> Callable[[int, dict[str, float]], None]:
        bar, callback = training_bar(cfg.steps, "train", first_step)
        bars.append(bar)
        return callback

    try:
        run = train_run(cfg, train, val, out, mode, progress, device)
    except Interrupted as exc:
        for bar in bars:
            bar.close()
        print(f"intentnav: interrupted: {exc}; continue with --resume", file=sys.stderr)
        return 128 + exc.signum
    finally:
        for bar in bars:
            bar.close()
    print(f"best validation min_{cfg.k} ADE {run.state.best_val_ade:.3f} m; checkpoints in {out}")
    return 0


def _model_and_windows(args: argparse.Namespace, checkpoint: Path, split: str) -> tuple[WindowSet, MotionModel]:
    """The checkpoint's generator and the split's windows, with matching lengths."""
    from intentnav.errors import ConfigError
    from intentnav.model.training import load_model

    model = load_model(checkpoint)
    adapter = _adapter(args, model.obs_len, model.pred_len)
    windows = adapter.load(split)
    if (windows.obs_len, windows.pred_len) != (model.obs_len, model.pred_len):
        raise ConfigError(
            f"{checkpoint} predicts {model.obs_len} -> {model.pred_len} steps but "
            f"{windows.name} has {windows.obs_len} -> {windows.pred_len}"
        )
    return windows, model


def _evaluate(args: argparse.Namespace, checkpoint: Path, split: str, k: int, seed: int, json_out: Path | None) -> int:
    from intentnav.evaluation.experiments import (
        evaluate_baselines,
        evaluate_model,
        evaluate_with_scene,
        format_scene_table,
        format_table,
        scene_estimator,
    )
    from intentnav.io import write_json

    windows, model = _model_and_windows(args, checkpoint, split)
    adapter = _adapter(args, model.obs_len, model.pred_len)
    # The baselines' noise is fitted on the validation split (on itself when that is evaluated).
    baselines = evaluate_baselines(windows, adapter.load("val"), k, seed)
    if args.with_scene:
        scene = adapter.scene_inputs(split, windows, args.segmentation)
        est = scene_estimator(model, scene, k, seed, args.foot_radius, args.max_proposals)
        result, _, _ = evaluate_with_scene(est, windows, scene, seed)
        print(format_scene_table(result, f"{windows.name}, without and with scene information"))
        print(format_table(baselines["noisy_cv"], "baselines, no scene information", {"cv (k = 1)": baselines["cv"]}))
    else:
        result, _ = evaluate_model(model, windows, k, seed)
        title = f"{windows.name}, no scene information, k = {k}; model: {model.kind}"
        print(format_table(result, title, {"noisy cv": baselines["noisy_cv"], "cv (k = 1)": baselines["cv"]}))
    ncv = baselines["noisy_cv"]["fitted"]
    print(
        f"noisy cv: heading noise {ncv['angle_std_deg']:g} deg, log-speed noise {ncv['log_speed_std']:g} "
        f"(fitted on {baselines['noisy_cv']['fitted_on']})"
    )
    result.update(checkpoint=str(checkpoint), split=windows.name, seed=seed, model=model.kind, baselines=baselines)
    if json_out:
        write_json(result, json_out)
        print(f"wrote {json_out}")
    return 0


# -- commands ----------------------------------------------------------------------------
def cmd_train(args: argparse.Namespace) -> int:
    _threads(args)
    return _train(args, args.out, "resume" if args.resume else "new")


def cmd_evaluate(args: argparse.Namespace) -> int:
    _threads(args)
    return _evaluate(args, args.checkpoint, args.split, args.k, args.seed, args.json)


def cmd_predict(args: argparse.Namespace) -> int:
    from intentnav.evaluation.experiments import export_predictions, fuse, scene_estimator
    from intentnav.model.motion import sample_futures

    _threads(args)
    windows, model = _model_and_windows(args, args.checkpoint, args.split)
    samples = sample_futures(
        model, windows.past, args.k, seed=args.seed, group=windows.group, kinematics=windows.kinematics
    )
    fused = None
    if args.with_scene:
        scene = _adapter(args, model.obs_len, model.pred_len).scene_inputs(args.split, windows, args.segmentation)
        est = scene_estimator(model, scene, args.k, args.seed, args.foot_radius, args.max_proposals)
        fused = fuse(est, windows, scene, args.seed)
    export_predictions(args.out, windows, samples, fused)
    print(f"wrote {args.out}: {len(windows)} windows x {args.k} samples")
    return 0


QUICKSTART_STEPS = 1500
# Each benchmark's default motion model.
CHECKPOINTS = {
    "inference": Path("runs/benchmark/flow/zara1_s0/best.pt"),
    "soak": Path("runs/reproduce/train/gan/seed0/best.pt"),
    "online": Path("runs/reproduce/train/flow/seed0/best.pt"),
}


def cmd_quickstart(args: argparse.Namespace) -> int:
    """Train briefly on one ETH/UCY scene and print its evaluation table."""
    _threads(args)
    rc = _train(args, args.out, "overwrite", steps=QUICKSTART_STEPS)
    if rc:
        return rc
    return _evaluate(args, args.out / "best.pt", "test", 20, 0, args.out / "evaluation.json")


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

    _threads(args)
    if args.suite in ("eth-ucy", "eth-ucy-scene"):
        suite = eth_ucy if args.suite == "eth-ucy" else eth_ucy_scene
        suite.run(
            config_from(
                args, eth_ucy.Pieces, scenes=tuple(args.scenes), seeds=tuple(args.seeds), models=tuple(args.models)
            )
        )
    elif args.suite == "simulation":
        simulation.run(args.results, args.runs, jobs=args.jobs)
    elif args.suite == "faults":
        faults.run(args.results, args.runs)
    elif args.suite == "fuzz":
        fuzz.run(args.results, args.runs, args.cases, tuple(args.kinds or fuzz.KINDS), cli=(main, build_parser))
    elif args.suite == "soak":
        soak.run(args.results, args.cache, args.checkpoint or CHECKPOINTS["soak"], args.minutes)
    elif args.suite == "scene-options":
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
    elif args.suite == "online":
        online.run(args.results, args.cache, args.checkpoint or CHECKPOINTS["online"], args.ros_seconds)
    else:
        inference.run(args.results, args.data, args.checkpoint or CHECKPOINTS["inference"])
    return 0


def _record_config(args: argparse.Namespace, **fixed: Any) -> Any:
    from intentnav.sim.recorder import RecordConfig
    from intentnav.sim.renderer import CameraConfig
    from intentnav.sim.walkers import WalkerConfig

    if "walkers" in vars(args):
        fixed["walking"] = config_from(args, WalkerConfig)
    return config_from(args, RecordConfig, camera=config_from(args, CameraConfig), **fixed)


def cmd_simulate(args: argparse.Namespace) -> int:
    from intentnav.sim.simulate import simulate
    from intentnav.sim.world import WorldConfig

    cfg = _record_config(args, world=WorldConfig(seed=args.seed))
    summary = simulate(args.out, args.bags, cfg, seed=args.seed, jobs=args.jobs, force=args.force)
    print(
        f"{len(summary['bags'])} bags in {args.out}: {summary['minutes']:.1f} min, "
        f"{summary['images']} images, {summary['bytes'] / 1e6:.0f} MB, "
        f"{summary['wall_s']:.0f} s"
    )
    return 0


def cmd_carla_record(args: argparse.Namespace) -> int:
    from intentnav.sim.carla_recorder import CarlaConfig, record_carla

    summary = record_carla(args.out, _record_config(args), args.seed, config_from(args, CarlaConfig))
    print(f"wrote {summary['bag']}: {summary['images']} images, {summary['seconds']:.0f} s")
    return 0


def cmd_segmenter_train(args: argparse.Namespace) -> int:
    from intentnav.data.rosbag import BagDataset
    from intentnav.io import claim_folder
    from intentnav.scene.export import export_onnx
    from intentnav.scene.training import SegTrainConfig, load_split, train_segmenter

    _threads(args)
    cfg = config_from(args, SegTrainConfig)
    ds = BagDataset(args.data)
    claim_folder(args.out, "segmenter run")  # before the images are decoded
    n_train = len(range(0, ds.num_images("train"), cfg.every))
    with progress_bar(n_train + cfg.val_images, "decode images", "img") as bar:
        train = load_split(ds, "train", cfg.every, progress=bar.update)
        val = load_split(ds, "val", limit=cfg.val_images, progress=bar.update)
    bar, progress = training_bar(cfg.steps, "train segmenter")
    try:
        best = train_segmenter(cfg, train, val, args.out, progress, resume=args.resume)
    finally:
        bar.close()
    print(f"best validation mIoU {best['miou']:.3f} at step {best['step']}; weights in {args.out}")
    export_onnx(args.out / "best.pt", args.out / "best.onnx")
    print(f"exported {args.out / 'best.onnx'}")
    return 0


def cmd_segmenter_evaluate(args: argparse.Namespace) -> int:
    from intentnav.data.rosbag import BagDataset
    from intentnav.io import write_json
    from intentnav.scene.network import load_weights
    from intentnav.scene.training import evaluate_segmenter, load_split
    from intentnav.scene.weights import default_weights

    _threads(args)
    ds = BagDataset(args.data)
    weights = args.weights or default_weights()
    model, training = load_weights(str(weights))
    images, labels = load_split(ds, args.split, limit=args.limit)
    result = evaluate_segmenter(model, images, labels)
    result.update(split=args.split, data=str(args.data), weights=Path(weights).name, training=training)
    for name, v in result["iou"].items():
        print(f"{name:<14}{v:.3f}")
    print(f"{'mIoU':<14}{result['miou']:.3f}  ({result['images']} images of {args.split})")
    if args.json:
        write_json(result, args.json)
    return 0


def cmd_prior(args: argparse.Namespace) -> int:
    from intentnav.data.rosbag import BagDataset
    from intentnav.scene.prior import PriorConfig, TrackPrior

    windows = BagDataset(args.data).load(args.split)
    prior = TrackPrior.from_tracks(windows.tracks("bag"), config_from(args, PriorConfig))
    prior.save(args.out)
    print(
        f"wrote {args.out}: {prior.shape[1]} x {prior.shape[0]} cells of {prior.cfg.resolution:g} m, "
        f"from {len(windows)} positions"
    )
    return 0


def cmd_segment(args: argparse.Namespace) -> int:

    from intentnav.data.rosbag import BagDataset
    from intentnav.errors import ConfigError
    from intentnav.process import progress_bar, show_progress
    from intentnav.scene.segment import make_segmenter, segment_split

    _threads(args)
    ds = BagDataset(args.data)
    if args.figure is not None and args.figure >= ds.num_images(args.split):
        raise ConfigError(f"--figure {args.figure}: the {args.split} split has {ds.num_images(args.split)} images")
    out = args.out or args.data / f"segment_{args.backend}"
    seg = make_segmenter(args.backend, str(args.weights) if args.weights else None)
    oracle = args.backend == "oracle"
    with progress_bar(ds.num_images(args.split), f"segment {args.split}", "img") as bar:

        def progress(n: int, found: bool) -> None:
            show_progress(bar, bar.n + n, bar.initial + (n if found else 0))

        path = segment_split(ds, args.split, seg, out, tuple(args.traversable), oracle=oracle, progress=progress)
    print(f"wrote {path}")
    if args.figure is not None:
        from intentnav.scene.traversability import traversability_map, traversable_indices
        from intentnav.viz.figures import scene_figure

        i = args.figure
        probs = seg(ds.label(args.split, i) if oracle else ds.image(args.split, i))
        trav = traversability_map(probs, traversable_indices(tuple(seg.labels), tuple(args.traversable)))
        fig = scene_figure(ds.image(args.split, i), probs, tuple(seg.labels), trav, out / f"fig3_{args.split}_{i}.png")
        print(f"wrote {fig}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from intentnav.report import publish
    from intentnav.reproduce import Pipeline, ReproduceConfig

    _threads(args)
    kw: dict[str, Any] = {"jobs": args.jobs, "train_segmenter": args.train_segmenter}
    if args.seeds is not None:
        kw["seeds"] = tuple(args.seeds)
    if args.quick:
        cfg = ReproduceConfig.quick_run(args.out or Path("runs/reproduce-quick"), **kw)
    else:
        cfg = ReproduceConfig(out=args.out or Path("runs/reproduce"), **kw)
    out = Pipeline(cfg, force=args.force).run()
    report = Path(out["report"])
    print(f"report: {report} (and {report.with_suffix('.html')})")
    if args.publish is not None:
        publish(report.parent, Path(out["results"]), args.publish)
        print(f"published to {args.publish}; README.md results updated")
    return 0


def _online_stream(args: argparse.Namespace, threaded: bool) -> Any:
    from intentnav.geometry.camera import mount_from
    from intentnav.online.build import build_stream
    from intentnav.online.stream import OnlineConfig

    mount = None if args.mount is None else mount_from(args.mount)
    cfg = config_from(args, OnlineConfig)
    return build_stream(args.checkpoint, args.backend, args.weights, args.k, cfg, mount, threaded, args.max_proposals)


def cmd_replay(args: argparse.Namespace) -> int:
    from intentnav.data.rosmsgs import Topics
    from intentnav.io import write_json
    from intentnav.replay import replay

    _threads(args)
    _online_stream(args, False)  # refuse a bad checkpoint or option before the bag plays
    out = replay(
        args.bag,
        functools.partial(_online_stream, args),
        args.video,
        args.rate,
        args.budget_ms,
        config_from(args, Topics),
    )
    print(
        f"{out['estimates']} estimates in {out['bag_seconds']:.0f} s of bag: latency median "
        f"{out['latency_median_ms']:.1f} ms, p99 {out['latency_p99_ms']:.1f} ms, {out['late_fraction']:.2%} "
        f"later than {args.budget_ms:g} ms; min_{args.k} ADE {out['min_ade_m']:.3f} m, random "
        f"{out['random_ade_m']:.3f} m over {out['scored']} scored"
    )
    if args.video is not None:
        print(f"wrote {args.video} ({out['video_frames']} frames)")
    if args.json is not None:
        write_json(out, args.json)
    return 0


def cmd_ros2(args: argparse.Namespace) -> int:
    from intentnav.online.ros2 import NodeConfig, require_rclpy, spin

    _threads(args)
    require_rclpy()
    ros_args = [] if args.ros_args is None else ["--ros-args", *args.ros_args]
    spin(_online_stream(args, True), config_from(args, NodeConfig), ros_args)
    return 0


def _topic_flag(field: str) -> str:
    return field if field.endswith("_frame") else f"topic_{field}"


def cmd_dataset_build(args: argparse.Namespace) -> int:
    from intentnav.data.rosbag import BuildConfig, build_dataset, check_output, find_bags
    from intentnav.data.rosmsgs import Topics

    bags = find_bags(args.bags)
    cfg = config_from(args, BuildConfig, topics=config_from(args, Topics))
    check_output(bags, args.out, cfg)  # before the progress bar
    with progress_bar(len(bags), "read bags", "bag") as bar:
        meta = build_dataset(bags, args.out, cfg, progress=bar.update)
    for split, info in meta["splits"].items():
        dropped = sum(b["no_image"] for b in info["bags"])
        d = info["difficulty"]
        cv = d["constant_velocity"]
        turns = d["turn_over_30deg_fraction"]
        print(
            f"{split:>5}: {info['windows']} windows from {len(info['bags'])} bags "
            f"({dropped} without an image dropped); {turns:.1%} of moving windows turn "
            f"> 30 deg; constant velocity ADE/FDE {cv['ade']:.2f}/{cv['fde']:.2f} m"
        )
    print(f"wrote {args.out}")
    return 0


def cmd_checkpoint_upgrade(args: argparse.Namespace) -> int:
    from intentnav.io.checkpoint import upgrade_checkpoint

    for path in args.path:
        info = upgrade_checkpoint(path)
        check = "its content digest verified" if info["digest"] == "verified" else "it carried no digest to verify"
        print(f"{path}: converted ({info['kind']}; read as plain data only, {check})")
    return 0


# -- parser ------------------------------------------------------------------------------
def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=ranged(int, 1, 256), default=1, help="torch threads (default 1; 1 to 256)")


def _force_output(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true", help="replace an existing output file that intentnav did not write")


def _data_options(p: argparse.ArgumentParser) -> None:
    from intentnav.data.eth_ucy import DEFAULT_ROOT, SCENES
    from intentnav.data.factory import DATASETS

    p.add_argument("--dataset", choices=DATASETS, default="eth_ucy", help="eth_ucy: Social-GAN files; bags: a cache")
    p.add_argument("--data", type=Path, default=None, help=f"ETH/UCY root (default {DEFAULT_ROOT}) or the cache")
    p.add_argument("--scene", choices=SCENES, default="zara1", help="held-out ETH/UCY scene")
    p.add_argument("--obs-len", type=ranged(int, 2, 100), default=None, help="observed steps (default 8; 2 to 100)")
    p.add_argument("--pred-len", type=ranged(int, 1, 100), default=None, help="predicted steps (ETH/UCY: 12; 1 to 100)")


MODELS = ("gan", "flow")


def _model_options(p: argparse.ArgumentParser, steps: int | None = None) -> None:
    from intentnav.model.config import GanConfig
    from intentnav.model.flow import FlowConfig

    p.add_argument(
        "--model",
        choices=MODELS,
        default="flow",
        help="flow: intentnav's flow-matching model; gan: the paper's conditional GAN (default flow)",
    )
    gan = p.add_argument_group("GAN (--model gan; defaults: intentnav's GAN, DEVELOPERS.md)")
    gan.add_argument(
        "--gan-preset",
        choices=["intentnav", "paper"],
        default="intentnav",
        help="paper: reproduce's GAN, the SGAN-20V-20 replica with the adopted departures, 200 epochs "
        "unless --steps; the options below override either (default intentnav)",
    )
    add_fields(gan, GanConfig, skip=("obs_len", "pred_len"), defaults={"steps": steps} if steps else None)
    shared = tuple(
        f.name for f in dataclasses.fields(FlowConfig) if f.name in {g.name for g in dataclasses.fields(GanConfig)}
    )
    add_fields(p.add_argument_group("flow (--model flow, the default)"), FlowConfig, skip=shared)
    for action in p._actions:  # the options both models have: say the flow's default too
        if action.dest in shared and action.dest not in ("obs_len", "pred_len"):
            default = steps if action.dest == "steps" and steps else getattr(FlowConfig, action.dest)
            action.help = f"{action.help}; flow: default {default}"
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")


def model_config(args: argparse.Namespace, **fixed: Any) -> Any:
    """The GanConfig or FlowConfig of ``--model``; an option of the other model is refused."""
    from intentnav.errors import ConfigError
    from intentnav.model.config import GanConfig
    from intentnav.model.flow import FlowConfig

    cls, other = (FlowConfig, GanConfig) if args.model == "flow" else (GanConfig, FlowConfig)
    mine = {f.name for f in dataclasses.fields(cls)}
    for f in dataclasses.fields(other):
        if f.name not in mine and getattr(args, f.name, None) is not None:
            raise ConfigError(
                f"{_flag(f.name, None)} is an option of --model {'flow' if other is FlowConfig else 'gan'}"
            )
    paper = getattr(args, "gan_preset", "intentnav") == "paper"
    if paper and cls is FlowConfig:
        raise ConfigError("--gan-preset is an option of --model gan")
    return config_from(args, cls, GanConfig.paper() if paper else None, **fixed)


def _online_options(p: argparse.ArgumentParser) -> None:
    from intentnav.online.build import ONLINE_MAX_PROPOSALS
    from intentnav.online.stream import OnlineConfig

    p.add_argument(
        "--checkpoint",
        type=Path,
        default=Path("runs/reproduce/train/flow/seed0/best.pt"),
        help="motion model (default: reproduce's flow, seed 0)",
    )
    p.add_argument(
        "--backend",
        choices=["auto", "builtin", "onnx", "segformer", "oracle"],
        default="auto",
        help="segmenter (default auto: the shipped network through ONNX Runtime if installed, else torch)",
    )
    p.add_argument("--weights", type=Path, default=None, help="segmenter weights / model / checkpoint folder")
    p.add_argument("--k", type=ranged(int, 1, 10_000), default=20, help="intentions per estimate (default 20)")
    p.add_argument(
        "--max-proposals",
        type=ranged(int, 1, 1_000_000),
        default=ONLINE_MAX_PROPOSALS,
        help=f"proposals per estimate at most, then the most likely rejected fill in (default {ONLINE_MAX_PROPOSALS})",
    )
    p.add_argument(
        "--mount",
        nargs="+",
        type=float,
        default=None,
        help="camera on the vehicle: x y z (m) roll pitch yaw (rad) of the camera body, or 16 numbers (4 x 4 "
        "optical-frame pose); default the embedded simulator's (0.3 0 1.2 0 0.1396 0)",
    )
    add_fields(p.add_argument_group("stream"), OnlineConfig)
    _common(p)


def _record_options(p: argparse.ArgumentParser, skip: tuple[str, ...] = (), walkers: bool = True) -> None:
    from intentnav.sim.recorder import RecordConfig
    from intentnav.sim.renderer import CameraConfig
    from intentnav.sim.walkers import WalkerConfig

    add_fields(p.add_argument_group("recording"), RecordConfig, skip=skip)
    add_fields(p.add_argument_group("camera"), CameraConfig)
    if walkers:  # CARLA brings its own
        add_fields(p.add_argument_group("walkers"), WalkerConfig)


def build_parser() -> argparse.ArgumentParser:
    from intentnav import __version__
    from intentnav.benchmarks import SUITES
    from intentnav.benchmarks.eth_ucy import CHOICES as BENCHMARK_MODELS
    from intentnav.data.eth_ucy import DEFAULT_ROOT, SCENES
    from intentnav.data.rosbag import BuildConfig
    from intentnav.data.rosmsgs import Topics
    from intentnav.online.ros2 import NodeConfig
    from intentnav.scene.prior import PriorConfig
    from intentnav.scene.training import SegTrainConfig
    from intentnav.sim.carla_recorder import CarlaConfig

    parser = _Parser(prog="intentnav", description="Multi-modal, scene-compliant user intention estimation.")
    parser.add_argument("--version", action="version", version=f"intentnav {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train a motion model (the GAN or the flow)")
    _data_options(p)
    _model_options(p)
    _common(p)
    p.add_argument("--out", type=Path, required=True, help="run folder for checkpoints")
    p.add_argument("--resume", action="store_true", help="continue the run in --out (Ctrl-C and SIGTERM save it)")
    p.set_defaults(func=cmd_train)

    for name, func, text in (
        ("evaluate", cmd_evaluate, "ADE/FDE table of a checkpoint"),
        ("predict", cmd_predict, "export past, truth and samples to .npz"),
    ):
        p = sub.add_parser(name, help=text)
        _data_options(p)
        _common(p)
        p.add_argument("--checkpoint", type=Path, required=True, help="a best.pt or last.pt of `intentnav train`")
        p.add_argument("--split", choices=["train", "val", "test"], default="test", help="windows to use")
        p.add_argument(
            "--k", type=ranged(int, 1, 10_000), default=20, help="samples per window (default 20; 1 to 10000)"
        )
        p.add_argument("--seed", type=SEED, default=0, help="sampling seed (default 0; >= 0)")
        p.add_argument("--with-scene", action="store_true", help="also fuse scene information (ETH/UCY: walkable mask)")
        p.add_argument(
            "--foot-radius",
            type=ranged(float, 0, 100),
            default=0.5,
            help="metres around the vehicle counted traversable (0 to 100)",
        )
        p.add_argument(
            "--max-proposals",
            type=ranged(int, 1, 10**7),
            default=2000,
            help="proposal cap per window (default 2000; >= k)",
        )
        p.add_argument(
            "--segmentation",
            type=Path,
            default=None,
            help="bags: folder of `intentnav segment` (<data>/segment_builtin)",
        )
        if name == "evaluate":
            p.add_argument("--json", type=Path, default=None, help="also write the result here")
        else:
            p.add_argument("--out", type=Path, required=True, help=".npz file to write")
        _force_output(p)
        p.set_defaults(func=func, with_scene=False)

    p = sub.add_parser("quickstart", help=f"train {QUICKSTART_STEPS} steps on one ETH/UCY scene, then evaluate")
    _data_options(p)
    _model_options(p, steps=QUICKSTART_STEPS)
    _common(p)
    p.add_argument("--out", type=Path, default=Path("runs/quickstart"), help="run folder (replaced)")
    p.set_defaults(func=cmd_quickstart, with_scene=False)

    p = sub.add_parser("simulate", help="drive the embedded city and record ROS bags")
    p.add_argument("--bags", type=ranged(int, 1, 1000), default=6, help="drives to record (default 6; 1 to 1000)")
    p.add_argument("--out", type=Path, default=Path("data/bags"), help="folder for the bags")
    p.add_argument("--seed", type=SEED, default=0, help="world seed; bag i's rider uses seed*100+i (>= 0)")
    p.add_argument(
        "--jobs",
        type=ranged(int, 1, 256),
        default=None,
        help="processes (default: cores, at most one per bag; 1 to 256)",
    )
    p.add_argument("--force", action="store_true", help="re-record bags that exist")
    _record_options(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("carla-record", help="record the same bags from a running CARLA server")
    p.add_argument("--out", type=Path, required=True, help=".bag file to write")
    _force_output(p)
    p.add_argument("--seed", type=SEED, default=0, help="rider seed (>= 0)")
    add_fields(p.add_argument_group("CARLA"), CarlaConfig)
    _record_options(p, skip=("compressed", "rgb_format", "storage"), walkers=False)
    p.set_defaults(func=cmd_carla_record)

    p = sub.add_parser("reproduce", help="the paper end to end: simulate, train, fuse, evaluate, report")
    p.add_argument("--out", type=Path, default=None, help="default runs/reproduce (quick: runs/reproduce-quick)")
    p.add_argument("--quick", action="store_true", help="short bags and few steps (tests, CI)")
    p.add_argument("--force", action="store_true", help="redo every stage")
    p.add_argument("--train-segmenter", action="store_true", help="train the segmenter instead of the shipped one")
    p.add_argument(
        "--seeds", nargs="+", type=SEED, default=None, help="seeds of each model (default 0 1 2 3 4; quick: 0 1 2)"
    )
    p.add_argument(
        "--jobs", type=ranged(int, 1, 256), default=2, help="processes for simulation and GAN training (1 to 256)"
    )
    p.add_argument("--publish", type=Path, default=None, help="copy the report here and update README.md")
    _common(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("segmenter", help="the built-in segmentation network")
    ssub = p.add_subparsers(dest="segmenter_command", required=True)
    p = ssub.add_parser("train", help="train it on a dataset cache's labelled images")
    p.add_argument("--data", type=Path, required=True, help="dataset cache folder")
    p.add_argument("--out", type=Path, default=Path("runs/segmenter"), help="folder for the weights")
    p.add_argument("--resume", action="store_true", help="continue the run in --out (Ctrl-C and SIGTERM save it)")
    add_fields(p.add_argument_group("training"), SegTrainConfig)
    _common(p)
    p.set_defaults(func=cmd_segmenter_train)
    p = ssub.add_parser("evaluate", help="per-class IoU and mIoU on a split")
    p.add_argument("--data", type=Path, required=True, help="dataset cache folder")
    p.add_argument("--weights", type=Path, default=None, help="default: the shipped weights")
    p.add_argument("--split", choices=["train", "val", "test"], default="test", help="images to use")
    p.add_argument("--limit", type=ranged(int, 1), default=None, help="at most this many images (>= 1)")
    p.add_argument("--json", type=Path, default=None, help="also write the result here")
    _force_output(p)
    _common(p)
    p.set_defaults(func=cmd_segmenter_evaluate)

    p = sub.add_parser("checkpoint", help="checkpoint files")
    csub = p.add_subparsers(dest="checkpoint_command", required=True)
    p = csub.add_parser(
        "upgrade", help="convert checkpoints or segmenter weights of an older intentnav, in place (no code is run)"
    )
    p.add_argument("path", type=Path, nargs="+", help="the files to convert")
    p.set_defaults(func=cmd_checkpoint_upgrade)

    p = sub.add_parser("segment", help="store P(traversable) of a cache split's images")
    p.add_argument("--data", type=Path, required=True, help="dataset cache folder")
    p.add_argument("--split", choices=["train", "val", "test"], default="test", help="images to segment")
    p.add_argument("--backend", choices=["builtin", "onnx", "segformer", "oracle"], default="builtin", help="segmenter")
    p.add_argument("--weights", type=Path, default=None, help="weights / model / checkpoint folder")
    p.add_argument("--traversable", nargs="+", default=["road", "sidewalk"], help="traversable classes")
    p.add_argument("--out", type=Path, default=None, help="default: <data>/segment_<backend>")
    p.add_argument("--figure", type=ranged(int, 0), default=None, help="also draw Fig. 3 for this image index (>= 0)")
    _common(p)
    p.set_defaults(func=cmd_segment)

    p = sub.add_parser("prior", help="a prior of where the rider went, from a cache split's tracks (for --prior)")
    p.add_argument("--data", type=Path, required=True, help="dataset cache folder")
    p.add_argument("--split", choices=["train", "val", "test"], default="train", help="tracks to learn from")
    p.add_argument("--out", type=Path, required=True, help="the .npz to write")
    _force_output(p)
    add_fields(p.add_argument_group("prior"), PriorConfig)
    _common(p)
    p.set_defaults(func=cmd_prior)

    p = sub.add_parser("dataset", help="datasets from ROS bags")
    dsub = p.add_subparsers(dest="dataset_command", required=True)
    p = dsub.add_parser("build", help="bags -> windows cache (split by bag)")
    p.add_argument(
        "bags", nargs="+", type=Path, help="bags (files or ROS 2 folders) or folders of bags, in split order"
    )
    p.add_argument("--out", type=Path, default=Path("data/cache"), help="cache folder to write")
    add_fields(p, BuildConfig)
    add_fields(p.add_argument_group("topics and frames"), Topics, rename=_topic_flag)
    p.set_defaults(func=cmd_dataset_build)

    p = sub.add_parser("replay", help="a bag through the streaming estimator at real time, optionally as a video")
    p.add_argument("bag", type=Path, help="a ROS 1 bag or ROS 2 bag folder")
    p.add_argument("--video", type=Path, default=None, help="also write the overlay video here (.mp4)")
    _force_output(p)
    p.add_argument(
        "--rate",
        type=ranged(float, 0.0, 1000.0),
        default=1.0,
        help="times real time (default 1; 0: as fast as possible)",
    )
    p.add_argument(
        "--budget-ms", type=ranged(float, 1.0), default=60.0, help="an estimate later than this is late (default 60)"
    )
    p.add_argument("--json", type=Path, default=None, help="also write the summary here")
    _online_options(p)
    add_fields(p.add_argument_group("topics"), Topics, rename=_topic_flag)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("ros2", help="the streaming estimator as a ROS 2 node (extra [ros2])")
    _online_options(p)
    add_fields(p.add_argument_group("node"), NodeConfig)
    p.add_argument(
        "--ros-args", nargs=argparse.REMAINDER, default=None, help="the rest goes to rclpy (e.g. --ros-args -p rate:=5)"
    )
    p.set_defaults(func=cmd_ros2)

    p = sub.add_parser("benchmark", help="measured benchmarks, written under benchmarks/results")
    p.add_argument("suite", choices=SUITES)
    p.add_argument("--data", type=Path, default=DEFAULT_ROOT, help="ETH/UCY root")
    p.add_argument("--scenes", nargs="+", choices=SCENES, default=list(SCENES), help="ETH/UCY scenes")
    p.add_argument(
        "--seeds",
        nargs="+",
        type=SEED,
        default=[0, 1, 2],
        help="training seeds (>= 0; scene-options: reproduce's models)",
    )
    p.add_argument("--steps", type=ranged(int, 1), default=None, help="training steps per run (>= 1)")
    p.add_argument("--results", type=Path, default=Path("benchmarks/results"), help="where tables are written")
    p.add_argument("--runs", type=Path, default=Path("runs/benchmark"), help="where runs keep their checkpoints")
    p.add_argument("--jobs", type=ranged(int, 1, 256), default=1, help="runs in parallel, one thread each (1 to 256)")
    p.add_argument(
        "--models",
        nargs="+",
        choices=BENCHMARK_MODELS,
        default=["flow"],
        help="ETH/UCY: motion models (default flow; sgan: Social-GAN's configuration; sgan-X: it with one of "
        "the GAN's departures, the ablation); scene-options: one of flow, gan",
    )
    p.add_argument("--force", action="store_true", help="redo runs that have results")
    p.add_argument(
        "--rescore", action="store_true", help="ETH/UCY: re-evaluate recorded runs from their checkpoints, no training"
    )
    p.add_argument(
        "--merge-only", action="store_true", help="ETH/UCY: only rebuild the tables from the run records on disk"
    )
    p.add_argument("--cases", type=ranged(int, 1), default=10_000, help="fuzz: cases per input kind (default 10000)")
    p.add_argument("--kinds", nargs="+", default=None, help="fuzz: input kinds (default all)")
    p.add_argument("--minutes", type=ranged(int, 1, 1440), default=10, help="soak: minutes at 30 Hz (default 10)")
    p.add_argument(
        "--cache",
        type=Path,
        default=Path("runs/reproduce/dataset/cache"),
        help="soak, online: dataset cache (its test bag)",
    )
    p.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="inference, soak, online: the motion model ("
        + "; ".join(f"{k} default {v}" for k, v in CHECKPOINTS.items())
        + ")",
    )
    p.add_argument(
        "--reproduce-out",
        type=Path,
        default=Path("runs/reproduce"),
        help="scene-options: an `intentnav reproduce` output folder",
    )
    p.add_argument(
        "--split",
        choices=["val", "test"],
        default="test",
        help="scene-options: the bag (val: where options are chosen)",
    )
    p.add_argument(
        "--segmentation",
        type=Path,
        default=None,
        help="scene-options: segment outputs with builtin/ and oracle/ (default <reproduce-out>/segment)",
    )
    p.add_argument(
        "--ros-seconds",
        type=ranged(float, 1.0, 86_400.0),
        default=120.0,
        help="online: seconds of the bag published through ROS 2 (default 120)",
    )
    _common(p)
    p.set_defaults(func=cmd_benchmark)
    return parser


# Commands whose --out is one file (the others' --out is a folder, checked by its owner).
FILE_OUT = ("predict", "prior", "carla-record")


def _check_file_outputs(args: argparse.Namespace) -> None:
    """Refuse an output file that could not be written, or that exists and was not written by
    intentnav (unless --force), before the work that would fill it."""
    from intentnav.io import require_output_file

    files = [getattr(args, name, None) for name in ("json", "video")]
    if args.command in FILE_OUT:
        files.append(args.out)
    for path in files:
        if path is not None:
            require_output_file(path, force=bool(getattr(args, "force", False)))


def main(argv: list[str] | None = None) -> int:
    from intentnav.io import release_locks, start_command

    start_command()
    try:
        args = build_parser().parse_args(argv)
        _check_file_outputs(args)
        return int(args.func(args))
    except IntentNavError as exc:
        print(f"intentnav: error: {one_line(str(exc), 2000)}", file=sys.stderr)
        return 2
    except OSError as exc:  # the file system refused a path the user gave (too long, no access, ...)
        where = f"{one_line(str(exc.filename), 200)}: " if exc.filename else ""
        print(f"intentnav: error: {where}{exc.strerror or one_line(str(exc))}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        print(f"intentnav: interrupted: {exc}", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("intentnav: interrupted", file=sys.stderr)
        return 130
    finally:
        release_locks()
