"""What a reproduce run does: its models, seeds, sizes and the measured step costs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    pass

MODELS = ("gan", "flow")  # the paper's proposal and intentnav's
# Single-thread seconds per training step of reproduce's configs on the bags (measured:
# DEVELOPERS.md): only their ratio matters, it orders the pool longest first and weighs the ETA.
STEP_SECONDS = {"gan": 0.024, "flow": 0.018}
MIOU_IMAGES = 300  # test images the segmenter's mIoU is measured on
# The flow's steps and peak lr on the bags, chosen on the validation bag (DEVELOPERS.md): a third
# of FlowConfig's 30 000 steps at 5x its lr, as good on every score, for a third of the cost.
FLOW_STEPS, FLOW_LR = 10_000, 5e-3


@dataclass(frozen=True)
class ReproduceConfig:
    out: Path = Path("runs/reproduce")
    bags: int = 6
    minutes: float = 10.0
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    gan_steps: int | None = None  # None: Social-GAN's 200 epochs of the training windows
    flow_steps: int = FLOW_STEPS  # the flow's training steps
    k: int = 20
    calibration_windows: int = 300  # test windows with 1000 samples each for the KDE NLL
    train_segmenter: bool = False
    segmenter_steps: int = 4500
    jobs: int = 2
    examples: int = 3
    quick: bool = False

    @classmethod
    def quick_run(cls, out: Path, **kw: Any) -> ReproduceConfig:
        """A small version for tests and CI: short bags, few steps."""
        kw.setdefault("seeds", (0, 1, 2))
        return cls(
            out=out,
            minutes=0.5,
            gan_steps=150,
            flow_steps=150,
            segmenter_steps=60,
            examples=2,
            calibration_windows=20,
            quick=True,
            **kw,
        )
