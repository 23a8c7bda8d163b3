"""The flow's training: flow matching in the canonical frame, one-cycle learning rate, batches
drawn with replacement, flip and speed-scale augmentation."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from intentnav.data.windows import WindowSet
from intentnav.model.flow import (
    FlowConfig,
    FlowNet,
    canonical_rotation,
    kinematics_canonical,
    neighbours_canonical,
    to_canonical,
)
from intentnav.model.motion import neighbour_features, require_kinematics
from intentnav.model.trainer import Trainer, speed_scale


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
