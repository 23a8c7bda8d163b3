"""The built-in segmentation network: a small encoder-decoder in plain torch.

Input (B, 3, H, W) float32 RGB normalised with ImageNet's mean and std. ``SegNet.forward``
gives logits at 1/2 resolution (training upsamples them to the labels); ``probabilities``
gives P(class | pixel) (B, C, H, W) at the input resolution: the softmax is taken at 1/2 and
the probabilities are upsampled bilinearly, which keeps them normalised and costs a quarter
of a full-resolution softmax (the most expensive single operation of the network otherwise).

Encoder: a stride-2 stem (kept as a skip: thin poles and lamps are a few pixels wide), a
stride-4 stage, then inverted-residual (MobileNetV2-style) stages at 1/8 and 1/16 (dilated
every other block) with a pooled context branch. Decoder: the 1/16 and 1/8 features fused
with the 1/4 features, refined, upsampled to 1/2 and fused with the stem, refined again and
classified. About 0.85 M parameters at the default width.

For inference, ``fuse_batchnorm`` folds every BatchNorm into its convolution.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from intentnav.errors import CheckpointError, ConfigError, DataError
from intentnav.io.checkpoint import check_weights, load_checkpoint_file, save_checkpoint
from intentnav.labels import CITYSCAPES
from intentnav.scene.segmenters import check_image, check_probs

FORMAT = "intentnav-segnet-2"
MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class SegNetConfig:
    labels: tuple[str, ...] = CITYSCAPES
    width: int = 48  # channels at 1/4 and 1/2; 1/8 and 1/16 use 2x and 3x
    blocks: tuple[int, int] = (3, 4)  # inverted residual blocks at 1/8 and 1/16
    expand: int = 4

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SegNetConfig:
        d = dict(d)
        d["labels"] = tuple(d["labels"])
        d["blocks"] = tuple(d["blocks"])
        return cls(**d)


def _cbr(cin: int, cout: int, k: int = 3, s: int = 1, groups: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, s, dilation * (k // 2), dilation=dilation, groups=groups, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class _InvertedResidual(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int, expand: int, dilation: int = 1) -> None:
        super().__init__()
        mid = cin * expand
        self.body = nn.Sequential(
            _cbr(cin, mid, 1),
            _cbr(mid, mid, 3, stride, groups=mid, dilation=dilation),
            nn.Conv2d(mid, cout, 1, bias=False),
            nn.BatchNorm2d(cout),
        )
        self.skip = stride == 1 and cin == cout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.body(x)
        return x + y if self.skip else y


class SegNet(nn.Module):
    def __init__(self, cfg: SegNetConfig = SegNetConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        w, e = cfg.width, cfg.expand
        self.stem2 = nn.Sequential(_cbr(3, 16, 3, 2), _cbr(16, 16, 3, 1, groups=16), _cbr(16, 16, 1))
        self.stem4 = _cbr(16, w, 3, 2)
        s8 = [_InvertedResidual(w, 2 * w, 2, e)]
        s8 += [_InvertedResidual(2 * w, 2 * w, 1, e) for _ in range(cfg.blocks[0] - 1)]
        s16 = [_InvertedResidual(2 * w, 3 * w, 2, e)]
        s16 += [_InvertedResidual(3 * w, 3 * w, 1, e, dilation=1 + i % 2) for i in range(cfg.blocks[1] - 1)]
        self.s8, self.s16 = nn.Sequential(*s8), nn.Sequential(*s16)
        self.context = _cbr(3 * w, 3 * w, 1)
        self.fuse16 = _cbr(3 * w, w, 1)
        self.fuse8 = _cbr(2 * w, w, 1)
        self.refine4 = nn.Sequential(_cbr(w, w, 3, groups=w), _cbr(w, w, 1))
        self.skip2 = _cbr(16, w, 1)
        self.refine2 = nn.Sequential(_cbr(w, w, 3, groups=w), _cbr(w, w, 1))
        self.classify = nn.Conv2d(w, len(cfg.labels), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> logits (B, C, H/2, W/2)."""
        f2 = self.stem2(x)
        f4 = self.stem4(f2)
        f8 = self.s8(f4)
        f16 = self.s16(f8)
        f16 = f16 + self.context(F.adaptive_avg_pool2d(f16, 1))
        size = f4.shape[-2:]
        y = f4 + F.interpolate(self.fuse16(f16), size=size, mode="bilinear", align_corners=False)
        y = y + F.interpolate(self.fuse8(f8), size=size, mode="bilinear", align_corners=False)
        y = self.refine4(y)
        y = self.skip2(f2) + F.interpolate(y, size=f2.shape[-2:], mode="bilinear", align_corners=False)
        return self.classify(self.refine2(y))

    def half_probabilities(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> P(class | pixel) (B, C, H/2, W/2), the network's own resolution."""
        logits = self(x)
        # written out rather than .softmax(1): ONNX Runtime's Softmax over NCHW channels is 3x slower
        e = (logits - logits.amax(1, keepdim=True)).exp()
        return e / e.sum(1, keepdim=True)

    def probabilities(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> P(class | pixel) (B, C, H, W); bilinear weights are convex, so they stay normalised."""
        return F.interpolate(self.half_probabilities(x), size=x.shape[-2:], mode="bilinear", align_corners=False)


def fuse_batchnorm(model: SegNet) -> SegNet:
    """Fold each eval-mode BatchNorm into the convolution before it (in place; inference only)."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    model.eval()
    for child in model.modules():
        if isinstance(child, nn.Sequential):
            for i in range(len(child) - 1):
                conv, bn = child[i], child[i + 1]
                if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                    child[i] = fuse_conv_bn_eval(conv, bn)
                    child[i + 1] = nn.Identity()
    return model


def normalise(images: np.ndarray) -> torch.Tensor:
    """(B, H, W, 3) uint8 RGB -> (B, 3, H, W) float32 network input."""
    return standardise(torch.as_tensor(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255.0)


def standardise(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) RGB in [0, 1] -> network input (ImageNet mean and std)."""
    return (x - torch.tensor(MEAN).view(1, 3, 1, 1)) / torch.tensor(STD).view(1, 3, 1, 1)


def save_weights(model: SegNet, path: str, metrics: dict[str, Any] | None = None) -> None:
    """A torch file holding the config, float16 weights and training metrics (``weights_only``
    loadable)."""
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    blob = {
        "format": FORMAT,
        "config": model.cfg.to_dict(),
        "state": state,
        "metrics": metrics or {},
    }
    save_checkpoint(blob, path)


def load_weights(path: str, labels: tuple[str, ...] | None = None) -> tuple[SegNet, dict[str, Any]]:
    """Load a SegNet; with ``labels``, refuse weights trained for another label set."""
    from pathlib import Path

    p = Path(path)
    if not p.is_file() or p.stat().st_size == 0:
        raise ConfigError(f"{p}: missing or empty segmenter weights")
    try:
        blob = load_checkpoint_file(p, "segmenter weights")
    except CheckpointError as exc:
        raise ConfigError(str(exc)) from exc
    fmt = blob.get("format")
    try:
        cfg = SegNetConfig.from_dict(blob["config"]) if fmt == FORMAT else None
    except Exception as exc:  # noqa: BLE001 - any failure means an unusable file
        raise ConfigError(f"{p}: corrupt segmenter weights ({exc.__class__.__name__})") from exc
    if cfg is None:
        raise ConfigError(
            f"{p}: segmenter weights of format {fmt!r}; this intentnav reads {FORMAT!r} "
            "(retrain with `intentnav segmenter train`)"
        )
    if labels is not None and tuple(labels) != cfg.labels:
        raise ConfigError(f"{p}: weights are for labels {cfg.labels[:4]}..., not {tuple(labels)[:4]}...")
    model = SegNet(cfg)
    try:
        check_weights(blob["state"], str(p))
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in blob["state"].items()})
    except CheckpointError as exc:
        raise ConfigError(str(exc)) from exc
    except (RuntimeError, KeyError, AttributeError, TypeError) as exc:
        raise ConfigError(f"{p}: weights do not fit their own config ({exc.__class__.__name__})") from exc
    return model.eval(), blob.get("metrics", {})


class NetworkSegmenter:
    """The built-in network behind the Segmenter interface (default: the shipped weights)."""

    def __init__(self, path: str | Path | None = None, threads: int | None = None) -> None:
        from intentnav.scene.weights import default_weights

        self.path = str(path or default_weights())
        model, self.metrics = load_weights(self.path)
        self.model = fuse_batchnorm(model)
        self.labels: tuple[str, ...] = model.cfg.labels
        if threads is not None:
            torch.set_num_threads(threads)

    def _input(self, image: np.ndarray) -> torch.Tensor:
        img = check_image(image)
        h, w = img.shape[:2]
        if h % 16 or w % 16:
            raise DataError(f"image is {w} x {h}; the built-in segmenter needs sides divisible by 16")
        return normalise(img[None])

    def __call__(self, image: np.ndarray) -> np.ndarray:
        x = self._input(image)
        with torch.inference_mode():
            probs = self.model.probabilities(x)[0].numpy()
        return check_probs(probs, self.labels, (int(x.shape[-2]), int(x.shape[-1])))

    def class_sums(self, image: np.ndarray, groups: list[list[int]]) -> np.ndarray:
        """(G, H, W) float32: per group, the summed probabilities of its classes, upsampled
        once: bilinear interpolation is linear, so this equals summing the upsampled classes
        (to float rounding) at a fraction of the cost."""
        x = self._input(image)
        with torch.inference_mode():
            half = self.model.half_probabilities(x)
            sums = torch.stack([half[:, idx].sum(1) for idx in groups], dim=1)
            full = F.interpolate(sums, size=x.shape[-2:], mode="bilinear", align_corners=False)[0]
        return np.clip(full.numpy(), 0.0, 1.0)
