"""The conditional GAN's training: ``d_steps`` discriminator updates and ``g_steps`` generator
updates per step, each on a fresh batch of whole windows (as sgan's train.py), with the
adversarial and variety losses."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from intentnav.data.windows import WindowSet
from intentnav.errors import DataError
from intentnav.model.config import GanConfig
from intentnav.model.discriminator import Discriminator
from intentnav.model.generator import Generator
from intentnav.model.trainer import Trainer, speed_scale, tensors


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
        self.past_rel, self.fut_rel = tensors(train)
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
