"""Training of every motion model: the GAN (adversarial + variety loss) and the flow, with
atomic checkpoints and exact resume.

One training step = ``d_steps`` discriminator updates and ``g_steps`` generator updates, each
on a fresh batch of windows (as sgan's train.py). Every random draw (batch order, rotations,
noise, smoothed labels) comes from one ``torch.Generator`` whose state is checkpointed, so a
resumed run reproduces the uninterrupted one bit for bit on the same machine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from intentnav.data.windows import WindowSet
from intentnav.errors import CheckpointError, DataError, Interrupted, one_line
from intentnav.io import claim_folder, remove_file, require_free, write_json
from intentnav.io.checkpoint import check_weights, load_checkpoint_file, save_checkpoint
from intentnav.metrics import joint_min, sample_errors
from intentnav.model.config import GanConfig
from intentnav.model.discriminator import Discriminator
from intentnav.model.flow import (
    FlowConfig,
    FlowNet,
    canonical_rotation,
    kinematics_canonical,
    neighbours_canonical,
    to_canonical,
)
from intentnav.model.generator import Generator, displacements
from intentnav.model.motion import neighbour_features, require_kinematics, sample_futures
from intentnav.process import deferred_interrupts

CHECKPOINT_VERSION = 1


ModelConfig = GanConfig | FlowConfig
CONFIGS: dict[str, type[GanConfig] | type[FlowConfig]] = {"gan": GanConfig, "flow": FlowConfig}


def kind_of(cfg: ModelConfig) -> str:
    """The model kind a config trains: ``gan`` or ``flow``."""
    return "flow" if isinstance(cfg, FlowConfig) else "gan"


def load_checkpoint(path: str | Path, expect: ModelConfig | None = None) -> dict[str, Any]:
    """Read a checkpoint; with ``expect``, fail naming every architecture field that differs.
    ``kind`` says which model it holds (checkpoints before the flow have none: the GAN)."""
    path = Path(path)
    ckpt = load_checkpoint_file(path)  # digest over the bytes, then plain data only
    if ckpt.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: not an intentnav checkpoint (version {CHECKPOINT_VERSION})")
    kind = ckpt.setdefault("kind", "gan")
    if kind not in CONFIGS:
        raise CheckpointError(f"{path}: holds an unknown model kind {kind!r} (known: {', '.join(CONFIGS)})")
    try:
        ckpt["config"] = CONFIGS[kind].from_dict(dict(ckpt["config"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: the checkpoint's config is unreadable ({exc})") from exc
    if expect is not None:
        if kind_of(expect) != kind:
            raise CheckpointError(f"{path}: holds a {kind} model, not a {kind_of(expect)}")
        diff = ckpt["config"].mismatches(expect)
        if diff:
            raise CheckpointError(f"{path}: incompatible config: {'; '.join(diff)}")
    return ckpt


def speed_scale(n: int, a: float, generator: torch.Generator) -> torch.Tensor:
    """(n, 1, 1) factors exp(U(-a, a)), one per training window: the speed-scale augmentation."""
    return torch.exp(a * (2 * torch.rand(n, 1, 1, generator=generator) - 1))


def build_model(cfg: ModelConfig) -> Generator | FlowNet:
    """An untrained sampler of the config's kind."""
    return FlowNet(cfg) if isinstance(cfg, FlowConfig) else Generator(cfg)


def load_model(path: str | Path, expect: ModelConfig | None = None) -> Generator | FlowNet:
    """The trained motion model of a checkpoint (the GAN's generator or the flow), in eval
    mode on the CPU."""
    ckpt = load_checkpoint(path, expect)
    if "generator" not in ckpt:
        raise CheckpointError(f"{path}: holds no model weights")
    if not isinstance(ckpt["generator"], dict):
        raise CheckpointError(f"{path}: holds no model weights")
    check_weights(ckpt["generator"], str(path))
    model = build_model(ckpt["config"])
    try:
        model.load_state_dict(ckpt["generator"])
    except (RuntimeError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"{path}: the model weights do not fit its config ({str(exc).splitlines()[0]})") from exc
    return model.eval()


@dataclass
class TrainState:
    step: int = 0
    best_val_ade: float = math.inf
    history: list[dict[str, float]] = field(default_factory=list)
    cpu_s: float = 0.0  # CPU seconds of every run that led here (a resumed run adds its own)
    wall_s: float = 0.0  # wall seconds, likewise


def _tensors(windows: WindowSet) -> tuple[torch.Tensor, torch.Tensor]:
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


class GanTrainer(Trainer):
    """Adversarial training of a Generator and Discriminator with the variety loss."""

    def __init__(
        self, cfg: GanConfig, train: WindowSet, val: WindowSet, out_dir: str | Path, device: str = "cpu"
    ) -> None:
        if len(train) < cfg.batch_size:  # batches of distinct windows
            raise DataError(f"{train.name}: {len(train)} windows, fewer than one batch")
        super().__init__(cfg, train, val, out_dir, device)
        self.gcfg = cfg
        torch.manual_seed(cfg.seed)  # parameter initialisation
        self.gen = Generator(cfg).to(self.device)
        self.model = self.gen
        self.disc = Discriminator(cfg).to(self.device)
        self.opt_g = torch.optim.Adam(self.gen.parameters(), lr=cfg.g_lr)
        self.opt_d = torch.optim.Adam(self.disc.parameters(), lr=cfg.d_lr)
        self.rng = torch.Generator().manual_seed(cfg.seed)
        self.past_rel, self.fut_rel = _tensors(train)
        # Agents grouped by window: batches take whole windows, for the joint variety loss.
        order = np.argsort(train.group, kind="stable")
        _, starts, counts = np.unique(train.group[order], return_index=True, return_counts=True)
        self.members = [torch.as_tensor(order[a : a + n]) for a, n in zip(starts, counts, strict=True)]
        self.perm = torch.randperm(len(self.members), generator=self.rng)
        self.cursor = 0

    # -- batches -------------------------------------------------------------------------
    def _batch(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Whole windows until ``batch_size`` agents (``batch_unit`` agents) or exactly
        ``batch_size`` windows (``windows``, sgan's batches of sequences): past (A, M, 2),
        future (A, N, 2) displacements and each agent's window number within the batch (A,)."""
        picked: list[torch.Tensor] = []
        agents = 0
        by_windows = self.gcfg.batch_unit == "windows"
        while (len(picked) if by_windows else agents) < self.gcfg.batch_size:
            if self.cursor == self.perm.numel():
                self.perm = torch.randperm(self.perm.numel(), generator=self.rng)
                self.cursor = 0
            picked.append(self.members[int(self.perm[self.cursor])])
            self.cursor += 1
            agents += picked[-1].numel()
        idx = torch.cat(picked)
        seg = torch.repeat_interleave(torch.arange(len(picked)), torch.tensor([p.numel() for p in picked]))
        b = idx.numel()
        past, fut = self.past_rel[idx], self.fut_rel[idx]
        if self.gcfg.augment_rotation:
            theta = torch.rand(b, generator=self.rng) * (2 * math.pi)
            c, s = torch.cos(theta), torch.sin(theta)
            rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)
            past = past @ rot.transpose(1, 2)
            fut = fut @ rot.transpose(1, 2)
        if self.gcfg.augment_scale > 0:
            scale = speed_scale(b, self.gcfg.augment_scale, self.rng).to(past.device)
            past, fut = past * scale, fut * scale
        return past.to(self.device), fut.to(self.device), seg.to(self.device)

    def _labels(self, n: int, real: bool) -> torch.Tensor:
        """Smoothed targets. intentnav: U(0.7, 1) per real and U(0, 0.3) per fake element.
        sgan: one U(0.7, 1.2) per batch for real, and 0 for fake (its ``zeros * uniform``)."""
        if self.gcfg.loss == "sgan":
            value = 0.7 + 0.5 * float(torch.rand((), generator=self.rng)) if real else 0.0
            return torch.full((n,), value, device=self.device)
        low, high = (0.7, 1.0) if real else (0.0, 0.3)
        return (low + (high - low) * torch.rand(n, generator=self.rng)).to(self.device)

    # -- updates -------------------------------------------------------------------------
    def _noise(self, seg: torch.Tensor, k: int) -> torch.Tensor:
        """(A, k, noise_dim) noise of the batch's agents (``seg``: each agent's window): one draw
        per agent, or with ``noise_mix`` window one per window given to each of its agents."""
        if self.gcfg.noise_mix == "agent":
            return self.gen.noise(seg.numel(), k, self.rng).to(self.device)
        return self.gen.noise(int(seg[-1]) + 1, k, self.rng)[seg.cpu()].to(self.device)

    def _d_step(self) -> float:
        past, fut, seg = self._batch()
        with torch.no_grad():
            fake = self.gen(past, 1, noise=self._noise(seg, 1))[:, 0]
        real_logit = self.disc(torch.cat([past, fut], 1))
        fake_logit = self.disc(torch.cat([past, fake], 1))
        n = past.shape[0]
        loss = F.binary_cross_entropy_with_logits(
            real_logit, self._labels(n, real=True)
        ) + F.binary_cross_entropy_with_logits(fake_logit, self._labels(n, real=False))
        self.opt_d.zero_grad(set_to_none=True)
        if self._dead(torch.cat([real_logit, fake_logit])):
            # Every gradient is exactly 0: skip computing them, but still step, as Adam's
            # momentum moves the weights on (the same result, without the backward pass).
            for p in self.disc.parameters():
                p.grad = torch.zeros_like(p)
        else:
            loss.backward()
        self.opt_d.step()
        return float(loss.detach())

    def _dead(self, scores: torch.Tensor) -> bool:
        """Whether sgan's discriminator (scores ReLU'd) is dead on this batch: every score 0, so
        every gradient through it is exactly 0 (sgan's discriminator dies early; DEVELOPERS.md)."""
        return self.gcfg.loss == "sgan" and not bool(scores.detach().any())

    def _variety_errors(self, fake: torch.Tensor, fut: torch.Tensor, seg: torch.Tensor, windows: int) -> torch.Tensor:
        """(windows, S) variety errors of S samples per agent (fake (A, S, N, 2) displacements):
        per window, the squared errors summed over its agents. intentnav: of positions, mean over
        steps. sgan: of displacements, summed over steps."""
        if self.gcfg.loss == "sgan":
            err = (fake - fut[:, None]).pow(2).sum(-1).sum(-1)
        else:
            err = (torch.cumsum(fake, 2) - torch.cumsum(fut, 1)[:, None]).pow(2).sum(-1).mean(-1)
        return err.new_zeros(windows, fake.shape[1]).index_add_(0, seg, err)

    def _g_step(self) -> tuple[float, float]:
        cfg = self.gcfg
        past, fut, seg = self._batch()
        b, windows = past.shape[0], int(seg[-1]) + 1
        noise = self._noise(seg, cfg.k)
        # The variety loss (min over the k samples) has gradients only through each window's
        # best sample: find it without gradients, then run the generator with gradients on
        # that sample and on sample 0 (the adversarial one) only. The same loss and gradients
        # as back-propagating through all k, for about a tenth of the backward pass. The search
        # runs in blocks of samples that stay in the CPU's caches: a third faster than in one
        # (zara1's 851 agents x 20), and the same numbers.
        with torch.no_grad():
            best = self._variety_errors(self.gen.blocks(past, noise), fut, seg, windows).argmin(dim=1)
        agents = torch.arange(b, device=noise.device)
        fake = self.gen(past, 2, noise=torch.stack([noise[agents, best[seg]], noise[:, 0]], 1))
        per_window = self._variety_errors(fake[:, :1], fut, seg, windows)[:, 0]
        # intentnav: per agent on average; sgan: divided per window by its agents x N, summed
        # over windows. One agent per window (the wheelchair) makes it the per-agent best-of-k.
        if cfg.loss == "sgan":
            l2 = (per_window / (torch.bincount(seg, minlength=windows).to(per_window.dtype) * cfg.pred_len)).sum()
        else:
            l2 = per_window.sum() / b
        # Adversarial loss on one sample per window, as sgan: scoring all k costs k times more.
        logits = self.disc(torch.cat([past, fake[:, 1]], 1))
        adv = F.binary_cross_entropy_with_logits(logits, self._labels(b, real=True))
        # A dead discriminator passes the generator exactly 0: leave it out of the backward pass.
        loss = cfg.l2_weight * l2 + cfg.adv_weight * (adv.detach() if self._dead(logits) else adv)
        self.opt_g.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.gen.parameters(), cfg.clip)
        self.opt_g.step()
        return float(adv.detach()), float(l2.detach())

    def parameters(self) -> list[torch.nn.Parameter]:
        return [*self.gen.parameters(), *self.disc.parameters()]

    def step(self) -> dict[str, float]:
        d = [self._d_step() for _ in range(self.gcfg.d_steps)]
        for _ in range(self.gcfg.g_steps):
            adv, l2 = self._g_step()
        return {"d": float(np.mean(d)), "g_adv": adv, "g_l2": l2}

    def extra_state(self) -> dict[str, Any]:
        return {
            "discriminator": self.disc.state_dict(),
            "opt_g": self.opt_g.state_dict(),
            "opt_d": self.opt_d.state_dict(),
            "rng": self.rng.get_state(),
            "perm": self.perm,
            "cursor": self.cursor,
        }

    def load_extra_state(self, ckpt: dict[str, Any]) -> None:
        self.disc.load_state_dict(ckpt["discriminator"])
        self.opt_g.load_state_dict(ckpt["opt_g"])
        self.opt_d.load_state_dict(ckpt["opt_d"])
        self.rng.set_state(ckpt["rng"])
        self.perm = ckpt["perm"]
        self.cursor = ckpt["cursor"]


class FlowTrainer(Trainer):
    """Flow matching of a FlowNet in the canonical frame, one-cycle learning rate; batches
    drawn with replacement."""

    may_change = ()

    def __init__(
        self, cfg: FlowConfig, train: WindowSet, val: WindowSet, out_dir: str | Path, device: str = "cpu"
    ) -> None:
        super().__init__(cfg, train, val, out_dir, device)
        self.fcfg = cfg
        torch.manual_seed(cfg.seed)  # parameter initialisation
        self.net = FlowNet(cfg).to(self.device)
        self.model = self.net
        full = np.concatenate([train.past, train.future], axis=1)
        group = train.group
        if cfg.reverse:  # a reversed window's neighbours are its group's reversed windows
            full = np.concatenate([full, full[:, ::-1]])
            group = np.concatenate([group, group + group.max(initial=0) + 1 - group.min(initial=0)])
        past, fut = full[:, : cfg.obs_len], full[:, cfg.obs_len :]
        rot = canonical_rotation(past)
        self.past_c = torch.as_tensor(to_canonical(past, past[:, -1], rot), dtype=torch.float32)
        self.fut_c = torch.as_tensor(to_canonical(fut, past[:, -1], rot), dtype=torch.float32)
        self.neigh_c = None
        if cfg.neighbours:
            feats = neighbours_canonical(neighbour_features(past, group, cfg.neighbours), rot)
            self.neigh_c = torch.as_tensor(feats, dtype=torch.float32)
        self.kin_c = None
        if cfg.kinematics:  # reverse is off (FlowConfig): the windows are the data's own
            for ws in (train, val):
                require_kinematics(self.net, ws.kinematics, len(ws), f"{ws.name or 'the'} windows")
            assert train.kinematics is not None
            kin = torch.as_tensor(kinematics_canonical(train.kinematics, rot), dtype=torch.float32)
            rms = kin[:, 2:].pow(2).mean(0).sqrt().clamp_min(1e-3)  # yaw rate, speed; cos and sin stay
            self.net.kin_scale.copy_(torch.cat([torch.ones(2), rms]))
            self.kin_c = kin
        # The network's unit: the RMS of the canonical future coordinates (metres).
        self.net.scale.fill_(max(float(self.fut_c.pow(2).mean().sqrt()), 1e-3))
        mirrored = self.fut_c * torch.tensor([1.0, -1.0]) if cfg.flip else self.fut_c[:0]
        self.net.set_basis(torch.cat([self.fut_c, mirrored]))  # symmetric under the flip augmentation
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)
        self.sched = torch.optim.lr_scheduler.OneCycleLR(self.opt, cfg.lr, total_steps=cfg.steps)
        self.rng = torch.Generator().manual_seed(cfg.seed)

    def step(self) -> dict[str, float]:
        idx = torch.randint(self.past_c.shape[0], (self.fcfg.batch_size,), generator=self.rng)
        past, fut = self.past_c[idx], self.fut_c[idx]
        neigh = None if self.neigh_c is None else self.neigh_c[idx]
        kin = None if self.kin_c is None else self.kin_c[idx]
        if self.fcfg.flip:  # mirror a random half across the heading (canonical y -> -y)
            sign = torch.where(torch.rand(idx.numel(), generator=self.rng) < 0.5, -1.0, 1.0)
            flip = torch.stack([torch.ones_like(sign), sign], -1)[:, None]
            past, fut = past * flip, fut * flip
            ones = torch.ones_like(sign)
            if neigh is not None:  # positions and displacements; the presence flag stays
                neigh = neigh * torch.stack([ones, sign, ones, sign, ones], -1)[:, None]
            if kin is not None:  # the yaw's sine and the yaw rate change sign
                kin = kin * torch.stack([ones, sign, sign, ones], -1)
        if self.fcfg.augment_scale > 0:  # positions and displacements scale; the presence flag stays
            scale = speed_scale(idx.numel(), self.fcfg.augment_scale, self.rng)
            past, fut = past * scale, fut * scale
            if neigh is not None:
                neigh = torch.cat([neigh[..., :4] * scale, neigh[..., 4:]], -1)
            if kin is not None:
                kin = torch.cat([kin[:, :3], kin[:, 3:] * scale[:, 0]], -1)
        loss = self.net.loss(
            past.to(self.device),
            fut.to(self.device),
            self.rng,
            None if neigh is None else neigh.to(self.device),
            None if kin is None else kin.to(self.device),
        )
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        self.sched.step()
        return {"flow": float(loss.detach())}

    def extra_state(self) -> dict[str, Any]:
        return {
            "opt": self.opt.state_dict(),
            "sched": self.sched.state_dict(),
            "rng": self.rng.get_state(),
        }

    def load_extra_state(self, ckpt: dict[str, Any]) -> None:
        self.opt.load_state_dict(ckpt["opt"])
        self.sched.load_state_dict(ckpt["sched"])
        self.rng.set_state(ckpt["rng"])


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
