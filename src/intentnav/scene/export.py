"""Export the built-in segmenter to ONNX (legacy TorchScript exporter: no onnxscript needed)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import torch

from intentnav.scene.network import load_weights


def export_onnx(weights: str | Path, out: str | Path, height: int = 240, width: int = 320) -> Path:
    """Write ``out`` (opset 17, dynamic height and width); returns its path."""
    model, _ = load_weights(str(weights))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model,
            (torch.zeros(1, 3, height, width),),
            str(tmp),
            dynamo=False,
            opset_version=17,
            input_names=["image"],
            output_names=["logits"],
            dynamic_axes={"image": {2: "height", 3: "width"}, "logits": {2: "height", 3: "width"}},
        )
    os.replace(tmp, out)
    return out
