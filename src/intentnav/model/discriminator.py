"""The discriminator D(X, X~): an LSTM over past and future displacements, then an MLP."""

from __future__ import annotations

import torch
from torch import nn

from intentnav.model.config import GanConfig


class Discriminator(nn.Module):
    """Scores whole trajectories (past + future displacements) as real (logit > 0) or fake;
    with sgan's loss the logits are ReLU'd, as its discriminator's (never below 0)."""

    def __init__(self, cfg: GanConfig) -> None:
        super().__init__()
        self.embed = nn.Linear(2, cfg.embedding_dim)
        self.encoder = nn.LSTM(cfg.embedding_dim, cfg.d_hidden_dim, batch_first=True)
        layers: list[nn.Module] = [nn.Linear(cfg.d_hidden_dim, cfg.mlp_dim), nn.ReLU(), nn.Linear(cfg.mlp_dim, 1)]
        if cfg.loss == "sgan":
            # sgan's make_mlp puts its activation after the last layer too: scores are >= 0
            layers.append(nn.ReLU())
        self.classify = nn.Sequential(*layers)

    def forward(self, traj_rel: torch.Tensor) -> torch.Tensor:
        """traj_rel: (B, M + N, 2) displacements, metres per step -> (B,) logits."""
        _, (h, _) = self.encoder(self.embed(traj_rel))
        return self.classify(h[0])[:, 0]
