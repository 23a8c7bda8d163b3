"""``simulate``, ``carla-record``, ``dataset build`` and ``prior``: bags and what is built from them."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from intentnav.cli.common import common, force_output, record_config, record_options, topic_flag
from intentnav.cli.fields import SEED, add_fields, config_from, ranged
from intentnav.process import progress_bar


def cmd_simulate(args: argparse.Namespace) -> int:
    from intentnav.sim.simulate import simulate
    from intentnav.sim.world import WorldConfig

    cfg = record_config(args, world=WorldConfig(seed=args.seed))
    summary = simulate(args.out, args.bags, cfg, seed=args.seed, jobs=args.jobs, force=args.force)
    print(
        f"{len(summary['bags'])} bags in {args.out}: {summary['minutes']:.1f} min, "
        f"{summary['images']} images, {summary['bytes'] / 1e6:.0f} MB, "
        f"{summary['wall_s']:.0f} s"
    )
    return 0


def cmd_carla_record(args: argparse.Namespace) -> int:
    from intentnav.sim.carla_recorder import CarlaConfig, record_carla

    summary = record_carla(args.out, record_config(args), args.seed, config_from(args, CarlaConfig))
    print(f"wrote {summary['bag']}: {summary['images']} images, {summary['seconds']:.0f} s")
    return 0


def cmd_dataset_build(args: argparse.Namespace) -> int:
    from intentnav.data.bags.cache import BuildConfig, build_dataset, check_output
    from intentnav.data.bags.read import find_bags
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


def cmd_prior(args: argparse.Namespace) -> int:
    from intentnav.data.bags.cache import BagDataset
    from intentnav.scene.prior import PriorConfig, TrackPrior

    windows = BagDataset(args.data).load(args.split)
    prior = TrackPrior.from_tracks(windows.tracks("bag"), config_from(args, PriorConfig))
    prior.save(args.out)
    print(
        f"wrote {args.out}: {prior.shape[1]} x {prior.shape[0]} cells of {prior.cfg.resolution:g} m, "
        f"from {len(windows)} positions"
    )
    return 0


def register(sub: Any) -> None:
    from intentnav.data.bags.cache import BuildConfig
    from intentnav.data.rosmsgs import Topics
    from intentnav.scene.prior import PriorConfig
    from intentnav.sim.carla_recorder import CarlaConfig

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
    record_options(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("carla-record", help="record the same bags from a running CARLA server")
    p.add_argument("--out", type=Path, required=True, help=".bag file to write")
    force_output(p)
    p.add_argument("--seed", type=SEED, default=0, help="rider seed (>= 0)")
    add_fields(p.add_argument_group("CARLA"), CarlaConfig)
    record_options(p, skip=("compressed", "rgb_format", "storage"), walkers=False)
    p.set_defaults(func=cmd_carla_record)

    p = sub.add_parser("prior", help="a prior of where the rider went, from a cache split's tracks (for --prior)")
    p.add_argument("--data", type=Path, required=True, help="dataset cache folder")
    p.add_argument("--split", choices=["train", "val", "test"], default="train", help="tracks to learn from")
    p.add_argument("--out", type=Path, required=True, help="the .npz to write")
    force_output(p)
    add_fields(p.add_argument_group("prior"), PriorConfig)
    common(p)
    p.set_defaults(func=cmd_prior)

    p = sub.add_parser("dataset", help="datasets from ROS bags")
    dsub = p.add_subparsers(dest="dataset_command", required=True)
    p = dsub.add_parser("build", help="bags -> windows cache (split by bag)")
    p.add_argument(
        "bags", nargs="+", type=Path, help="bags (files or ROS 2 folders) or folders of bags, in split order"
    )
    p.add_argument("--out", type=Path, default=Path("data/cache"), help="cache folder to write")
    add_fields(p, BuildConfig)
    add_fields(p.add_argument_group("topics and frames"), Topics, rename=topic_flag)
    p.set_defaults(func=cmd_dataset_build)
