"""``reproduce``: the paper end to end, and ``checkpoint upgrade``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from intentnav.cli.common import common, use_threads
from intentnav.cli.fields import SEED, ranged


def cmd_reproduce(args: argparse.Namespace) -> int:
    from intentnav.report import publish
    from intentnav.reproduce import Pipeline, ReproduceConfig

    use_threads(args)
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


def cmd_checkpoint_upgrade(args: argparse.Namespace) -> int:
    from intentnav.io.checkpoint import upgrade_checkpoint

    for path in args.path:
        info = upgrade_checkpoint(path)
        check = "its content digest verified" if info["digest"] == "verified" else "it carried no digest to verify"
        print(f"{path}: converted ({info['kind']}; read as plain data only, {check})")
    return 0


def register(sub: Any) -> None:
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
    common(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("checkpoint", help="checkpoint files")
    csub = p.add_subparsers(dest="checkpoint_command", required=True)
    p = csub.add_parser(
        "upgrade", help="convert checkpoints or segmenter weights of an older intentnav, in place (no code is run)"
    )
    p.add_argument("path", type=Path, nargs="+", help="the files to convert")
    p.set_defaults(func=cmd_checkpoint_upgrade)
