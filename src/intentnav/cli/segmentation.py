"""``segmenter train``, ``segmenter evaluate`` and ``segment``: the segmentation network and its maps."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from intentnav.cli.common import common, force_output, use_threads
from intentnav.cli.fields import add_fields, config_from, ranged
from intentnav.layout import default_segmentation
from intentnav.process import progress_bar, training_bar


def cmd_segmenter_train(args: argparse.Namespace) -> int:
    from intentnav.data.bags.cache import BagDataset
    from intentnav.io import claim_folder
    from intentnav.scene.export import export_onnx
    from intentnav.scene.training import SegTrainConfig, load_split, train_segmenter

    use_threads(args)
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
    from intentnav.data.bags.cache import BagDataset
    from intentnav.io import write_json
    from intentnav.scene.network import load_weights
    from intentnav.scene.training import evaluate_segmenter, load_split
    from intentnav.scene.weights import default_weights

    use_threads(args)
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


def cmd_segment(args: argparse.Namespace) -> int:

    from intentnav.data.bags.cache import BagDataset
    from intentnav.errors import ConfigError
    from intentnav.process import progress_bar, show_progress
    from intentnav.scene.segment import make_segmenter, segment_split

    use_threads(args)
    ds = BagDataset(args.data)
    if args.figure is not None and args.figure >= ds.num_images(args.split):
        raise ConfigError(f"--figure {args.figure}: the {args.split} split has {ds.num_images(args.split)} images")
    out = args.out or default_segmentation(args.data, args.backend)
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


def register(sub: Any) -> None:
    from intentnav.scene.training import SegTrainConfig

    p = sub.add_parser("segmenter", help="the built-in segmentation network")
    ssub = p.add_subparsers(dest="segmenter_command", required=True)
    p = ssub.add_parser("train", help="train it on a dataset cache's labelled images")
    p.add_argument("--data", type=Path, required=True, help="dataset cache folder")
    p.add_argument("--out", type=Path, default=Path("runs/segmenter"), help="folder for the weights")
    p.add_argument("--resume", action="store_true", help="continue the run in --out (Ctrl-C and SIGTERM save it)")
    add_fields(p.add_argument_group("training"), SegTrainConfig)
    common(p)
    p.set_defaults(func=cmd_segmenter_train)
    p = ssub.add_parser("evaluate", help="per-class IoU and mIoU on a split")
    p.add_argument("--data", type=Path, required=True, help="dataset cache folder")
    p.add_argument("--weights", type=Path, default=None, help="default: the shipped weights")
    p.add_argument("--split", choices=["train", "val", "test"], default="test", help="images to use")
    p.add_argument("--limit", type=ranged(int, 1), default=None, help="at most this many images (>= 1)")
    p.add_argument("--json", type=Path, default=None, help="also write the result here")
    force_output(p)
    common(p)
    p.set_defaults(func=cmd_segmenter_evaluate)

    p = sub.add_parser("segment", help="store P(traversable) of a cache split's images")
    p.add_argument("--data", type=Path, required=True, help="dataset cache folder")
    p.add_argument("--split", choices=["train", "val", "test"], default="test", help="images to segment")
    p.add_argument("--backend", choices=["builtin", "onnx", "segformer", "oracle"], default="builtin", help="segmenter")
    p.add_argument("--weights", type=Path, default=None, help="weights / model / checkpoint folder")
    p.add_argument("--traversable", nargs="+", default=["road", "sidewalk"], help="traversable classes")
    p.add_argument("--out", type=Path, default=None, help="default: <data>/segment_<backend>")
    p.add_argument("--figure", type=ranged(int, 0), default=None, help="also draw Fig. 3 for this image index (>= 0)")
    common(p)
    p.set_defaults(func=cmd_segment)
