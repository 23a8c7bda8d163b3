"""Export the built-in segmenter to ONNX (legacy TorchScript exporter: no onnxscript needed)."""

from __future__ import annotations

import warnings
from pathlib import Path

import torch
from torch.nn import functional as F

from intentnav.io import atomic_path
from intentnav.scene.network import SegNet, fuse_batchnorm, load_weights


class _Probabilities(torch.nn.Module):
    def __init__(self, net: SegNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net.half_probabilities(x)


class _Logits(torch.nn.Module):
    """Logits at the input resolution, for runtimes that apply their own softmax."""

    def __init__(self, net: SegNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.interpolate(self.net(x), size=x.shape[-2:], mode="bilinear", align_corners=False)


def export_onnx(
    weights: str | Path, out: str | Path, height: int = 240, width: int = 320, softmax: bool = True
) -> Path:
    """Write ``out`` (opset 17, dynamic height and width, BatchNorm folded); returns its path.
    With ``softmax`` the graph ends in probabilities at half the input resolution (output
    "probabilities"; the ONNX backend upsamples them bilinearly, as ``SegNet.probabilities``
    does, which is faster outside ONNX Runtime's Resize); otherwise in logits at the input
    resolution."""
    net, _ = load_weights(str(weights))
    net = fuse_batchnorm(net)
    model = (_Probabilities(net) if softmax else _Logits(net)).eval()
    out = Path(out)
    name = "probabilities" if softmax else "logits"
    with atomic_path(out) as tmp, warnings.catch_warnings():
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
    return out
