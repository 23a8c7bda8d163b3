"""Figures in the style of the paper (matplotlib, Agg backend, PNG files)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from intentnav.scene.segmenters import CITYSCAPES, CITYSCAPES_PALETTE  # noqa: E402


def _palette(labels: tuple[str, ...]) -> np.ndarray:
    if tuple(labels) == CITYSCAPES:
        return CITYSCAPES_PALETTE
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (len(labels), 3)).astype(np.uint8)


def scene_figure(
    image: np.ndarray,
    probs: np.ndarray,
    labels: tuple[str, ...],
    traversability: np.ndarray,
    path: str | Path,
    top: int = 12,
) -> Path:
    """The paper's Fig. 3: (left) the image; (middle) the segmentation coloured by the most
    likely class, with a legend of the ``top`` most prominent classes; (right)
    P(traversable) in grey, white = 1."""
    arg = probs.argmax(0)
    pal = _palette(labels)
    counts = np.bincount(arg.ravel(), minlength=len(labels))
    shown = [i for i in np.argsort(-counts)[:top] if counts[i] > 0]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6), constrained_layout=True)
    ax[0].imshow(image)
    ax[0].set_title("image")
    ax[1].imshow(pal[arg])
    ax[1].set_title("segmentation (most likely class)")
    ax[1].legend(
        handles=[Patch(color=pal[i] / 255, label=labels[i]) for i in shown],
        loc="upper left",
        bbox_to_anchor=(1.0, 1.0),
        fontsize=7,
        frameon=False,
    )
    im = ax[2].imshow(traversability, cmap="gray", vmin=0, vmax=1)
    ax[2].set_title("P(traversable)")
    fig.colorbar(im, ax=ax[2], fraction=0.04)
    for a in ax:
        a.set_axis_off()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
