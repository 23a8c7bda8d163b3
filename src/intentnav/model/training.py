"""Training of every motion model: the trainer of a config's kind (``make_trainer``) and one
run with its modes, checkpoints and resume (``train_run``). The loop is ``trainer.Trainer``;
the GAN's and the flow's steps are ``gan_trainer`` and ``flow_trainer``; checkpoints are read
by ``checkpoint`` (re-exported here: ``load_model``, ``load_checkpoint``)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from intentnav.data.windows import WindowSet
from intentnav.errors import CheckpointError
from intentnav.io import claim_folder, remove_file, require_free
from intentnav.model.checkpoint import CONFIGS, ModelConfig, build_model, kind_of, load_checkpoint, load_model
from intentnav.model.flow import FlowConfig
from intentnav.model.flow_trainer import FlowTrainer
from intentnav.model.gan_trainer import GanTrainer
from intentnav.model.trainer import Trainer, TrainState

__all__ = [
    "CONFIGS",
    "FlowTrainer",
    "GanTrainer",
    "ModelConfig",
    "RunResult",
    "TrainState",
    "Trainer",
    "build_model",
    "kind_of",
    "load_checkpoint",
    "load_model",
    "make_trainer",
    "train_run",
]


def make_trainer(
    cfg: ModelConfig, train: WindowSet, val: WindowSet, out_dir: str | Path, device: str = "cpu"
) -> Trainer:
    """The trainer of the config's model kind."""
    if isinstance(cfg, FlowConfig):
        return FlowTrainer(cfg, train, val, out_dir, device)
    return GanTrainer(cfg, train, val, out_dir, device)


@dataclass
class RunResult:
    """What one training run did: its final state, the checkpoint folder, and the wall and
    CPU seconds this process spent training (resumed runs: this part only)."""

    state: TrainState
    out: Path
    wall_s: float
    cpu_s: float

    @property
    def best_step(self) -> int:
        return int(min(self.state.history, key=lambda h: h["val_ade"])["step"]) if self.state.history else 0


def train_run(
    cfg: ModelConfig,
    train: WindowSet,
    val: WindowSet,
    out: str | Path,
    mode: str = "new",
    progress: Callable[[int], Callable[[int, dict[str, float]], None]] | None = None,
    device: str = "cpu",
) -> RunResult:
    """Train one model of the config's kind (GAN or flow) into ``out`` (config.json, best.pt,
    last.pt).

    ``out`` must be new, empty or a run folder of intentnav's. mode: ``new`` refuses a folder
    that holds a last.pt; ``resume`` continues it (the config
    must match in every field but ``steps``, the flow's in every field); ``auto`` resumes when it can and starts afresh
    otherwise; ``overwrite`` starts afresh, replacing earlier checkpoints.
    ``progress(first_step)``, called once before training (the step it resumes at), returns
    the per-step callback of ``Trainer.train``. ``Interrupted`` (SIGINT, SIGTERM) propagates
    after the finished steps are saved to last.pt.
    """
    out = Path(out)
    last = out / "last.pt"
    if mode not in ("new", "resume", "auto", "overwrite"):
        raise ValueError(f"unknown mode {mode!r}")
    claim_folder(out, "run")
    if mode == "new" and last.exists():
        raise CheckpointError(f"{last} exists: pass --resume to continue it, or a new --out")
    if mode == "overwrite":
        for name in ("last.pt", "best.pt"):
            remove_file(out / name)
    trainer = make_trainer(cfg, train, val, out, device=device)
    params = sum(p.numel() for p in trainer.parameters())
    # best.pt, last.pt and a temporary copy, each weights + two Adam moments in float32.
    require_free(out, 3 * params * 4 * 3 + 1_000_000, "training (three checkpoints)")
    if mode == "resume" or (mode == "auto" and last.exists()):
        try:
            trainer.resume(last)
        except CheckpointError:
            if mode == "resume":
                raise
            trainer = make_trainer(cfg, train, val, out, device=device)
    step_callback = progress(trainer.state.step) if progress is not None else None
    w0, c0 = time.perf_counter(), time.process_time()
    state = trainer.train(step_callback)
    return RunResult(state, out, time.perf_counter() - w0, time.process_time() - c0)
