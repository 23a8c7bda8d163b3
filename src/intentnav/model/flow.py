"""intentnav's own motion model: conditional flow matching in the agent's canonical frame.

The future is a point x in R^(2N) (waypoints relative to the current position, rotated so
the observed heading is +x, divided by a data scale). A velocity field v(x, t | past) is
learned by flow matching on straight paths from N(0, I) noise to the data (Lipman et al.
2023; MoFlow's setting without its distillation), and a sample is the noise integrated by
the midpoint rule from t = 0 to 1 in ``ode_steps`` steps. Every sample is an independent draw of the learned
P(X~ | X): nothing selects or spreads a set, so rejection sampling on them stays exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
import torch
from torch import nn

from intentnav.checks import in_ranges
from intentnav.errors import ConfigError
from intentnav.model.config import ModelConfigMethods
from intentnav.model.motion import NEIGHBOUR_FEATURES, evaluating, window_blocks


@dataclass(frozen=True)
class FlowConfig(ModelConfigMethods):
    """Every hyperparameter of the flow model and its training (chosen on ETH/UCY
    validation splits: DEVELOPERS.md). Lengths in steps, the learning rate per Adam step."""

    obs_len: int = 8  # observed steps M
    pred_len: int = 8  # predicted steps N
    hidden_dim: int = 256  # width of the residual MLP
    layers: int = 4  # residual blocks
    ode_steps: int = 2  # midpoint steps from noise to a sample (two network calls each)
    k: int = 20  # samples per window in the validation min_k
    batch_size: int = 256  # windows per step
    lr: float = 1e-3  # peak Adam learning rate (one-cycle schedule)
    flip: bool = True  # mirror training windows across the heading (left-right symmetry)
    reverse: bool = True  # add every training window played backwards (time reversal)
    augment_scale: float = 0.0  # each training window scaled by exp(U(-a, a)): speed variety (0 = off)
    steps: int = 30000  # training steps
    val_every: int = 2000  # validate and checkpoint every n steps
    val_windows: int = 2000  # agents in the validation subset of whole windows (0 = all)
    seed: int = 0  # seed of the initialisation, batches, augmentation and noise
    # window: agents observed together share their k noise draws (sgan's 'global'); agent: each its own
    noise_mix: Literal["agent", "window"] = "window"
    neighbours: int = 0  # nearest other agents of the window's group in the context (0: single-agent)
    basis: int = 0  # flow on this many principal components of the training futures (0: all 2N coordinates)
    kinematics: bool = False  # condition on the vehicle's odometry yaw, yaw rate and speed now (needs reverse off)

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "obs_len": (2, 100),
        "pred_len": (1, 100),
        "hidden_dim": (1, 4096),
        "layers": (1, 64),
        "ode_steps": (1, 1000),
        "k": (1, 1000),
        "batch_size": (1, 100_000),
        "lr": (1e-9, 1.0),
        "augment_scale": (0.0, 3.0),
        "steps": (1, 10_000_000),
        "val_every": (1, 10_000_000),
        "val_windows": (0, math.inf),
        "seed": (0, 2**63 - 1),
        "neighbours": (0, 64),
        "basis": (0, 200),
    }
    ARCHITECTURE = ("obs_len", "pred_len", "hidden_dim", "layers", "neighbours", "basis", "kinematics")

    def __post_init__(self) -> None:
        in_ranges(self)
        if self.basis > 2 * self.pred_len:
            raise ConfigError(f"basis {self.basis} > 2 * pred_len = {2 * self.pred_len} coordinates")
        if self.kinematics and self.reverse:
            raise ConfigError("kinematics needs reverse off: a window played backwards has no odometry at its end")
        self.check_budget()

    def cost(self) -> tuple[float, float, float]:
        h, d = self.hidden_dim, self.flow_dim
        width = 2 * self.obs_len * (1 + 3 * self.neighbours) + 8
        params = width * h + h * h * (self.layers + 1) + (d + 8) * h + h * d
        step = self.batch_size * params * 3  # forward and backward
        sample = self.k * self.ode_steps * 2 * params
        return float(params), float(step), float(sample)

    @property
    def flow_dim(self) -> int:
        """Dimensions the flow runs in: the principal components, or every coordinate."""
        return self.basis or 2 * self.pred_len


HEADING_MIN_STEP = 1e-3  # metres: below this the agent stands and the world's axes are kept


def canonical_rotation(past: np.ndarray) -> np.ndarray:
    """(B, M, 2) metres -> (B, 2, 2) rotations taking world axes to the canonical frame
    (+x along the heading ``past[:, -1] - past[:, -3]``, the last two steps; identity for an
    agent that stands). float64."""
    d = past[:, -1] - past[:, max(-3, -past.shape[1])]
    ang = np.where(np.linalg.norm(d, axis=1) > HEADING_MIN_STEP, np.arctan2(d[:, 1], d[:, 0]), 0.0)
    c, s = np.cos(ang), np.sin(ang)
    return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)


def to_canonical(points: np.ndarray, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(B, T, 2) world metres -> canonical metres (origin (B, 2), rot (B, 2, 2)); float64."""
    return np.einsum("bij,btj->bti", rot, points - origin[:, None])


def neighbours_canonical(feats: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(B, J, 5) ``neighbour_features`` (world axes) -> the same in each window's canonical axes
    (rot (B, 2, 2)); float64."""
    out = np.array(feats, dtype=np.float64)
    out[..., 0:2] = np.einsum("bij,bnj->bni", rot, feats[..., 0:2])
    out[..., 2:4] = np.einsum("bij,bnj->bni", rot, feats[..., 2:4])
    return out


KINEMATIC_FEATURES = 4  # cos and sin of the yaw against the heading, yaw rate, forward speed


def kinematics_canonical(kin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(B, 3) odometry kinematics (yaw rad, world; yaw rate rad/s; speed m/s) -> (B, 4) in
    each window's canonical frame (rot (B, 2, 2)): the yaw as cos and sin of its angle to the
    canonical +x, then the rate and speed (which a rotation leaves alone). float64."""
    rel = kin[:, 0] - np.arctan2(rot[:, 0, 1], rot[:, 0, 0])
    return np.stack([np.cos(rel), np.sin(rel), kin[:, 1], kin[:, 2]], -1)


class FlowNet(nn.Module):
    """The velocity field v(x, t | past): a residual MLP; the past enters every block's input
    through one embedding, t through sinusoidal features."""

    kind = "flow"
    deterministic = False
    TIME_FEATURES = 8
    # Samples integrated at once: larger blocks leave the CPU's caches (300 windows x 1000
    # draws took 2.2x as long in one block as in blocks of 16 windows, one thread).
    SAMPLE_ROWS = 16_384
    scale: torch.Tensor
    freq: torch.Tensor
    mean: torch.Tensor
    components: torch.Tensor
    kin_scale: torch.Tensor

    def __init__(self, cfg: FlowConfig) -> None:
        super().__init__()
        self.cfg = cfg
        h, d = cfg.hidden_dim, cfg.flow_dim
        width = 2 * cfg.obs_len + NEIGHBOUR_FEATURES * cfg.neighbours + KINEMATIC_FEATURES * cfg.kinematics
        self.context = nn.Sequential(nn.Linear(width, h), nn.SiLU(), nn.Linear(h, h))
        self.inp = nn.Linear(d + 2 * self.TIME_FEATURES, h)
        self.blocks = nn.ModuleList(nn.Sequential(nn.SiLU(), nn.Linear(h, h)) for _ in range(cfg.layers))
        self.out = nn.Sequential(nn.SiLU(), nn.Linear(h, d))
        self.register_buffer("freq", math.pi * 2.0 ** torch.arange(self.TIME_FEATURES, dtype=torch.float32))
        # metres per unit of the network's coordinates, set from the training data
        self.register_buffer("scale", torch.ones(()))
        # basis: future = scale * (mean + coefficients @ components); components (r, 2N) are the
        # training futures' principal directions times their standard deviations (set by
        # set_basis), so the flow's coordinates have unit variance like its noise
        if cfg.basis:  # only then: checkpoints without a basis keep their state's keys
            self.register_buffer("mean", torch.zeros(2 * cfg.pred_len))
            self.register_buffer("components", torch.eye(cfg.basis, 2 * cfg.pred_len))
        if cfg.kinematics:  # per-feature units of the kinematics, set from the training data
            self.register_buffer("kin_scale", torch.ones(KINEMATIC_FEATURES))

    @property
    def obs_len(self) -> int:
        return self.cfg.obs_len

    @property
    def noise_mix(self) -> str:
        return self.cfg.noise_mix

    @property
    def pred_len(self) -> int:
        return self.cfg.pred_len

    @property
    def neighbours(self) -> int:
        return self.cfg.neighbours

    @property
    def kinematics(self) -> bool:
        return self.cfg.kinematics

    def encode(
        self, past_c: torch.Tensor, neigh_c: torch.Tensor | None = None, kin_c: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, M, 2) canonical past, metres, (B, J, 5) canonical neighbour features (None:
        none present) and (B, 4) canonical kinematics (``kinematics_canonical``; required when
        the config has them) -> (B, H) context."""
        x = (past_c / self.scale).reshape(past_c.shape[0], -1)
        j = self.cfg.neighbours
        if j:
            if neigh_c is None:
                neigh_c = torch.zeros(past_c.shape[0], j, NEIGHBOUR_FEATURES)
            metric = neigh_c[..., :4] / self.scale  # positions and displacements in the network's unit
            x = torch.cat([x, torch.cat([metric, neigh_c[..., 4:]], -1).reshape(past_c.shape[0], -1)], 1)
        if self.cfg.kinematics:
            if kin_c is None:
                raise ConfigError("this flow was trained with kinematics; pass them")
            x = torch.cat([x, kin_c / self.kin_scale], 1)
        return self.context(x)

    def set_basis(self, fut_c: torch.Tensor) -> None:
        """Fit the basis to (B, N, 2) canonical training futures in metres (after ``scale``):
        their mean and top ``basis`` principal directions, each times its standard deviation.
        Without a basis the flow keeps the identity (every coordinate, no centring)."""
        if not self.cfg.basis:
            return
        y = (fut_c / self.scale).reshape(fut_c.shape[0], -1).double()
        mean = y.mean(0)
        _, sv, vt = torch.linalg.svd(y - mean, full_matrices=False)
        std = sv[: self.cfg.basis] / math.sqrt(max(y.shape[0] - 1, 1))
        self.mean.copy_(mean.float())
        self.components.copy_((vt[: self.cfg.basis] * std[:, None].clamp_min(1e-6)).float())

    def coefficients(self, fut_c: torch.Tensor) -> torch.Tensor:
        """(B, N, 2) canonical metres -> (B, r) the flow's coordinates (least squares on the basis)."""
        y = (fut_c / self.scale).reshape(fut_c.shape[0], -1)
        if not self.cfg.basis:
            return y
        c = self.components  # orthogonal rows: least squares is a division by their squared norms
        return (y - self.mean) @ c.T / (c * c).sum(1)

    def future(self, x: torch.Tensor) -> torch.Tensor:
        """(B, r) the flow's coordinates -> (B, N, 2) canonical metres."""
        y = self.mean + x @ self.components if self.cfg.basis else x
        return (y * self.scale).reshape(x.shape[0], self.cfg.pred_len, 2)

    def velocity(self, x: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        """x (B, r) the flow's coordinates, t (B,) in [0, 1], ctx (B, H) -> (B, r)."""
        a = t[:, None] * self.freq
        h = self.inp(torch.cat([x, torch.sin(a), torch.cos(a)], 1)) + ctx
        for block in self.blocks:
            h = h + block(h)
        return self.out(h)

    def loss(
        self,
        past_c: torch.Tensor,
        fut_c: torch.Tensor,
        generator: torch.Generator,
        neigh_c: torch.Tensor | None = None,
        kin_c: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Flow-matching loss of a batch: past (B, M, 2), future (B, N, 2), canonical metres;
        neighbours (B, J, 5) and kinematics (B, 4) canonical or None."""
        x1 = self.coefficients(fut_c)
        x0 = torch.randn(x1.shape, generator=generator)
        # Times from a logit-normal: more training where the path bends (mid-way), which is
        # what few integration steps need (Esser et al. 2024; better on ETH/UCY validation).
        t = torch.sigmoid(torch.randn(x1.shape[0], generator=generator))
        xt = x0 + t[:, None] * (x1 - x0)
        return (self.velocity(xt, t, self.encode(past_c, neigh_c, kin_c)) - (x1 - x0)).pow(2).mean()

    def noise(self, count: int, k: int, generator: torch.Generator) -> torch.Tensor:
        """MotionModel: (count, k, r) N(0, I), the flow's starting points (r = FlowConfig.flow_dim)."""
        return torch.randn(count, k, self.cfg.flow_dim, generator=generator)

    def sample_canonical(
        self,
        past_c: torch.Tensor,
        noise: torch.Tensor,
        neigh_c: torch.Tensor | None = None,
        kin_c: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(B, M, 2) canonical past, noise (B, k, r), neighbours (B, J, 5) and kinematics (B, 4)
        canonical or None -> (B, k, N, 2) canonical metres, integrated ``SAMPLE_ROWS`` samples
        at a time (``window_blocks``)."""
        part = [
            self._integrate(
                past_c[w],
                noise[w],
                None if neigh_c is None else neigh_c[w],
                None if kin_c is None else kin_c[w],
            )
            for w in window_blocks(past_c.shape[0], noise.shape[1], self.SAMPLE_ROWS)
        ]
        return torch.cat(part)

    def _integrate(
        self, past_c: torch.Tensor, noise: torch.Tensor, neigh_c: torch.Tensor | None, kin_c: torch.Tensor | None
    ) -> torch.Tensor:
        b, k, n = past_c.shape[0], noise.shape[1], self.cfg.ode_steps
        ctx = self.encode(past_c, neigh_c, kin_c).repeat_interleave(k, 0)
        x = noise.reshape(b * k, self.cfg.flow_dim)
        dt = 1.0 / n
        for i in range(n):
            t = torch.full((b * k,), i * dt)
            mid = x + 0.5 * dt * self.velocity(x, t, ctx)
            x = x + dt * self.velocity(mid, t + 0.5 * dt, ctx)
        return self.future(x).reshape(b, k, self.cfg.pred_len, 2)

    def offsets(
        self,
        past: np.ndarray,
        noise: torch.Tensor,
        neighbours: np.ndarray | None = None,
        kinematics: np.ndarray | None = None,
    ) -> np.ndarray:
        """MotionModel: (B, M, 2) float64 metres, noise (B, k, r), neighbours (B, J, 5) world
        axes or None, kinematics (B, 3) (needed when the config has them) -> (B, k, N, 2)
        float64 offsets from the current position, world axes (the frame change in float64)."""
        rot = canonical_rotation(past)
        past_c = to_canonical(past, past[:, -1], rot)
        neigh_c = kin_c = None
        if self.cfg.neighbours and neighbours is not None:
            neigh_c = torch.as_tensor(neighbours_canonical(neighbours, rot), dtype=torch.float32)
        if self.cfg.kinematics and kinematics is not None:
            kin_c = torch.as_tensor(kinematics_canonical(kinematics, rot), dtype=torch.float32)
        with evaluating(self):
            fut_c = self.sample_canonical(torch.as_tensor(past_c, dtype=torch.float32), noise, neigh_c, kin_c)
        return np.einsum("bji,bktj->bkti", rot, fut_c.double().numpy())
