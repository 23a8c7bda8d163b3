"""Command-line interface: ``intentnav <command>`` or ``python -m intentnav <command>``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.errors import ConfigError, IntentNavError


# -- shared options ----------------------------------------------------------------------
def _add_data_options(p: argparse.ArgumentParser) -> None:
    from intentnav.data.eth_ucy import DEFAULT_ROOT, SCENES

    p.add_argument(
        "--dataset",
        choices=["eth_ucy", "bags"],
        default="eth_ucy",
        help="eth_ucy: Social-GAN files; bags: a `dataset build` cache",
    )
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        help=f"ETH/UCY root (default {DEFAULT_ROOT}) or the cache folder",
    )
    p.add_argument("--scene", choices=SCENES, default="zara1", help="held-out ETH/UCY scene")
    p.add_argument("--obs-len", type=int, default=None, help="observed steps (default 8)")
    p.add_argument("--pred-len", type=int, default=None, help="predicted steps (ETH/UCY: 12)")


def _adapter(args: argparse.Namespace) -> Any:
    from intentnav.data.eth_ucy import DEFAULT_ROOT, EthUcy
    from intentnav.data.rosbag import BagDataset

    if args.dataset == "bags":
        if args.data is None:
            raise ConfigError("--dataset bags needs --data <cache folder>")
        ds = BagDataset(args.data)
        for name in ("obs_len", "pred_len"):
            want = getattr(args, name)
            if want is not None and want != getattr(ds, name):
                raise ConfigError(f"the cache has {name} = {getattr(ds, name)}; rebuild it for {want}")
        return ds
    args.data = args.data or DEFAULT_ROOT
    return EthUcy(args.data, args.scene, args.obs_len or 8, args.pred_len or 12)


def _add_config_options(p: argparse.ArgumentParser) -> None:
    from intentnav.model.config import GanConfig

    group = p.add_argument_group("model and training (defaults: Social-GAN's, changed where measured: DEVELOPERS.md)")
    for f in dataclasses.fields(GanConfig):
        if f.name in ("obs_len", "pred_len"):
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(f.default, bool):
            group.add_argument(flag, action=argparse.BooleanOptionalAction, default=None)
        else:
            group.add_argument(flag, type=type(f.default), default=None, help=f"default {f.default}")


def _config(args: argparse.Namespace, adapter: Any) -> Any:
    from intentnav.model.config import GanConfig

    over = {
        f.name: getattr(args, f.name) for f in dataclasses.fields(GanConfig) if getattr(args, f.name, None) is not None
    }
    over.update(obs_len=adapter.obs_len, pred_len=adapter.pred_len)
    return GanConfig(**over)


def _threads(args: argparse.Namespace) -> None:
    from intentnav.model.training import set_threads

    set_threads(args.threads)


def _training_bar(total: int, desc: str, initial: int = 0) -> tuple[Any, Any]:
    """A step progress bar and the ``progress(step, values)`` callback that shows the
    latest running values (losses, validation metrics) beside it."""
    from tqdm import tqdm

    bar = tqdm(total=total, initial=initial, desc=desc, unit="step")
    shown: dict[str, float] = {}

    def progress(step: int, values: dict[str, float]) -> None:
        shown.update(values)
        bar.update(1)
        if step % 20 == 0 or any(k.startswith("val_") for k in values):
            bar.set_postfix({k: f"{v:.3f}" for k, v in shown.items()}, refresh=False)

    return bar, progress


# -- commands ----------------------------------------------------------------------------
def cmd_train(args: argparse.Namespace) -> int:

    from intentnav.model.training import Trainer

    _threads(args)
    adapter = _adapter(args)
    cfg = _config(args, adapter)
    out = Path(args.out)
    if (out / "last.pt").exists() and not args.resume:
        raise ConfigError(f"{out}/last.pt exists: pass --resume to continue it, or a new --out")
    train, val = adapter.load("train"), adapter.load("val")
    print(f"{adapter.name}: {len(train)} train windows, {len(val)} validation windows")
    trainer = Trainer(cfg, train, val, out, device=args.device)
    if args.resume:
        trainer.resume(out / "last.pt")
    bar, progress = _training_bar(cfg.steps, "train", trainer.state.step)
    try:
        state = trainer.train(progress)
    except KeyboardInterrupt:
        bar.close()
        print(
            f"interrupted at step {trainer.state.step}; state saved to {out}/last.pt, continue with --resume",
            file=sys.stderr,
        )
        return 130
    bar.close()
    print(f"best validation min_{cfg.k} ADE {state.best_val_ade:.3f} m; checkpoints in {out}")
    return 0


def _model_and_windows(args: argparse.Namespace) -> tuple[Any, Any]:
    """The checkpoint's generator and the split's windows, with matching lengths."""
    from intentnav.model.training import load_generator

    model = load_generator(args.checkpoint)
    if args.dataset == "eth_ucy":  # ETH/UCY windows are cut to the model's lengths
        args.obs_len, args.pred_len = model.cfg.obs_len, model.cfg.pred_len
    windows = _adapter(args).load(args.split)
    if (windows.obs_len, windows.pred_len) != (model.cfg.obs_len, model.cfg.pred_len):
        raise ConfigError(
            f"{args.checkpoint} predicts {model.cfg.obs_len} -> {model.cfg.pred_len} steps but "
            f"{windows.name} has {windows.obs_len} -> {windows.pred_len}"
        )
    return windows, model


def _scene_estimator(args: argparse.Namespace, model: Any, windows: Any) -> tuple[Any, Any, Any, Any]:
    """The estimator and the maps, homographies and map indices of the windows' scenes.

    ETH/UCY: the scene's walkable mask as an oracle segmentation and its homography as the
    camera. Bags: the traversability stored by `intentnav segment` and each window's camera.
    """
    from intentnav.data.eth_ucy import load_scene_map
    from intentnav.estimator import IntentEstimator
    from intentnav.evaluation.experiments import bag_scene_inputs
    from intentnav.fusion.rejection import FusionConfig
    from intentnav.scene.traversability import TraversabilityConfig

    fusion = FusionConfig(k=args.k, max_proposals=args.max_proposals, seed=args.seed)
    if args.dataset == "eth_ucy":
        mask, camera = load_scene_map(args.data, args.scene)
        trav = TraversabilityConfig(("walkable",), foot_radius=args.foot_radius, blind_zone=False)
        maps, g, index = mask[None], camera.ground_to_pixel, np.zeros(len(windows), int)
    else:
        trav = TraversabilityConfig(foot_radius=args.foot_radius)
        seg_dir = args.segmentation or args.data / "segment_builtin"
        maps, g, index = bag_scene_inputs(_adapter(args), args.split, windows, seg_dir)
    return IntentEstimator(model, None, trav, fusion), maps, g, index


def cmd_evaluate(args: argparse.Namespace) -> int:
    from intentnav.evaluation.experiments import (
        evaluate_generator,
        evaluate_with_scene,
        format_scene_table,
        format_table,
        write_json,
    )

    _threads(args)
    windows, model = _model_and_windows(args)
    if args.with_scene:
        est, maps, g, index = _scene_estimator(args, model, windows)
        result, _, _ = evaluate_with_scene(est, windows, maps, g, index, args.seed)
        print(format_scene_table(result, f"{windows.name}, without and with scene information"))
    else:
        result, _ = evaluate_generator(model, windows, args.k, args.seed)
        print(format_table(result, f"{windows.name}, no scene information, k = {args.k}"))
    result.update(checkpoint=str(args.checkpoint), split=windows.name, seed=args.seed)
    if args.json:
        write_json(result, args.json)
        print(f"wrote {args.json}")
    return 0


def cmd_predict(args: argparse.Namespace) -> int:
    from intentnav.evaluation.experiments import export_predictions
    from intentnav.model.generator import sample_futures

    _threads(args)
    windows, model = _model_and_windows(args)
    samples = sample_futures(model, windows.past, args.k, seed=args.seed)
    fused = None
    if args.with_scene:
        est, maps, g, index = _scene_estimator(args, model, windows)
        fused = est.estimate_batch(windows.past, maps, g, index, args.seed)
    export_predictions(args.out, windows, samples, fused)
    print(f"wrote {args.out}: {len(windows)} windows x {args.k} samples")
    return 0


def cmd_quickstart(args: argparse.Namespace) -> int:
    """Train briefly on one ETH/UCY scene and print its evaluation table."""
    args.resume = False
    out = Path(args.out)
    for name in ("last.pt", "best.pt"):
        (out / name).unlink(missing_ok=True)
    rc = cmd_train(args)
    if rc:
        return rc
    args.checkpoint, args.split, args.json = out / "best.pt", "test", out / "evaluation.json"
    args.k, args.seed = args.k or 20, 0
    return cmd_evaluate(args)


def cmd_benchmark(args: argparse.Namespace) -> int:
    from intentnav.evaluation import benchmark

    _threads(args)
    if args.suite in ("eth-ucy", "eth-ucy-scene"):
        benchmark.run_eth_ucy(
            data=args.data,
            scenes=args.scenes,
            seeds=args.seeds,
            steps=args.steps,
            results=args.results,
            runs=args.runs,
            jobs=args.jobs,
            force=args.force,
            suite=args.suite.replace("-", "_"),
        )
    elif args.suite == "simulation":
        benchmark.run_simulation(args.results, args.runs, jobs=args.jobs)
    else:
        benchmark.run_inference(args.results, args.data, args.checkpoint)
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from intentnav.sim.recorder import RecordConfig
    from intentnav.sim.renderer import CameraConfig
    from intentnav.sim.simulate import simulate
    from intentnav.sim.world import WorldConfig

    cfg = RecordConfig(
        minutes=args.minutes,
        image_rate=args.image_rate,
        compressed=not args.raw,
        rgb_format=args.rgb_format,
        storage=args.storage,
        world=WorldConfig(seed=args.seed),
        camera=CameraConfig(width=args.width, height=args.height, hfov_deg=args.fov),
    )
    summary = simulate(args.out, args.bags, cfg, seed=args.seed, jobs=args.jobs, force=args.force)
    print(
        f"{len(summary['bags'])} bags in {args.out}: {summary['minutes']:.1f} min, "
        f"{summary['images']} images, {summary['bytes'] / 1e6:.0f} MB, "
        f"{summary['wall_s']:.0f} s"
    )
    return 0


def cmd_carla_record(args: argparse.Namespace) -> int:
    from intentnav.sim.carla_recorder import CarlaConfig, record_carla
    from intentnav.sim.recorder import RecordConfig
    from intentnav.sim.renderer import CameraConfig

    record = RecordConfig(
        minutes=args.minutes,
        image_rate=args.image_rate,
        camera=CameraConfig(width=args.width, height=args.height, hfov_deg=args.fov),
    )
    cfg = CarlaConfig(host=args.host, port=args.port, town=args.town, blueprint=args.blueprint)
    summary = record_carla(args.out, record, args.seed, cfg)
    print(f"wrote {summary['bag']}: {summary['images']} images, {summary['seconds']:.0f} s")
    return 0


def cmd_segmenter_train(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from intentnav.data.rosbag import BagDataset
    from intentnav.scene.export import export_onnx
    from intentnav.scene.training import SegTrainConfig, load_split, train_segmenter

    _threads(args)
    ds = BagDataset(args.data)
    fields = ("steps", "batch", "lr", "every", "seed", "val_every", "balance", "traversable_weight")
    cfg = SegTrainConfig(**{f: getattr(args, f) for f in fields if getattr(args, f) is not None})
    n_train = len(range(0, ds.num_images("train"), cfg.every))
    with tqdm(total=n_train + cfg.val_images, desc="decode images", unit="img") as bar:
        train = load_split(ds, "train", cfg.every, progress=bar.update)
        val = load_split(ds, "val", limit=cfg.val_images, progress=bar.update)
    bar, progress = _training_bar(cfg.steps, "train segmenter")
    best = train_segmenter(cfg, train, val, args.out, progress)
    bar.close()
    print(f"best validation mIoU {best['miou']:.3f} at step {best['step']}; weights in {args.out}")
    export_onnx(args.out / "best.pt", args.out / "best.onnx")
    print(f"exported {args.out / 'best.onnx'}")
    return 0


def cmd_segmenter_evaluate(args: argparse.Namespace) -> int:
    from intentnav.data.rosbag import BagDataset
    from intentnav.evaluation.experiments import write_json
    from intentnav.scene.network import load_weights
    from intentnav.scene.training import evaluate_segmenter, load_split

    _threads(args)
    ds = BagDataset(args.data)
    weights = args.weights or _default_weights()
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


def _default_weights() -> Path:
    from intentnav.scene.weights import default_weights

    return default_weights()


def cmd_segment(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from intentnav.data.rosbag import BagDataset
    from intentnav.scene.segment import make_segmenter, segment_split

    _threads(args)
    ds = BagDataset(args.data)
    seg = make_segmenter(args.backend, str(args.weights) if args.weights else None)
    with tqdm(total=ds.num_images(args.split), desc=f"segment {args.split}", unit="img") as bar:
        path = segment_split(
            ds,
            args.split,
            seg,
            args.out,
            tuple(args.traversable),
            oracle=args.backend == "oracle",
            progress=bar.update,
        )
    print(f"wrote {path}")
    if args.figure is not None:
        from intentnav.scene.traversability import traversability_map, traversable_indices
        from intentnav.viz.figures import scene_figure

        i = args.figure
        img = ds.label(args.split, i) if args.backend == "oracle" else ds.image(args.split, i)
        probs = seg(img)
        trav = traversability_map(probs, traversable_indices(tuple(seg.labels), tuple(args.traversable)))
        fig = scene_figure(
            ds.image(args.split, i),
            probs,
            tuple(seg.labels),
            trav,
            args.out / f"fig3_{args.split}_{i}.png",
        )
        print(f"wrote {fig}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    import shutil

    from intentnav.report import update_readme
    from intentnav.reproduce import Pipeline, ReproduceConfig

    _threads(args)
    kw = {"seeds": tuple(args.seeds), "jobs": args.jobs, "train_segmenter": args.train_segmenter}
    if args.quick:
        cfg = ReproduceConfig.quick_run(args.out or Path("runs/reproduce-quick"), **kw)
    else:
        cfg = ReproduceConfig(out=args.out or Path("runs/reproduce"), **kw)
    out = Pipeline(cfg, force=args.force).run()
    report = Path(out["report"])
    print(f"report: {report} (and {report.with_suffix('.html')})")
    if args.publish is not None:
        dest = args.publish
        if dest.exists():
            shutil.rmtree(dest)
        shutil.copytree(report.parent, dest, ignore=shutil.ignore_patterns("stage.json"))
        shutil.copy(out["results"], dest / "results.json")
        import json

        update_readme(Path("README.md"), json.loads(Path(out["results"]).read_text()), f"{dest}/report.md")
        print(f"published to {dest}; README.md results updated")
    return 0


def _topic_dest(field: str) -> str:
    return field if field.endswith("_frame") else f"topic_{field}"


def cmd_dataset_build(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from intentnav.data.rosbag import BuildConfig, build_dataset
    from intentnav.data.rosmsgs import Topics

    bags: list[Path] = []
    for p in args.bags:
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix == ".bag" or (q / "metadata.yaml").exists())
            if not found:
                raise ConfigError(f"{p}: no .bag files or ROS 2 bag folders inside")
            bags += found
        else:
            bags.append(p)
    topics = Topics(**{f.name: getattr(args, _topic_dest(f.name)) or f.default for f in dataclasses.fields(Topics)})
    cfg = BuildConfig(args.obs_len, args.pred_len, args.dt, args.tolerance, tuple(args.split), topics)
    with tqdm(total=len(bags), desc="read bags", unit="bag") as bar:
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


# -- parser ------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from intentnav import __version__
    from intentnav.data.eth_ucy import DEFAULT_ROOT, SCENES

    parser = argparse.ArgumentParser(
        prog="intentnav", description="Multi-modal, scene-compliant user intention estimation."
    )
    parser.add_argument("--version", action="version", version=f"intentnav {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
        p.add_argument("--device", default="cpu", help="torch device (default cpu)")

    p = sub.add_parser("train", help="train the conditional GAN")
    _add_data_options(p)
    _add_config_options(p)
    common(p)
    p.add_argument("--out", type=Path, required=True, help="run folder for checkpoints")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.set_defaults(func=cmd_train)

    for name, func, text in (
        ("evaluate", cmd_evaluate, "ADE/FDE table of a checkpoint"),
        ("predict", cmd_predict, "export past, truth and samples to .npz"),
    ):
        p = sub.add_parser(name, help=text)
        _add_data_options(p)
        common(p)
        p.add_argument("--checkpoint", type=Path, required=True)
        p.add_argument("--split", choices=["train", "val", "test"], default="test")
        p.add_argument("--k", type=int, default=20, help="samples per window")
        p.add_argument("--seed", type=int, default=0, help="sampling seed")
        p.add_argument(
            "--with-scene",
            action="store_true",
            help="also fuse scene information (ETH/UCY: the walkable mask)",
        )
        p.add_argument(
            "--foot-radius",
            type=float,
            default=0.5,
            help="metres around the current position counted traversable",
        )
        p.add_argument("--max-proposals", type=int, default=2000, help="cap per window")
        p.add_argument(
            "--segmentation",
            type=Path,
            default=None,
            help="bags: folder of `intentnav segment` (default <data>/segment_builtin)",
        )
        if name == "evaluate":
            p.add_argument("--json", type=Path, default=None, help="also write the result here")
        else:
            p.add_argument("--out", type=Path, required=True, help=".npz file to write")
        p.set_defaults(func=func)

    p = sub.add_parser("quickstart", help="train briefly on one ETH/UCY scene and evaluate")
    _add_data_options(p)
    _add_config_options(p)
    common(p)
    p.add_argument("--out", type=Path, default=Path("runs/quickstart"))
    p.set_defaults(func=cmd_quickstart, steps_default=1500)

    p = sub.add_parser("simulate", help="drive the embedded city and record ROS bags")
    p.add_argument("--bags", type=int, default=6)
    p.add_argument("--minutes", type=float, default=10.0, help="per bag")
    p.add_argument("--out", type=Path, default=Path("data/bags"))
    p.add_argument("--seed", type=int, default=0, help="world seed; bag i's rider uses seed*100+i")
    p.add_argument("--jobs", type=int, default=None, help="processes (default: cores, max bags)")
    p.add_argument("--image-rate", type=float, default=2.0, help="Hz")
    p.add_argument("--raw", action="store_true", help="raw sensor_msgs/Image, as the bridge")
    p.add_argument("--rgb-format", choices=["jpeg", "png"], default="jpeg")
    p.add_argument("--storage", choices=["ros1", "mcap"], default="ros1")
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--fov", type=float, default=90.0, help="horizontal, degrees")
    p.add_argument("--force", action="store_true", help="re-record bags that exist")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("carla-record", help="record the same bags from a running CARLA server")
    p.add_argument("--out", type=Path, required=True, help=".bag file to write")
    p.add_argument("--host", default="localhost")
    p.add_argument("--port", type=int, default=2000)
    p.add_argument("--town", default=None, help="map to load (default: the current one)")
    p.add_argument("--blueprint", default="vehicle.micro.microlino")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--image-rate", type=float, default=2.0)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--fov", type=float, default=90.0)
    p.set_defaults(func=cmd_carla_record)

    p = sub.add_parser("reproduce", help="the paper end to end: simulate, train, fuse, evaluate, report")
    p.add_argument("--out", type=Path, default=None, help="default runs/reproduce (quick: runs/reproduce-quick)")
    p.add_argument("--quick", action="store_true", help="short bags and few steps (tests, CI)")
    p.add_argument("--force", action="store_true", help="redo every stage")
    p.add_argument("--train-segmenter", action="store_true", help="train the segmenter instead of the shipped one")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--jobs", type=int, default=2, help="processes for simulation and GAN training")
    p.add_argument("--publish", type=Path, default=None, help="copy the report here and update README.md")
    common(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("segmenter", help="the built-in segmentation network")
    ssub = p.add_subparsers(dest="segmenter_command", required=True)
    p = ssub.add_parser("train", help="train it on a dataset cache's labelled images")
    p.add_argument("--data", type=Path, required=True, help="dataset cache folder")
    p.add_argument("--out", type=Path, default=Path("runs/segmenter"))
    # defaults: intentnav.scene.training.SegTrainConfig (not imported here: it pulls in torch)
    p.add_argument("--steps", type=int, help="optimiser steps")
    p.add_argument("--batch", type=int, help="crops per step")
    p.add_argument("--lr", type=float, help="peak learning rate (one-cycle schedule)")
    p.add_argument("--every", type=int, help="use every n-th training image")
    p.add_argument("--val-every", type=int, help="validate and checkpoint every n steps")
    p.add_argument("--balance", type=float, help="class-weight exponent, 0 = plain cross-entropy")
    p.add_argument("--traversable-weight", type=float, help="weight of the P(road) + P(sidewalk) loss term")
    p.add_argument("--seed", type=int, help="random seed")
    common(p)
    p.set_defaults(func=cmd_segmenter_train)
    p = ssub.add_parser("evaluate", help="per-class IoU and mIoU on a split")
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--weights", type=Path, default=None, help="default: the shipped weights")
    p.add_argument("--split", choices=["train", "val", "test"], default="test")
    p.add_argument("--limit", type=int, default=None, help="at most this many images")
    p.add_argument("--json", type=Path, default=None)
    common(p)
    p.set_defaults(func=cmd_segmenter_evaluate)

    p = sub.add_parser("segment", help="store P(traversable) of a cache split's images")
    p.add_argument("--data", type=Path, required=True, help="dataset cache folder")
    p.add_argument("--split", choices=["train", "val", "test"], default="test")
    p.add_argument("--backend", choices=["builtin", "onnx", "segformer", "oracle"], default="builtin")
    p.add_argument("--weights", type=Path, default=None, help="weights / model / checkpoint folder")
    p.add_argument("--traversable", nargs="+", default=["road", "sidewalk"])
    p.add_argument("--out", type=Path, default=None, help="default: <data>/segment_<backend>")
    p.add_argument("--figure", type=int, default=None, help="also draw Fig. 3 for this image")
    common(p)
    p.set_defaults(func=cmd_segment)

    p = sub.add_parser("dataset", help="datasets from ROS bags")
    dsub = p.add_subparsers(dest="dataset_command", required=True)
    p = dsub.add_parser("build", help="bags -> windows cache (split by bag)")
    p.add_argument("bags", nargs="+", type=Path, help="bag files or folders, in split order")
    p.add_argument("--out", type=Path, default=Path("data/cache"))
    p.add_argument("--split", nargs=3, type=int, default=[4, 1, 1], metavar=("TRAIN", "VAL", "TEST"))
    p.add_argument("--dt", type=float, default=0.5, help="seconds per step")
    p.add_argument("--obs-len", type=int, default=8)
    p.add_argument("--pred-len", type=int, default=8)
    p.add_argument("--tolerance", type=float, default=0.15, help="image-to-window seconds")
    from intentnav.data.rosmsgs import Topics

    for f in dataclasses.fields(Topics):
        flag = "--" + _topic_dest(f.name).replace("_", "-")
        p.add_argument(flag, default=None, help=f"default {f.default}")
    p.set_defaults(func=cmd_dataset_build)

    p = sub.add_parser("benchmark", help="measured benchmarks, written under benchmarks/results")
    p.add_argument("suite", choices=["eth-ucy", "eth-ucy-scene", "inference", "simulation"])
    p.add_argument("--data", type=Path, default=DEFAULT_ROOT)
    p.add_argument("--scenes", nargs="+", choices=SCENES, default=list(SCENES))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=None, help="training steps per run")
    p.add_argument("--results", type=Path, default=Path("benchmarks/results"))
    p.add_argument("--runs", type=Path, default=Path("runs/benchmark"))
    p.add_argument("--jobs", type=int, default=1, help="runs in parallel (one thread each)")
    p.add_argument("--force", action="store_true", help="redo runs that have results")
    p.add_argument(
        "--checkpoint",
        type=Path,
        default=Path("runs/benchmark/zara1_s0/best.pt"),
        help="inference: the generator timed inside estimate",
    )
    common(p)
    p.set_defaults(func=cmd_benchmark)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "steps_default", None) and args.steps is None:
        args.steps = args.steps_default
    if getattr(args, "func", None) is cmd_segment and args.out is None:
        args.out = args.data / f"segment_{args.backend}"
    try:
        return int(args.func(args))
    except IntentNavError as exc:
        print(f"intentnav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("intentnav: interrupted", file=sys.stderr)
        return 130
