"""The one frozen configuration of the GAN and its training; saved inside every checkpoint."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Literal, Self

from intentnav.checks import in_ranges
from intentnav.errors import CheckpointError, ConfigError

# Memory and compute bounds of every model config, as ``k`` has its range: a network of more
# parameters than this, or a training step or a window's k samples costing more multiply-adds,
# is refused on construction (the defaults sit 50 to 5000 times below them).
MAX_PARAMETERS = 20_000_000
MAX_STEP_WORK = 2e11  # multiply-adds of one training step
MAX_SAMPLE_WORK = 2e11  # multiply-adds of one window's k samples


class ModelConfigMethods:
    """What every model's frozen config dataclass shares: a dict form for checkpoints, a
    strict reader of it, ``replace`` and the architecture fields that must match on loading."""

    # Fields that change the network's shape or the meaning of its inputs and outputs.
    ARCHITECTURE: ClassVar[tuple[str, ...]] = ()

    def cost(self) -> tuple[float, float, float]:
        """Estimated (parameters, multiply-adds of a training step, of one window's k samples)."""
        raise NotImplementedError

    def check_budget(self) -> None:
        """Refuse (ConfigError) a config beyond ``MAX_PARAMETERS`` or the compute bounds."""
        params, step, sample = self.cost()
        if params > MAX_PARAMETERS:
            raise ConfigError(
                f"the network would have about {params / 1e6:.0f} M parameters, more than the "
                f"{MAX_PARAMETERS / 1e6:.0f} M intentnav allows; use fewer or narrower layers"
            )
        if step > MAX_STEP_WORK:
            raise ConfigError(
                f"a training step would cost about {step:.1e} multiply-adds, more than the {MAX_STEP_WORK:.0e} "
                "intentnav allows; use a smaller batch or network"
            )
        if sample > MAX_SAMPLE_WORK:
            raise ConfigError(
                f"one window's k samples would cost about {sample:.1e} multiply-adds, more than the "
                f"{MAX_SAMPLE_WORK:.0e} intentnav allows; use a smaller k or network"
            )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        unknown = sorted(set(data) - {f.name for f in fields(cls)})  # type: ignore[arg-type]
        if unknown:
            raise CheckpointError(f"config has unknown fields: {', '.join(unknown)}")
        return cls(**data)

    def replace(self, **changes: Any) -> Self:
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def mismatches(self, other: Self) -> list[str]:
        """Architecture fields where the two configs differ, as ``name: a != b``."""
        return [
            f"{n}: {getattr(self, n)} != {getattr(other, n)}"
            for n in self.ARCHITECTURE
            if getattr(self, n) != getattr(other, n)
        ]


@dataclass(frozen=True)
class GanConfig(ModelConfigMethods):
    """Every hyperparameter of the conditional GAN.

    Defaults are intentnav's settings (``train --gan-preset intentnav``): Social-GAN's published
    ones with departures each chosen on one ETH/UCY scene (generator lr 5e-4, 128
    agents per batch, rotation and speed-scale augmentation, 4000 steps, intentnav's loss). The
    paper's proposal in ``reproduce`` is ``paper()``: ``sgan_20v_20`` with only the departures
    that beat it on all five validation splits (DEVELOPERS.md, the ablation).
    Lengths are in steps, learning rates per Adam step, ``clip`` is a gradient-norm bound.
    """

    obs_len: int = 8  # observed steps M
    pred_len: int = 8  # predicted steps N
    embedding_dim: int = 16  # size of the displacement embedding
    hidden_dim: int = 32  # LSTM hidden size of the encoder and decoder
    mlp_dim: int = 64  # hidden size of the MLP between encoder and decoder
    noise_dim: int = 8  # dimensions of the noise vector z
    d_hidden_dim: int = 48  # LSTM hidden size of the discriminator
    k: int = 20  # samples per window in the variety loss and the validation min_k
    batch_size: int = 128  # agents per step (whole windows are added until it is reached), or windows
    batch_unit: Literal["agents", "windows"] = "agents"  # what batch_size counts (sgan: windows)
    g_lr: float = 5e-4  # generator Adam learning rate
    d_lr: float = 1e-3  # discriminator Adam learning rate
    d_steps: int = 2  # discriminator updates per step
    g_steps: int = 1  # generator updates per step
    clip: float = 1.5  # bound on the generator's gradient norm
    l2_weight: float = 1.0  # weight of the variety (best-of-k L2) loss
    adv_weight: float = 1.0  # weight of the adversarial loss
    # intentnav: variety loss on positions, per-element label smoothing; sgan: its train.py
    # (displacement errors summed over steps, one real label per batch, fake labels 0)
    loss: Literal["intentnav", "sgan"] = "intentnav"
    # window: agents observed together share their noise, in training and sampling (sgan's
    # default noise_mix_type 'global'); agent: each draws its own
    noise_mix: Literal["agent", "window"] = "agent"
    augment_rotation: bool = True  # random rotation of each training window about its origin
    augment_scale: float = 0.7  # each training window scaled by exp(U(-a, a)): speed variety
    steps: int = 4000  # training steps
    val_every: int = 500  # validate and checkpoint every n steps
    val_windows: int = 2000  # agents in the validation subset of whole windows (0 = all)
    seed: int = 0  # seed of the initialisation, batches, augmentation and noise

    # Valid values (inclusive), checked on construction and shown in the CLI's help.
    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "obs_len": (2, 100),
        "pred_len": (1, 100),
        "embedding_dim": (1, 4096),
        "hidden_dim": (1, 4096),
        "mlp_dim": (1, 4096),
        "noise_dim": (0, 4095),
        "d_hidden_dim": (1, 4096),
        "k": (1, 1000),
        "batch_size": (1, 100_000),
        "g_lr": (1e-9, 1.0),
        "d_lr": (1e-9, 1.0),
        "d_steps": (1, 100),
        "g_steps": (1, 100),
        "clip": (1e-6, 1e6),
        "l2_weight": (0.0, 1e6),
        "adv_weight": (0.0, 1e6),
        "augment_scale": (0.0, 3.0),
        "steps": (1, 10_000_000),
        "val_every": (1, 10_000_000),
        "val_windows": (0, math.inf),
        "seed": (0, 2**63 - 1),
    }

    def __post_init__(self) -> None:
        in_ranges(self)
        if self.noise_dim >= self.hidden_dim:
            raise ConfigError("noise_dim must be in [0, hidden_dim)")
        self.check_budget()

    def cost(self) -> tuple[float, float, float]:
        e, h, m, dh = self.embedding_dim, self.hidden_dim, self.mlp_dim, self.d_hidden_dim
        lstm = 4 * h * (e + h + 1) * 2 + 4 * dh * (e + dh + 1)  # encoder, decoder, discriminator
        params = lstm + 2 * h * m + 2 * dh * m + (h + m) * 4
        steps = self.obs_len + self.pred_len
        # discriminator updates on real and fake; the generator's best-of-k search without gradients
        d = self.d_steps * self.batch_size * steps * params * 6
        g = self.g_steps * self.batch_size * (self.k * self.pred_len + 6 * steps) * params
        step = d + g
        return float(params), float(step), float(self.k * steps * params)

    @classmethod
    def sgan_20v_20(cls, **kw: Any) -> GanConfig:
        """Social-GAN's SGAN-20V-20 as released (Gupta et al. 2018; agrimgupta92/sgan): its
        loss, batches of 64 sequences, k = 20, one noise vector per sequence (``noise_mix_type
        'global'``), no augmentation, and the optimiser of the released models' saved ``args``
        (sgan's ``print_args.py``; DEVELOPERS.md): Adam at 1e-4 for the generator and 1e-3 for
        the discriminator, one discriminator update per step, generator gradients clipped at
        2.0. ``kw`` overrides (e.g. lengths, steps, seed). sgan trains 200 epochs, 200 x
        sequences / 64 / d_steps iterations: 6488 to 8703 steps on the ETH/UCY leave-one-out
        training splits."""
        base = {
            "loss": "sgan",
            "batch_unit": "windows",
            "batch_size": 64,
            "noise_mix": "window",
            "g_lr": 1e-4,
            "d_lr": 1e-3,
            "d_steps": 1,
            "clip": 2.0,
            "augment_rotation": False,
            "augment_scale": 0.0,
            "k": 20,
        }
        return cls(**{**base, **kw})

    # The departures from SGAN-20V-20 that beat it on all five ETH/UCY validation splits in
    # ``benchmark eth-ucy``'s ablation (DEVELOPERS.md), at GanConfig's defaults in ``paper``.
    ADOPTED: ClassVar[tuple[str, ...]] = ("g_lr",)

    @classmethod
    def paper(cls, **kw: Any) -> GanConfig:
        """The paper's proposal as ``reproduce`` trains it: ``sgan_20v_20`` with the ``ADOPTED``
        departures (generator lr 5e-4). ``kw`` overrides; ``epoch_steps`` gives sgan's schedule."""
        return cls.sgan_20v_20(**{**{f: getattr(cls, f) for f in cls.ADOPTED}, **kw})

    def epoch_steps(self, windows: int, epochs: int = 200) -> int:
        """Training steps of ``epochs`` passes over ``windows`` training windows at this batch
        size: sgan's schedule (200 epochs of ``windows / batch_size / d_steps`` iterations),
        for ``batch_unit`` windows."""
        if self.batch_unit != "windows":
            raise ConfigError("epoch_steps counts batches of windows (batch_unit 'windows')")
        return max(1, round(epochs * windows / self.batch_size / self.d_steps))

    ARCHITECTURE = (
        "obs_len",
        "pred_len",
        "embedding_dim",
        "hidden_dim",
        "mlp_dim",
        "noise_dim",
        "d_hidden_dim",
    )
