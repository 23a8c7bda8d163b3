"""Export the built-in segmenter to ONNX (legacy TorchScript exporter: no onnxscript needed)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import torch

from intentnav.scene.network import load_weights


class _WithSoftmax(torch.nn.Module):
    def __init__(self, net: torch.nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).softmax(1)


def export_onnx(
    weights: str | Path, out: str | Path, height: int = 240, width: int = 320, softmax: bool = True
) -> Path:
    """Write ``out`` (opset 17, dynamic height and width); returns its path. With
    ``softmax`` the graph ends in probabilities (output "probabilities"), which saves the
    runtime a NumPy softmax; otherwise in logits."""
    model, _ = load_weights(str(weights))
    if softmax:
        model = _WithSoftmax(model).eval()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    name = "probabilities" if softmax else "logits"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model,
            (torch.zeros(1, 3, height, width),),
            str(tmp),
            dynamo=False,
            opset_version=17,
            input_names=["image"],
            output_names=[name],
            dynamic_axes={"image": {2: "height", 3: "width"}, name: {2: "height", 3: "width"}},
        )
    os.replace(tmp, out)
    return out
