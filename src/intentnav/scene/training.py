"""Training the built-in segmenter on a dataset cache's RGB + label images.

Augmentation imitates what a real camera adds and the renderer lacks, so the network does not
learn the renderer's exact colours: per-image gamma, contrast, brightness and colour gains,
Gaussian blur, sensor noise, and horizontal flips (a mirrored street keeps its classes).
Training uses random crops at full resolution, so small classes such as poles keep their size,
and a class-balanced cross-entropy: class c weighs (median frequency / frequency of c) ** 0.5
(clipped to [0.2, 10]), so that a traffic light's few pixels count.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch.nn import functional as F

from intentnav.checks import in_ranges
from intentnav.data.bags.cache import BagDataset
from intentnav.errors import CheckpointError, ConfigError, DataError, Interrupted
from intentnav.io import claim_folder
from intentnav.io.checkpoint import check_weights, load_checkpoint_file, save_checkpoint
from intentnav.labels import IGNORE
from intentnav.process import deferred_interrupts
from intentnav.scene.network import SegNet, SegNetConfig, normalise, save_weights, standardise
from intentnav.scene.segmenters import OracleSegmenter


@dataclass(frozen=True)
class SegTrainConfig:
    steps: int = 4500  # optimiser steps
    batch: int = 8  # crops per step
    crop: tuple[int, int] = (128, 160)  # crop height and width, pixels
    lr: float = 3e-3  # peak learning rate (one-cycle schedule)
    weight_decay: float = 1e-4  # AdamW weight decay
    every: int = 2  # use every n-th image of the training split (2 Hz frames are near-duplicates)
    val_every: int = 500  # validate and checkpoint every n steps
    val_images: int = 200  # validation images (evenly spaced over the split)
    seed: int = 0  # seed of the initialisation, crops and augmentation
    balance: float = 0.5  # exponent of the class weights (0 = plain cross-entropy)
    # weight of a binary cross-entropy on P(road) + P(sidewalk), the quantity the fusion reads
    traversable_weight: float = 0.5
    traversable: tuple[str, ...] = ("road", "sidewalk")  # classes of that loss term
    net: SegNetConfig = SegNetConfig()

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "steps": (1, 10_000_000),
        "batch": (1, 1024),
        "crop": (16, 4096),
        "lr": (1e-9, 1.0),
        "weight_decay": (0.0, 1.0),
        "every": (1, 1_000_000),
        "val_every": (1, 10_000_000),
        "val_images": (1, 1_000_000),
        "seed": (0, 2**63 - 1),
        "balance": (0.0, 4.0),
        "traversable_weight": (0.0, 100.0),
    }

    def __post_init__(self) -> None:
        in_ranges(self)
        if len(self.crop) != 2 or any(c % 16 for c in self.crop):
            raise ConfigError(f"crop must be two sizes divisible by 16, got {self.crop}")


def load_split(
    ds: BagDataset,
    split: str,
    every: int = 1,
    limit: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Decoded images (n, H, W, 3) uint8 and label ids (n, H, W) uint8 of a cache split."""
    if not ds.has_labels(split):
        raise DataError(f"{ds.cache}/{split}: the bags have no semantic images to train on")
    idx = np.arange(0, ds.num_images(split), every)
    if limit is not None and len(idx) > limit:
        idx = idx[np.linspace(0, len(idx) - 1, limit).astype(int)]
    oracle = OracleSegmenter()
    w, h = ds.image_size(split)
    images = np.empty((len(idx), h, w, 3), dtype=np.uint8)
    labels = np.empty((len(idx), h, w), dtype=np.uint8)
    for n, i in enumerate(idx):
        images[n] = ds.image(split, int(i))
        labels[n] = oracle.label_ids(ds.label(split, int(i)))
        if progress is not None:
            progress(1)
    return images, labels


def _blur(x: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Per-image separable Gaussian blur of (B, 3, H, W); sigma (B,) pixels (0 = none)."""
    radius = 2
    t = torch.arange(-radius, radius + 1, dtype=x.dtype)
    k = torch.exp(-(t[None] ** 2) / (2 * sigma[:, None].clamp_min(1e-3) ** 2))
    k = k / k.sum(1, keepdim=True)
    b, c, h, w = x.shape
    xs = x.reshape(1, b * c, h, w)
    kx = k.repeat_interleave(c, 0)[:, None, None, :]
    ky = k.repeat_interleave(c, 0)[:, None, :, None]
    xs = F.conv2d(F.pad(xs, (radius, radius, 0, 0), mode="replicate"), kx, groups=b * c)
    xs = F.conv2d(F.pad(xs, (0, 0, radius, radius), mode="replicate"), ky, groups=b * c)
    return xs.reshape(b, c, h, w)


def augment(images: np.ndarray, gen: torch.Generator) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> augmented (B, 3, H, W) float32 in [0, 1]."""
    x = torch.as_tensor(images).permute(0, 3, 1, 2).float() / 255.0
    b = x.shape[0]

    def u(lo: float, hi: float, *shape: int) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand(b, *shape, generator=gen)

    x = x ** u(0.7, 1.4, 1, 1, 1)  # gamma
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * u(0.6, 1.4, 1, 1, 1) + mean  # contrast
    x = x * u(0.6, 1.4, 1, 1, 1) * u(0.85, 1.15, 3, 1, 1)  # brightness, colour gains
    x = _blur(x, u(0.0, 1.3) * (torch.rand(b, generator=gen) < 0.6))
    x = x + torch.randn(x.shape, generator=gen) * u(0.0, 0.04, 1, 1, 1)  # sensor noise
    return x.clamp(0.0, 1.0)


def iou(pred: np.ndarray, truth: np.ndarray, num_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-class intersection and union counts (C,), ignoring truth == 255."""
    valid = truth != IGNORE
    p, t = pred[valid].astype(np.int64), truth[valid].astype(np.int64)
    inter = np.bincount(t[p == t], minlength=num_classes)[:num_classes]
    area_p = np.bincount(p, minlength=num_classes)[:num_classes]
    area_t = np.bincount(t, minlength=num_classes)[:num_classes]
    return inter, area_p + area_t - inter


def class_weights(labels: np.ndarray, num_classes: int, power: float) -> torch.Tensor:
    """(C,) cross-entropy weights (median freq / freq) ** power, clipped to [0.2, 10]; classes
    absent from ``labels`` get 1."""
    counts = np.bincount(labels[labels != IGNORE].ravel(), minlength=num_classes)[:num_classes].astype(float)
    present = counts > 0
    w = np.ones(num_classes)
    if present.any():
        w[present] = np.clip((np.median(counts[present]) / counts[present]) ** power, 0.2, 10.0)
    return torch.as_tensor(w, dtype=torch.float32)


def traversable_loss(logits: torch.Tensor, labels: torch.Tensor, traversable: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of P(traversable) = sum of the traversable classes' softmax, from
    logits (B, C, H, W) against labels (B, H, W) (IGNORE pixels excluded); ``traversable`` (C,)
    bool."""
    logp = logits.log_softmax(1)
    log_t = torch.logsumexp(logp[:, traversable], dim=1)
    log_n = torch.logsumexp(logp[:, ~traversable], dim=1)
    valid = labels != IGNORE
    target = traversable[labels.clamp_max(len(traversable) - 1)]
    nll = -torch.where(target, log_t, log_n)
    return nll[valid].mean() if valid.any() else logits.sum() * 0.0


def evaluate_segmenter(model: SegNet, images: np.ndarray, labels: np.ndarray, batch: int = 8) -> dict[str, Any]:
    """Per-class IoU and mIoU over the classes present in ``labels``."""
    c = len(model.cfg.labels)
    inter, union = np.zeros(c, np.int64), np.zeros(c, np.int64)
    present = np.zeros(c, bool)
    model.eval()
    with torch.inference_mode():
        for a in range(0, len(images), batch):
            pred = model.probabilities(normalise(images[a : a + batch])).argmax(1).numpy()
            i, u = iou(pred, labels[a : a + batch], c)
            inter += i
            union += u
            ids = np.unique(labels[a : a + batch])
            present[ids[ids != IGNORE]] = True
    per_class = {model.cfg.labels[k]: float(inter[k] / union[k]) for k in range(c) if present[k] and union[k]}
    return {
        "miou": float(np.mean(list(per_class.values()))),
        "iou": per_class,
        "images": len(images),
    }


STATE = "state.pt"  # the full training state beside the weights, for an exact resume


def train_segmenter(
    cfg: SegTrainConfig,
    train: tuple[np.ndarray, np.ndarray],
    val: tuple[np.ndarray, np.ndarray],
    out: str | Path,
    progress: Callable[[int, dict[str, float]], None] | None = None,
    resume: bool = False,
) -> dict[str, Any]:
    """Train from scratch, or with ``resume`` continue ``out``/state.pt; writes ``out``/best.pt
    and last.pt (float16 weights) and state.pt. Returns the best validation metrics.

    state.pt (model, optimiser, schedule, random stream, best so far) is saved at every
    validation and, on SIGINT or SIGTERM, after the current step (then ``Interrupted`` is
    raised): a resumed run gives the weights of an uninterrupted one, bit for bit.
    """
    out = claim_folder(out, "segmenter run")
    if (out / STATE).exists() and not resume:
        raise CheckpointError(f"{out / STATE} exists: pass --resume to continue it, or a new --out")
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    model = SegNet(cfg.net)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr, total_steps=cfg.steps, pct_start=0.1)
    best: dict[str, Any] = {"miou": -math.inf}
    first, wall0 = 1, 0.0
    if resume:
        state = _load_state(out / STATE, cfg)
        try:
            check_weights(state["model"], str(out / STATE))
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["opt"])
            sched.load_state_dict(state["sched"])
            gen.set_state(state["rng"])
            best, first, wall0 = dict(state["best"]), int(state["step"]) + 1, float(state["train_wall_s"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            raise CheckpointError(f"{out / STATE}: cannot resume from it ({exc.__class__.__name__})") from exc
    images, labels = train
    n, h, w = labels.shape
    ch, cw = min(cfg.crop[0], h), min(cfg.crop[1], w)
    weight = class_weights(labels, len(cfg.net.labels), cfg.balance)
    trav = torch.zeros(len(cfg.net.labels), dtype=torch.bool)
    trav[[cfg.net.labels.index(c) for c in cfg.traversable if c in cfg.net.labels]] = True
    vsel = np.linspace(0, len(val[0]) - 1, min(cfg.val_images, len(val[0]))).astype(int)
    w0 = time.perf_counter() - wall0

    def save_state(step: int) -> None:
        blob = {
            "train_config": asdict(cfg),
            "step": step,
            "model": model.state_dict(),
            "opt": opt.state_dict(),
            "sched": sched.state_dict(),
            "rng": gen.get_state(),
            "best": best,
            "train_wall_s": time.perf_counter() - w0,
        }
        save_checkpoint(blob, out / STATE)

    step = first - 1
    with deferred_interrupts() as stop:
        for step in range(first, cfg.steps + 1):
            model.train()
            idx = torch.randint(0, n, (cfg.batch,), generator=gen).numpy()
            y0 = torch.randint(0, h - ch + 1, (1,), generator=gen).item()
            x0 = torch.randint(0, w - cw + 1, (1,), generator=gen).item()
            img = images[idx, y0 : y0 + ch, x0 : x0 + cw]
            lab = torch.as_tensor(labels[idx, y0 : y0 + ch, x0 : x0 + cw].astype(np.int64))
            x = augment(img, gen)
            if torch.rand(1, generator=gen).item() < 0.5:
                x, lab = x.flip(-1), lab.flip(-1)
            logits = F.interpolate(model(standardise(x)), size=(ch, cw), mode="bilinear", align_corners=False)
            loss = F.cross_entropy(logits, lab, weight=weight, ignore_index=IGNORE)
            if cfg.traversable_weight > 0:
                loss = loss + cfg.traversable_weight * traversable_loss(logits, lab, trav)
            if not torch.isfinite(loss):
                raise DataError(f"segmenter training diverged at step {step}: loss {float(loss)} (try a lower --lr)")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            info = {"loss": float(loss.detach())}
            if step % cfg.val_every == 0 or step == cfg.steps:
                metrics = evaluate_segmenter(model, val[0][vsel], val[1][vsel])
                info["val_miou"] = metrics["miou"]
                meta = {
                    "step": step,
                    "train_config": asdict(cfg),
                    "val": metrics,
                    "train_wall_s": time.perf_counter() - w0,
                }
                if metrics["miou"] > best["miou"]:
                    best = {**metrics, "step": step}
                    save_weights(model, str(out / "best.pt"), meta)
                save_weights(model, str(out / "last.pt"), meta)
                save_state(step)
            if progress is not None:
                progress(step, info)
            if stop:
                save_state(step)
                raise Interrupted(stop.signum or 0, f"stopped after step {step}; saved {out / STATE}")
    return best


def _load_state(path: Path, cfg: SegTrainConfig) -> dict[str, Any]:
    if not path.is_file():
        raise CheckpointError(f"{path}: nothing to resume (no training state)")
    try:
        state = load_checkpoint_file(path, "training state")
        saved = state["train_config"]
    except (KeyError, TypeError) as exc:
        raise CheckpointError(f"{path}: not a readable training state ({exc.__class__.__name__})") from exc
    mine = json.loads(json.dumps(asdict(cfg)))
    theirs = json.loads(json.dumps(saved))
    diff = [k for k in mine if k != "steps" and mine[k] != theirs.get(k)]
    if diff or theirs.get("steps") != mine["steps"]:
        raise CheckpointError(f"{path}: cannot resume with a different config ({', '.join(diff or ['steps'])})")
    return dict(state)
