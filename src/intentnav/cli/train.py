"""``train``, ``evaluate``, ``predict`` and ``quickstart``: a motion model on a dataset."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from intentnav.cli.common import (
    adapter_of,
    common,
    data_options,
    device_option,
    force_output,
    model_config,
    model_options,
    use_threads,
)
from intentnav.cli.fields import SEED, ranged
from intentnav.errors import Interrupted
from intentnav.process import training_bar

if TYPE_CHECKING:
    from intentnav.data.windows import WindowSet
    from intentnav.model.motion import MotionModel


def train_model(args: argparse.Namespace, out: Path, mode: str, steps: int | None = None) -> int:
    from intentnav.model.training import train_run

    device = device_option(args.device)
    cfg = model_config(args)  # options checked before any data is read
    adapter = adapter_of(args)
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


def model_and_windows(args: argparse.Namespace, checkpoint: Path, split: str) -> tuple[WindowSet, MotionModel]:
    """The checkpoint's generator and the split's windows, with matching lengths."""
    from intentnav.errors import ConfigError
    from intentnav.model.training import load_model

    model = load_model(checkpoint)
    adapter = adapter_of(args, model.obs_len, model.pred_len)
    windows = adapter.load(split)
    if (windows.obs_len, windows.pred_len) != (model.obs_len, model.pred_len):
        raise ConfigError(
            f"{checkpoint} predicts {model.obs_len} -> {model.pred_len} steps but "
            f"{windows.name} has {windows.obs_len} -> {windows.pred_len}"
        )
    return windows, model


def evaluate_checkpoint(
    args: argparse.Namespace, checkpoint: Path, split: str, k: int, seed: int, json_out: Path | None
) -> int:
    from intentnav.evaluation.experiments import (
        evaluate_baselines,
        evaluate_model,
        evaluate_with_scene,
        format_scene_table,
        format_table,
        scene_estimator,
    )
    from intentnav.io import write_json

    windows, model = model_and_windows(args, checkpoint, split)
    adapter = adapter_of(args, model.obs_len, model.pred_len)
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


def cmd_train(args: argparse.Namespace) -> int:
    use_threads(args)
    return train_model(args, args.out, "resume" if args.resume else "new")


def cmd_evaluate(args: argparse.Namespace) -> int:
    use_threads(args)
    return evaluate_checkpoint(args, args.checkpoint, args.split, args.k, args.seed, args.json)


def cmd_predict(args: argparse.Namespace) -> int:
    from intentnav.evaluation.experiments import export_predictions, fuse, scene_estimator
    from intentnav.model.motion import sample_futures

    use_threads(args)
    windows, model = model_and_windows(args, args.checkpoint, args.split)
    samples = sample_futures(
        model, windows.past, args.k, seed=args.seed, group=windows.group, kinematics=windows.kinematics
    )
    fused = None
    if args.with_scene:
        scene = adapter_of(args, model.obs_len, model.pred_len).scene_inputs(args.split, windows, args.segmentation)
        est = scene_estimator(model, scene, args.k, args.seed, args.foot_radius, args.max_proposals)
        fused = fuse(est, windows, scene, args.seed)
    export_predictions(args.out, windows, samples, fused)
    print(f"wrote {args.out}: {len(windows)} windows x {args.k} samples")
    return 0


QUICKSTART_STEPS = 1500


def cmd_quickstart(args: argparse.Namespace) -> int:
    """Train briefly on one ETH/UCY scene and print its evaluation table."""
    use_threads(args)
    rc = train_model(args, args.out, "overwrite", steps=QUICKSTART_STEPS)
    if rc:
        return rc
    return evaluate_checkpoint(args, args.out / "best.pt", "test", 20, 0, args.out / "evaluation.json")


def register(sub: Any) -> None:
    p = sub.add_parser("train", help="train a motion model (the GAN or the flow)")
    data_options(p)
    model_options(p)
    common(p)
    p.add_argument("--out", type=Path, required=True, help="run folder for checkpoints")
    p.add_argument("--resume", action="store_true", help="continue the run in --out (Ctrl-C and SIGTERM save it)")
    p.set_defaults(func=cmd_train)

    for name, func, text in (
        ("evaluate", cmd_evaluate, "ADE/FDE table of a checkpoint"),
        ("predict", cmd_predict, "export past, truth and samples to .npz"),
    ):
        p = sub.add_parser(name, help=text)
        data_options(p)
        common(p)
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
        force_output(p)
        p.set_defaults(func=func, with_scene=False)

    p = sub.add_parser("quickstart", help=f"train {QUICKSTART_STEPS} steps on one ETH/UCY scene, then evaluate")
    data_options(p)
    model_options(p, steps=QUICKSTART_STEPS)
    common(p)
    p.add_argument("--out", type=Path, default=Path("runs/quickstart"), help="run folder (replaced)")
    p.set_defaults(func=cmd_quickstart, with_scene=False)
