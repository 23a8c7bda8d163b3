"""Motion-model checkpoints: which config each kind has, reading one (checked, as data) and the
trained model it holds."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from intentnav.errors import CheckpointError
from intentnav.io.checkpoint import check_weights, load_checkpoint_file
from intentnav.model.config import GanConfig
from intentnav.model.flow import FlowConfig, FlowNet
from intentnav.model.generator import Generator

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
