"""Segmenters: image (H, W, 3) uint8 RGB -> class probabilities P(C | pixel), (C, H, W) float32.

Every segmenter names its label set (``labels``), so traversable classes are chosen by name
and a model trained for another label set is caught instead of silently misread.

Backends:
- ``OracleSegmenter``: ground truth. Its "image" is a label image (H, W) of class indices
  (255 = ignore -> probability 0 everywhere), or a colour image in the label set's palette
  (as CARLA's ROS bridge publishes semantic images); ``OracleSegmenter.binary()`` reads a
  {0, 1} walkable mask with labels ("blocked", "walkable").
- ``SegformerSegmenter``: a Hugging Face SegFormer checkpoint directory, loaded with
  ``local_files_only`` (extra ``[segformer]``; ``SegformerImageProcessorPil`` needs no
  torchvision).
- ``OnnxSegmenter``: an ONNX model taking (1, 3, h, w) float32 and returning (1, C, h', w')
  logits, through onnxruntime (extra ``[onnx]``).
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Protocol

import numpy as np

from intentnav.errors import ConfigError, DataError, one_line
from intentnav.labels import CITYSCAPES, CITYSCAPES_PALETTE, IGNORE


class Segmenter(Protocol):
    """A segmenter may also have ``class_sums(image, groups) -> (G, H, W)`` float32, per
    group of class indices their summed probabilities, when it can compute that faster than
    the full (C, H, W) output (the estimator then uses it)."""

    labels: tuple[str, ...]

    def __call__(self, image: np.ndarray, /) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (C, H, W) float32 class probabilities (C = len(labels))."""
        ...


MAX_IMAGE_PIXELS = 4096 * 4096  # a 16-megapixel frame; larger ones are refused, not allocated


def check_image(image: np.ndarray) -> np.ndarray:
    """An (H, W, 3) uint8 RGB image of at most ``MAX_IMAGE_PIXELS``, or a DataError saying what
    is wrong with it."""
    a = np.asarray(image)
    if a.ndim == 2:
        raise DataError(f"image is grayscale {a.shape}; segmenters need (H, W, 3) RGB")
    if a.ndim != 3 or a.shape[2] != 3:
        raise DataError(f"image must be (H, W, 3) RGB, got {a.shape} (RGBA or BGRA? drop alpha)")
    if a.dtype != np.uint8:
        raise DataError(f"image must be uint8, got {a.dtype}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise DataError(f"image is empty ({a.shape[1]} x {a.shape[0]} pixels)")
    if a.shape[0] * a.shape[1] > MAX_IMAGE_PIXELS:
        raise DataError(
            f"image is {a.shape[1]} x {a.shape[0]} pixels, more than the {MAX_IMAGE_PIXELS / 1e6:.1f} MP a "
            "segmenter takes; downscale it first"
        )
    return a


def check_probs(probs: np.ndarray, labels: tuple[str, ...], shape: tuple[int, int]) -> np.ndarray:
    """Validate a segmenter's output: (C, H, W) finite, C = len(labels), (H, W) = shape."""
    p = np.asarray(probs)
    if p.shape != (len(labels), *shape):
        raise DataError(
            f"segmenter output has shape {p.shape}, expected {(len(labels), *shape)} "
            f"({len(labels)} classes at the image size)"
        )
    if not np.isfinite(p).all():
        raise DataError("segmenter output has non-finite probabilities")
    return p.astype(np.float32, copy=False)


def _softmax(logits: np.ndarray, axis: int = 0) -> np.ndarray:
    z = logits - logits.max(axis=axis, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=axis, keepdims=True)


def _resize_logits(logits: np.ndarray, height: int, width: int) -> np.ndarray:
    """Bilinear resize of (C, h, w) logits to (C, height, width) (align_corners=False)."""
    import torch
    from torch.nn import functional as F

    if logits.shape[1:] == (height, width):
        return logits
    t = torch.as_tensor(np.ascontiguousarray(logits), dtype=torch.float32)[None]
    return F.interpolate(t, size=(height, width), mode="bilinear", align_corners=False)[0].numpy()


class OracleSegmenter:
    """Ground-truth labels as one-hot probabilities."""

    def __init__(self, labels: tuple[str, ...] = CITYSCAPES, palette: np.ndarray | None = CITYSCAPES_PALETTE) -> None:
        self.labels = tuple(labels)
        self.palette = None if palette is None else np.asarray(palette, dtype=np.uint8)
        if self.palette is not None and self.palette.shape != (len(self.labels), 3):
            raise ConfigError("palette must have one RGB colour per label")

    @classmethod
    def binary(cls) -> OracleSegmenter:
        """For {0, 1} walkable masks (e.g. ETH/UCY's oracle.png)."""
        return cls(("blocked", "walkable"), None)

    def label_ids(self, label_image: np.ndarray) -> np.ndarray:
        """(H, W) integer ids, from ids or from palette colours (unknown colours -> 255)."""
        a = np.asarray(label_image)
        if a.ndim == 2:
            if not np.issubdtype(a.dtype, np.integer):
                raise DataError(f"label image must hold integers, got {a.dtype}")
            bad = (a >= len(self.labels)) & (a != IGNORE)
            if bad.any() or (a < 0).any():
                raise DataError(f"label image has ids outside 0..{len(self.labels) - 1} (and 255 = ignore)")
            return a.astype(np.int64)
        if a.ndim == 3 and a.shape[2] >= 3 and self.palette is not None:
            rgb = a[..., :3].astype(np.int64)
            code = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
            pal = self.palette.astype(np.int64)
            keys = (pal[:, 0] << 16) | (pal[:, 1] << 8) | pal[:, 2]
            order = np.argsort(keys)
            pos = np.clip(np.searchsorted(keys[order], code), 0, len(keys) - 1)
            found = keys[order][pos] == code
            return np.where(found, order[pos], IGNORE)
        raise DataError(f"label image must be (H, W) ids or (H, W, 3) colours, got {a.shape}")

    def __call__(self, label_image: np.ndarray) -> np.ndarray:
        ids = self.label_ids(label_image)
        probs = np.zeros((len(self.labels), *ids.shape), dtype=np.float32)
        valid = ids != IGNORE
        rows, cols = np.nonzero(valid)
        probs[ids[valid], rows, cols] = 1.0
        return probs


class SegformerSegmenter:
    """A SegFormer checkpoint directory (``config.json`` + weights), no hub access."""

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        try:
            import torch
            from transformers import SegformerForSemanticSegmentation, SegformerImageProcessorPil
        except ImportError:
            raise ConfigError("SegFormer needs transformers: pip install 'intentnav[segformer]'") from None
        path = Path(path)
        if not (path / "config.json").is_file():
            raise ConfigError(f"{path}: not a SegFormer checkpoint directory (no config.json)")
        try:
            self.model = SegformerForSemanticSegmentation.from_pretrained(path, local_files_only=True).eval().to(device)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{path}: cannot load SegFormer ({exc})") from exc
        try:
            self.processor = SegformerImageProcessorPil.from_pretrained(path, local_files_only=True)
        except OSError:  # no preprocessor_config.json: the library's defaults
            self.processor = SegformerImageProcessorPil()
        id2label = self.model.config.id2label
        self.labels = tuple(str(id2label[i]) for i in range(len(id2label)))
        self.device = device
        self._torch = torch

    def __call__(self, image: np.ndarray) -> np.ndarray:
        img = check_image(image)
        inputs = self.processor(images=img, return_tensors="pt")
        with self._torch.inference_mode():
            logits = self.model(pixel_values=inputs["pixel_values"].to(self.device)).logits
        logits = _resize_logits(logits[0].float().cpu().numpy(), *img.shape[:2])
        return check_probs(_softmax(logits), self.labels, img.shape[:2])


class OnnxSegmenter:
    """An ONNX segmentation model: input (1, 3, h, w) float32, output (1, C, h', w') logits,
    or probabilities when the output is named ``probabilities`` (as intentnav exports, at half
    resolution); either is resized bilinearly to the image.

    Input normalisation: ``(rgb / 255 - mean) / std``; ``size`` (h, w) resizes the input first
    (None = feed the image size).
    """

    def __init__(
        self,
        path: str | Path,
        labels: tuple[str, ...] = CITYSCAPES,
        size: tuple[int, int] | None = None,
        mean: tuple[float, float, float] = (0.485, 0.456, 0.406),
        std: tuple[float, float, float] = (0.229, 0.224, 0.225),
    ) -> None:
        try:
            import onnxruntime as ort
        except ImportError:
            raise ConfigError("ONNX needs onnxruntime: pip install 'intentnav[onnx]'") from None
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"{path}: no such ONNX model")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 4  # fatal only: a failure becomes our own one-line error
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # its fallback banner on a broken file
                self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own classes
            raise ConfigError(f"{path}: not a loadable ONNX model ({exc.__class__.__name__})") from exc
        self.input = self.session.get_inputs()[0].name
        self.outputs_probabilities = self.session.get_outputs()[0].name == "probabilities"
        self.labels = tuple(labels)
        self.size = size
        self.mean = np.asarray(mean, dtype=np.float32)[:, None, None]
        self.std = np.asarray(std, dtype=np.float32)[:, None, None]

    def __call__(self, image: np.ndarray) -> np.ndarray:
        img = check_image(image)
        out = _resize_logits(self._run(img), *img.shape[:2])
        return check_probs(out if self.outputs_probabilities else _softmax(out), self.labels, img.shape[:2])

    def _run(self, img: np.ndarray) -> np.ndarray:
        x = img.transpose(2, 0, 1).astype(np.float32) / 255.0
        if self.size is not None and tuple(self.size) != img.shape[:2]:
            x = _resize_logits(x, *self.size)
        x = ((x - self.mean) / self.std)[None]
        try:
            outs = self.session.run(None, {self.input: x.astype(np.float32)})
        except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own classes
            raise DataError(
                f"the ONNX model failed on a {img.shape[1]} x {img.shape[0]} image ({one_line(str(exc), 160)})"
            ) from exc
        if len(outs) != 1:
            raise DataError(f"ONNX model has {len(outs)} outputs, expected one (1, C, h, w)")
        out = np.asarray(outs[0])
        if out.ndim != 4 or out.shape[0] != 1 or out.shape[1] != len(self.labels):
            raise DataError(f"ONNX model output has shape {out.shape}, expected (1, {len(self.labels)}, h, w)")
        return np.asarray(out[0])

    def class_sums(self, image: np.ndarray, groups: list[list[int]]) -> np.ndarray:
        """(G, H, W) float32: per group, its summed class probabilities; for a model that
        outputs probabilities they are upsampled once (linear, so equal to summing the
        upsampled classes)."""
        if not self.outputs_probabilities:  # logits: no shortcut
            probs = self(image)
            return np.clip(np.stack([probs[idx].sum(0, dtype=np.float32) for idx in groups]), 0.0, 1.0)
        img = check_image(image)
        out = self._run(img)
        if not np.isfinite(out).all():
            raise DataError("segmenter output has non-finite probabilities")
        sums = np.stack([out[idx].sum(0) for idx in groups])
        return np.clip(_resize_logits(sums, *img.shape[:2]).astype(np.float32), 0.0, 1.0)
