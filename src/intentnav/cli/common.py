"""Options and helpers several commands share: threads and device, the dataset, the motion
model's config, the online stream, the simulator's recording."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

from intentnav.cli.fields import _flag, add_fields, config_from, ranged

if TYPE_CHECKING:
    from intentnav.data.windows import TrajectoryAdapter


def use_threads(args: argparse.Namespace) -> None:
    import torch

    torch.set_num_threads(args.threads)


def device_option(name: str) -> str:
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


def adapter_of(args: argparse.Namespace, obs_len: int | None = None, pred_len: int | None = None) -> TrajectoryAdapter:
    from intentnav.data.factory import make_adapter

    return make_adapter(args.dataset, args.data, args.scene, obs_len or args.obs_len, pred_len or args.pred_len)


def common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=ranged(int, 1, 256), default=1, help="torch threads (default 1; 1 to 256)")


def force_output(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true", help="replace an existing output file that intentnav did not write")


def data_options(p: argparse.ArgumentParser) -> None:
    from intentnav.data.eth_ucy import DEFAULT_ROOT, SCENES
    from intentnav.data.factory import DATASETS

    p.add_argument("--dataset", choices=DATASETS, default="eth_ucy", help="eth_ucy: Social-GAN files; bags: a cache")
    p.add_argument("--data", type=Path, default=None, help=f"ETH/UCY root (default {DEFAULT_ROOT}) or the cache")
    p.add_argument("--scene", choices=SCENES, default="zara1", help="held-out ETH/UCY scene")
    p.add_argument("--obs-len", type=ranged(int, 2, 100), default=None, help="observed steps (default 8; 2 to 100)")
    p.add_argument("--pred-len", type=ranged(int, 1, 100), default=None, help="predicted steps (ETH/UCY: 12; 1 to 100)")


MODELS = ("gan", "flow")


def model_options(p: argparse.ArgumentParser, steps: int | None = None) -> None:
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


def online_options(p: argparse.ArgumentParser) -> None:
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
    common(p)


def online_stream(args: argparse.Namespace, threaded: bool) -> Any:
    from intentnav.geometry.camera import mount_from
    from intentnav.online.build import build_stream
    from intentnav.online.stream import OnlineConfig

    mount = None if args.mount is None else mount_from(args.mount)
    cfg = config_from(args, OnlineConfig)
    return build_stream(args.checkpoint, args.backend, args.weights, args.k, cfg, mount, threaded, args.max_proposals)


def record_options(p: argparse.ArgumentParser, skip: tuple[str, ...] = (), walkers: bool = True) -> None:
    from intentnav.sim.recorder import RecordConfig
    from intentnav.sim.renderer import CameraConfig
    from intentnav.sim.walkers import WalkerConfig

    add_fields(p.add_argument_group("recording"), RecordConfig, skip=skip)
    add_fields(p.add_argument_group("camera"), CameraConfig)
    if walkers:  # CARLA brings its own
        add_fields(p.add_argument_group("walkers"), WalkerConfig)


def record_config(args: argparse.Namespace, **fixed: Any) -> Any:
    from intentnav.sim.recorder import RecordConfig
    from intentnav.sim.renderer import CameraConfig
    from intentnav.sim.walkers import WalkerConfig

    if "walkers" in vars(args):
        fixed["walking"] = config_from(args, WalkerConfig)
    return config_from(args, RecordConfig, camera=config_from(args, CameraConfig), **fixed)


def topic_flag(field: str) -> str:
    return field if field.endswith("_frame") else f"topic_{field}"
