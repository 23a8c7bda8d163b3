"""The training loop every motion model shares: steps, validation, atomic checkpoints, exact
resume and signal handling. Every random draw comes from one ``torch.Generator`` whose state
is checkpointed, so a resumed run reproduces the uninterrupted one bit for bit on the same
machine."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from intentnav.data.windows import WindowSet
from intentnav.errors import CheckpointError, DataError, Interrupted, one_line
from intentnav.io import write_json
from intentnav.io.checkpoint import check_weights, save_checkpoint
from intentnav.metrics import joint_min, sample_errors
from intentnav.model.checkpoint import CHECKPOINT_VERSION, ModelConfig, kind_of, load_checkpoint
from intentnav.model.flow import FlowNet
from intentnav.model.generator import Generator, displacements
from intentnav.model.motion import sample_futures
from intentnav.process import deferred_interrupts


def speed_scale(n: int, a: float, generator: torch.Generator) -> torch.Tensor:
    """(n, 1, 1) factors exp(U(-a, a)), one per training window: the speed-scale augmentation."""
    return torch.exp(a * (2 * torch.rand(n, 1, 1, generator=generator) - 1))


@dataclass
class TrainState:
    step: int = 0
    best_val_ade: float = math.inf
    history: list[dict[str, float]] = field(default_factory=list)
    cpu_s: float = 0.0  # CPU seconds of every run that led here (a resumed run adds its own)
    wall_s: float = 0.0  # wall seconds, likewise


def tensors(windows: WindowSet) -> tuple[torch.Tensor, torch.Tensor]:
    """Past (W, M, 2) and future (W, N, 2) displacements as float32 tensors."""
    full = np.concatenate([windows.past, windows.future], axis=1)
    rel = torch.as_tensor(displacements(full), dtype=torch.float32)  # float64 differences first
    m = windows.obs_len
    return rel[:, :m].contiguous(), rel[:, m:].contiguous()


class Trainer:
    """The loop every model shares: steps, validation, atomic checkpoints, exact resume.

    A subclass builds ``self.model`` (the sampler that is validated and saved as
    ``generator``) and its optimisers, and implements ``step`` and the two state hooks.
    """

    def __init__(
        self,
        cfg: ModelConfig,
        train: WindowSet,
        val: WindowSet,
        out_dir: str | Path,
        device: str = "cpu",
    ) -> None:
        for ws in (train, val):
            positions = np.concatenate([ws.past.reshape(-1, 2), ws.future.reshape(-1, 2)])
            if not np.isfinite(positions).all():
                raise DataError(f"{ws.name}: non-finite positions; training needs finite data")
            if (ws.obs_len, ws.pred_len) != (cfg.obs_len, cfg.pred_len):
                raise DataError(
                    f"{ws.name}: windows are {ws.obs_len}+{ws.pred_len} steps but the config "
                    f"asks for {cfg.obs_len}+{cfg.pred_len}"
                )
        self.cfg = cfg
        self.device = torch.device(device)
        self.out_dir = Path(out_dir)
        self.state = TrainState()
        keep = np.ones(len(val), dtype=bool)
        if 0 < cfg.val_windows < len(val):  # a fixed random subset of whole windows
            groups, counts = np.unique(val.group, return_counts=True)
            order = np.random.default_rng(0).permutation(len(groups))
            n = int(np.searchsorted(np.cumsum(counts[order]), cfg.val_windows)) + 1
            keep = np.isin(val.group, groups[order[:n]])
        self.val = val.subset(keep)
        self.model: Generator | FlowNet

    # Config fields a resumed run may change (the GAN: more steps; the flow's learning-rate
    # schedule spans its steps, so it must resume with the same).
    may_change: tuple[str, ...] = ("steps",)

    def step(self) -> dict[str, float]:
        """One training step; returns its losses."""
        raise NotImplementedError

    def parameters(self) -> list[torch.nn.Parameter]:
        """Every trained parameter (for the checkpoints' size)."""
        return list(self.model.parameters())

    def extra_state(self) -> dict[str, Any]:
        """Everything but the sampler's weights that an exact resume needs."""
        raise NotImplementedError

    def load_extra_state(self, ckpt: dict[str, Any]) -> None:
        raise NotImplementedError

    # -- validation and checkpoints ------------------------------------------------------
    def validate(self) -> dict[str, float]:
        """Joint per-window min_k ADE/FDE on the validation subset, with fixed noise (per
        agent when every window holds one agent)."""
        samples = sample_futures(
            self.model, self.val.past, self.cfg.k, seed=12345, group=self.val.group, kinematics=self.val.kinematics
        )
        ade, fde = sample_errors(samples, self.val.future)
        return {
            "val_ade": joint_min(ade, self.val.group),
            "val_fde": joint_min(fde, self.val.group),
        }

    def _checkpoint(self) -> dict[str, Any]:
        ckpt: dict[str, Any] = {"version": CHECKPOINT_VERSION, "config": self.cfg.to_dict()}
        if kind_of(self.cfg) != "gan":  # GAN checkpoints keep their earlier layout
            ckpt["kind"] = kind_of(self.cfg)
        ckpt["generator"] = self.model.state_dict()
        ckpt.update(self.extra_state())
        ckpt.update(
            step=self.state.step,
            best_val_ade=self.state.best_val_ade,
            history=self.state.history,
            train_cpu_s=self.state.cpu_s,
            train_wall_s=self.state.wall_s,
        )
        return ckpt

    def save(self, name: str) -> Path:
        path = self.out_dir / name
        save_checkpoint(self._checkpoint(), path)
        return path

    def resume(self, path: str | Path) -> None:
        """Continue from a ``last.pt``; the config must match in every field but ``may_change``."""
        ckpt = load_checkpoint(path)
        if ckpt["kind"] != kind_of(self.cfg):
            raise CheckpointError(f"{path}: holds a {ckpt['kind']} model, cannot resume it as a {kind_of(self.cfg)}")
        old = ckpt["config"].replace(**{n: getattr(self.cfg, n) for n in self.may_change})
        if old != self.cfg:
            diff = [
                f"{k}: {v} != {getattr(self.cfg, k)}" for k, v in old.to_dict().items() if v != getattr(self.cfg, k)
            ]
            raise CheckpointError(f"{path}: cannot resume with a different config: {'; '.join(diff)}")
        try:
            check_weights(ckpt["generator"], str(path))
            self.model.load_state_dict(ckpt["generator"])
            self.load_extra_state(ckpt)
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            why = f"{exc.__class__.__name__}: {one_line(str(exc), 120)}"
            raise CheckpointError(f"{path}: cannot resume from it ({why})") from exc
        self.state = TrainState(
            ckpt["step"],
            ckpt["best_val_ade"],
            ckpt["history"],
            float(ckpt.get("train_cpu_s", 0.0)),  # older checkpoints did not count it
            float(ckpt.get("train_wall_s", 0.0)),
        )

    def train(self, progress: Callable[[int, dict[str, float]], None] | None = None) -> TrainState:
        """Run until ``cfg.steps``; writes last.pt (and best.pt on a better validation).

        ``progress(step, losses)`` is called after every step. SIGINT or SIGTERM lets the
        current step finish, saves it to last.pt and raises ``Interrupted``: resuming from that
        file continues exactly as if nothing had happened. A second signal, or SIGKILL, stops
        at once; last.pt then holds the last validation step (also an exact resume point). A
        non-finite loss stops training with a DataError.
        """
        cfg = self.cfg
        self.out_dir.mkdir(parents=True, exist_ok=True)
        write_json(cfg.to_dict(), self.out_dir / "config.json")
        cpu0, wall0 = self.state.cpu_s - time.process_time(), self.state.wall_s - time.perf_counter()

        def clock() -> None:  # before every save: the checkpoint carries the time spent so far
            self.state.cpu_s, self.state.wall_s = cpu0 + time.process_time(), wall0 + time.perf_counter()

        with deferred_interrupts() as stop:
            while self.state.step < cfg.steps and not stop:
                losses = self.step()
                bad = [k for k, v in losses.items() if not math.isfinite(v)]
                if bad:
                    last = self.out_dir / "last.pt"
                    kept = f"{last} holds step {load_checkpoint(last)['step']}" if last.exists() else "nothing saved"
                    raise DataError(
                        f"training diverged at step {self.state.step + 1}: loss {bad[0]} is {losses[bad[0]]}; "
                        f"{kept} (try a lower learning rate)"
                    )
                self.state.step += 1
                if self.state.step % cfg.val_every == 0 or self.state.step == cfg.steps:
                    val = self.validate()
                    self.state.history.append({"step": self.state.step, **losses, **val})
                    clock()
                    if val["val_ade"] < self.state.best_val_ade:
                        self.state.best_val_ade = val["val_ade"]
                        self.save("best.pt")
                    self.save("last.pt")
                    losses.update(val)
                if progress is not None:
                    progress(self.state.step, losses)
            if stop.signum is not None:
                clock()
                path = self.save("last.pt")
                raise Interrupted(stop.signum, f"stopped after step {self.state.step}; saved {path}")
        return self.state
