"""The conditional generator G(z | X): LSTM encoder of past displacements, noise, LSTM decoder."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from intentnav.model.config import GanConfig
from intentnav.model.motion import evaluating, window_blocks


def displacements(positions: np.ndarray) -> np.ndarray:
    """(B, T, 2) positions, metres -> (B, T, 2) float64 displacements, the first one zero (as
    sgan). Taken in float64, before any cast to the network's float32."""
    p = np.asarray(positions, dtype=np.float64)
    return np.concatenate([np.zeros_like(p[:, :1]), np.diff(p, axis=1)], axis=1)


class Generator(nn.Module):
    """Samples future displacements given past displacements.

    The encoder's last hidden state goes through an MLP to ``hidden_dim - noise_dim`` units;
    an N(0, I) noise vector of ``noise_dim`` joins it to form the decoder's initial hidden
    state. The decoder emits one displacement per step and feeds its embedding back in.
    """

    kind = "gan"
    deterministic = False
    neighbours = 0  # single-agent: sgan's pooling is not part of SGAN-20V-20
    kinematics = False
    # Samples decoded at once when sampling: 40 000 in one block took twice as long as in
    # blocks of 4096 (one thread), whose states stay in the CPU's caches.
    SAMPLE_ROWS = 4096

    def __init__(self, cfg: GanConfig) -> None:
        super().__init__()
        self.cfg = cfg
        e, h = cfg.embedding_dim, cfg.hidden_dim
        self.embed = nn.Linear(2, e)
        self.encoder = nn.LSTM(e, h, batch_first=True)
        self.context = nn.Sequential(
            nn.Linear(h, cfg.mlp_dim),
            nn.ReLU(),
            nn.Linear(cfg.mlp_dim, h - cfg.noise_dim),
            nn.ReLU(),
        )
        self.decoder = nn.LSTMCell(e, h)
        self.out = nn.Linear(h, 2)

    def forward(
        self,
        past_rel: torch.Tensor,
        k: int,
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """k samples of future displacements per window, all in one pass.

        past_rel: (B, M, 2) float32 displacements, metres per step.
        noise: optional (B, k, noise_dim); drawn from ``generator`` when absent.
        Returns (B, k, N, 2) float32 displacements, metres per step.
        """
        b = past_rel.shape[0]
        _, (h_enc, _) = self.encoder(self.embed(past_rel))
        ctx = self.context(h_enc[0])  # (B, H - noise)
        if noise is None:
            noise = torch.randn(b, k, self.cfg.noise_dim, generator=generator, dtype=ctx.dtype, device=ctx.device)
        h = torch.cat([ctx[:, None].expand(b, k, ctx.shape[1]), noise], dim=2).reshape(b * k, -1)
        h, c = self.decoder(self.embed(past_rel[:, -1]).repeat_interleave(k, 0), (h, torch.zeros_like(h)))
        hs = [h[:, None]]
        if self.cfg.pred_len > 1:
            hs.append(self._rollout(h, c, self.cfg.pred_len - 1))
        return self.out(torch.cat(hs, dim=1)).reshape(b, k, self.cfg.pred_len, 2)

    def blocks(self, past_rel: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """``forward`` on blocks of at most ``SAMPLE_ROWS`` samples, concatenated: the same
        (B, k, N, 2) displacements (past_rel (B, M, 2), noise (B, k, noise_dim)), faster when
        B x k is large (sampling, and training's search of the best of k)."""
        k = noise.shape[1]
        blocks = window_blocks(len(past_rel), k, self.SAMPLE_ROWS)
        return torch.cat([self(past_rel[w], k, noise=noise[w]) for w in blocks])

    def _rollout(self, h: torch.Tensor, c: torch.Tensor, steps: int) -> torch.Tensor:
        """Hidden states of the next ``steps`` decoder steps, (S, steps, H).

        Each step's input is embed(out(h)), an affine function of h, so it folds into the
        recurrent weights: gates = (W_hh + W_ih E O) h + (b + W_ih (E b_o + b_e)). That turns
        the step-by-step loop into one fused LSTM call with a zero input: the same function,
        about a third faster on a CPU.
        """
        d, e, o = self.decoder, self.embed, self.out
        w_hh = d.weight_hh + d.weight_ih @ (e.weight @ o.weight)
        bias = d.bias_hh + d.bias_ih + d.weight_ih @ (e.weight @ o.bias + e.bias)
        w_ih = w_hh.new_zeros(w_hh.shape[0], 1)
        zeros = h.new_zeros(h.shape[0], steps, 1)
        out, _, _ = torch.lstm(
            zeros,
            (h[None], c[None]),
            [w_ih, w_hh, torch.zeros_like(bias), bias],  # W_ih, W_hh, b_ih (folded into b_hh), b_hh
            has_biases=True,
            num_layers=1,
            dropout=0.0,
            train=self.training,
            bidirectional=False,
            batch_first=True,
        )
        return out

    @property
    def obs_len(self) -> int:
        return self.cfg.obs_len

    @property
    def noise_mix(self) -> str:
        return self.cfg.noise_mix

    @property
    def pred_len(self) -> int:
        return self.cfg.pred_len

    def noise(self, count: int, k: int, generator: torch.Generator) -> torch.Tensor:
        """MotionModel: (count, k, noise_dim) N(0, I)."""
        return torch.randn(count, k, self.cfg.noise_dim, generator=generator)

    def offsets(
        self,
        past: np.ndarray,
        noise: torch.Tensor,
        neighbours: np.ndarray | None = None,
        kinematics: np.ndarray | None = None,
    ) -> np.ndarray:
        """MotionModel: (B, M, 2) float64 metres, noise (B, k, noise_dim) -> (B, k, N, 2)
        float64 offsets from the current position; the network sees displacements taken in
        float64."""
        k = noise.shape[1]
        if len(past) == 0:
            return np.zeros((0, k, self.cfg.pred_len, 2))
        rel_past = torch.as_tensor(displacements(past), dtype=torch.float32)
        with evaluating(self):
            rel = self.blocks(rel_past, noise)
        return torch.cumsum(rel, dim=2).double().numpy()
