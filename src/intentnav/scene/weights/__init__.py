"""Weights shipped with the package (trained by `intentnav segmenter train`, see README)."""

from __future__ import annotations

from pathlib import Path

from intentnav.errors import ConfigError

SEGNET = "segnet.pt"
SEGNET_ONNX = "segnet.onnx"


def default_weights() -> Path:
    p = Path(__file__).with_name(SEGNET)
    if not p.is_file():
        raise ConfigError(f"{p}: the shipped segmenter weights are missing from this install")
    return p


def default_onnx() -> Path:
    p = Path(__file__).with_name(SEGNET_ONNX)
    if not p.is_file():
        raise ConfigError(f"{p}: the shipped ONNX export of the segmenter is missing")
    return p
