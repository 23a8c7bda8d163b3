"""Figures in the style of the paper (matplotlib, Agg backend, PNG files)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from intentnav.io import atomic_path  # noqa: E402
from intentnav.labels import CITYSCAPES, CITYSCAPES_PALETTE  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from intentnav.geometry.camera import Camera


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
    return _save(fig, path, 110)


def _save(fig: Figure, path: str | Path, dpi: int) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    return Path(path)


def min_k_figure(curves: dict[str, dict[str, list[float]]], path: str | Path) -> Path:
    """The paper's Fig. 4: min_k ADE (left) and FDE (right) against k, one line per entry of
    ``curves`` ({"name": {"k": [...], "ade": [...], "fde": [...], "ade_std": ..., ...}})."""
    # The oracle ablation is drawn dashed and underneath, so the built-in curve (often on top
    # of it) stays visible.
    style = {
        "no scene": {"color": "tab:blue", "zorder": 2},
        "scene": {"color": "tab:red", "marker": ".", "zorder": 3},
        "oracle scene": {"color": "tab:orange", "ls": "--", "zorder": 1},
    }
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.4), constrained_layout=True)
    for name, c in curves.items():
        kw = style.get(name, {})
        for a, m in zip(ax, ("ade", "fde"), strict=True):
            k = np.asarray(c["k"])
            y = np.asarray(c[m])
            a.plot(k, y, label=name, **kw)
            if f"{m}_std" in c:
                s = np.asarray(c[f"{m}_std"])
                a.fill_between(k, y - s, y + s, alpha=0.15, color=kw.get("color"), zorder=0)
    for a, m in zip(ax, ("ADE", "FDE"), strict=True):
        a.set_xlabel("k (samples)")
        a.set_ylabel(f"min_k {m} (m)")
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
        a.grid(alpha=0.3)
    ax[0].legend()
    return _save(fig, path, 110)


def _draw_futures(
    a: Axes,
    to_plot: Callable[[np.ndarray], np.ndarray],
    past: np.ndarray,
    truth: np.ndarray,
    accepted: np.ndarray,
    rejected: np.ndarray,
    truth_colour: str,
) -> None:
    """Rejected and accepted samples, their means in bold, and the truth, each joined to the
    current position; ``to_plot`` maps (n, 2) world points to the axes' (n, 2) coordinates."""

    def line(traj: np.ndarray, **kw: Any) -> None:
        xy = to_plot(np.concatenate([past[-1:], traj]))
        a.plot(xy[:, 0], xy[:, 1], **kw)

    for r in rejected:
        line(r, color="tab:blue", alpha=0.3, lw=0.8)
    for s in accepted:
        line(s, color="tab:red", alpha=0.55, lw=0.8)
    if len(rejected):
        line(np.mean(rejected, axis=0), color="tab:blue", lw=2.5, label="rejected proposals (mean bold)")
    line(np.mean(accepted, axis=0), color="tab:red", lw=2.5, label="intentions (mean bold)")
    line(truth, color=truth_colour, lw=2, label="ground truth")


def _draw_world(a: Axes, past: np.ndarray, truth: np.ndarray, accepted: np.ndarray, rejected: np.ndarray) -> None:
    a.plot(past[:, 0], past[:, 1], "k.-", lw=2, label="observed past")
    _draw_futures(a, lambda xy: xy, past, truth, accepted, rejected, "tab:green")


def _draw_image(
    a: Axes,
    background: np.ndarray,
    camera: Camera,
    past: np.ndarray,
    truth: np.ndarray,
    accepted: np.ndarray,
    rejected: np.ndarray,
) -> None:
    def to_pixels(xy: np.ndarray) -> np.ndarray:
        pix, _, vis = camera.project(xy)
        return np.where(vis[:, None], pix, np.nan)

    a.imshow(background)
    _draw_futures(a, to_pixels, past, truth, accepted, rejected, "lime")
    a.set_xlim(0, camera.width)
    a.set_ylim(camera.height, 0)
    a.set_axis_off()


def examples_figure(examples: list[dict[str, Any]], path: str | Path) -> Path:
    """The paper's Fig. 5, one row per example: (left) the world frame with the past
    (black), ground truth (green), accepted (red) and rejected (blue) samples and their means
    (bold); (middle) projected onto the segmentation; (right) onto the camera image.

    Each example: past (M, 2), truth (N, 2), accepted (k, N, 2), rejected (R, N, 2), image
    (H, W, 3), segmentation (H, W, 3) colours, camera (geometry.Camera), title.
    """
    fig, axes = plt.subplots(
        len(examples), 3, figsize=(13, 3.3 * len(examples)), constrained_layout=True, squeeze=False
    )
    for i, (row, ex) in enumerate(zip(axes, examples, strict=True)):
        args = (ex["past"], ex["truth"], ex["accepted"], ex["rejected"])
        _draw_world(row[0], *args)
        row[0].set_aspect("equal")
        row[0].set_title(ex.get("title", ""), fontsize=9)
        row[0].set_xlabel("x (m)")
        row[0].set_ylabel("y (m)")
        if i == 0:
            row[0].legend(fontsize=7, loc="best")
        _draw_image(row[1], ex["segmentation"], ex["camera"], *args)
        _draw_image(row[2], ex["image"], ex["camera"], *args)
    return _save(fig, path, 100)


def first_person_figure(
    image: np.ndarray,
    camera: Camera,
    past: np.ndarray,
    truth: np.ndarray,
    accepted: np.ndarray,
    path: str | Path,
) -> Path:
    """The paper's Fig. 1: the on-board view with the ground truth (green) and the k equally
    probable intentions (red)."""
    fig, a = plt.subplots(figsize=(6, 4.6), constrained_layout=True)
    _draw_image(a, image, camera, past, truth, accepted, np.zeros((0,) + truth.shape))
    a.legend(loc="lower left", fontsize=8, framealpha=0.8)
    return _save(fig, path, 110)


def recovered_figure(cases: list[dict[str, Any]], path: str | Path) -> Path:
    """Failures of the paper's rule that the scene options recover, one row per case: (left)
    the world frame with the past (black), ground truth (green), the paper's accepted samples
    (blue) and those with every option on (red); (right) the same on the camera image.

    Each case: past (M, 2), truth (N, 2), paper (k, N, 2), options (k, N, 2) metres, world
    frame; image (H, W, 3); camera (geometry.Camera); title.
    """
    fig, axes = plt.subplots(len(cases), 2, figsize=(10, 3.6 * len(cases)), constrained_layout=True, squeeze=False)
    for row, c in zip(axes, cases, strict=True):

        def draw(
            a: Axes, to_plot: Callable[[np.ndarray], np.ndarray], truth_colour: str, case: dict[str, Any] = c
        ) -> None:
            def line(traj: np.ndarray, **kw: Any) -> None:
                xy = to_plot(np.concatenate([case["past"][-1:], traj]))
                a.plot(xy[:, 0], xy[:, 1], **kw)

            for s_ in case["paper"]:
                line(s_, color="tab:blue", alpha=0.45, lw=0.8)
            for s_ in case["options"]:
                line(s_, color="tab:red", alpha=0.45, lw=0.8)
            line(case["paper"].mean(0), color="tab:blue", lw=2.5, label="paper's rule (mean bold)")
            line(case["options"].mean(0), color="tab:red", lw=2.5, label="every option on (mean bold)")
            line(case["truth"], color=truth_colour, lw=2, label="ground truth")

        a = row[0]
        a.plot(c["past"][:, 0], c["past"][:, 1], "k.-", lw=2, label="observed past")
        draw(a, lambda xy: xy, "tab:green")
        a.set_aspect("equal")
        a.set_title(c.get("title", ""), fontsize=9)
        a.set_xlabel("x (m)")
        a.set_ylabel("y (m)")
        a.legend(fontsize=7, loc="best")
        cam = c["camera"]

        def to_pixels(xy: np.ndarray, camera: Camera = cam) -> np.ndarray:
            pix, _, vis = camera.project(xy)
            return np.where(vis[:, None], pix, np.nan)

        row[1].imshow(c["image"])
        draw(row[1], to_pixels, "lime")
        row[1].set_xlim(0, cam.width)
        row[1].set_ylim(cam.height, 0)
        row[1].set_axis_off()
    return _save(fig, path, 100)


def beta_figure(curve: dict[str, list[float]], path: str | Path, title: str = "") -> Path:
    """Soft acceptance's trade-off against beta (accept with probability L^beta; 0 is no scene,
    1 the paper's rule): (left) random, mean and min_k ADE as changes against beta 0, (middle)
    the acceptance rate, (right) the share of accepted waypoints on ground the world calls not
    traversable (drawn where known). ``curve`` is ``evaluation.ablation.beta_sweep``'s."""
    beta = np.asarray(curve["beta"])
    base = int(np.argmin(np.abs(beta)))  # beta 0
    fig, ax = plt.subplots(1, 3, figsize=(11, 3.3), constrained_layout=True)
    for key, label in (("random_ade", "random"), ("mean_ade", "mean"), ("min_k_per_agent_ade", "min_k")):
        y = np.asarray(curve[key])
        ax[0].plot(beta, 100 * (y / y[base] - 1), marker=".", label=label)
    ax[0].set_ylabel("ADE change against no scene (%)")
    ax[0].legend(fontsize=8)
    ax[1].plot(beta, curve["acceptance_rate"], marker=".", color="tab:gray")
    ax[1].set_ylabel("acceptance rate")
    viol = np.asarray(curve["violations_waypoints"])
    if np.isfinite(viol).any():
        ax[2].plot(beta, 100 * viol, marker=".", color="tab:red")
    ax[2].set_ylabel("violations (% of accepted waypoints)")
    for a in ax:
        a.axvline(1.0, color="k", ls=":", lw=1)  # the paper's rule
        a.set_xlabel("beta (1: the paper's rule)")
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path, 110)


def ablation_changes(table: dict[str, Any], split: str) -> dict[str, dict[str, tuple[float, float]]]:
    """Per departure and scene of ``benchmarks.eth_ucy.merge_ablation``'s ``table``: its mean
    joint min_20 ADE on ``split`` against the replica's, (change %, the table's ``change_pct``;
    its seeds' std as % of the replica's mean, NaN for one seed); scenes without the
    departure's runs are left out."""
    rows = table["rows"]
    base = rows["sgan"]["scenes"]
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for model, row in rows.items():
        if model == "sgan":
            continue
        out[model] = {}
        for scene, change in row["change_pct"].items():
            ref, ade = base[scene][split]["ade"]["mean"], row["scenes"][scene][split]["ade"]
            out[model][scene] = (change[split], 100 * ade["std"] / ref if ade["n"] > 1 else np.nan)
    return out


def ablation_figure(table: dict[str, Any], path: str | Path) -> Path:
    """The SGAN replica's ablation as bars (``ablation_changes``): per scene, each departure's
    joint min_20 ADE change against the replica, with its seeds' spread; (left) the validation
    splits, where a departure is chosen (kept only if below 0 on all five), (right) the test
    scenes, reported only."""
    scenes = list(table["rows"]["sgan"]["scenes"])
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True, constrained_layout=True)
    for a, split in zip(ax, ("val", "test"), strict=True):
        changes = ablation_changes(table, split)
        width = 0.8 / max(1, len(changes))
        for i, (model, per_scene) in enumerate(changes.items()):
            x = [scenes.index(s) + (i - (len(changes) - 1) / 2) * width for s in per_scene]
            y, err = zip(*per_scene.values(), strict=True) if per_scene else ((), ())
            a.bar(x, y, width, yerr=err, capsize=2, label=model.removeprefix("sgan-"), color=f"C{i}")
        a.axhline(0, color="k", lw=0.8)
        a.set_xticks(range(len(scenes)), scenes)
        a.set_title("validation (where a departure is chosen)" if split == "val" else "test (reported only)")
        a.grid(axis="y", alpha=0.3)
    ax[0].set_ylabel("joint min_20 ADE against the replica (%)")
    ax[1].legend(fontsize=8, title="departure", title_fontsize=8)
    return _save(fig, path, 110)
