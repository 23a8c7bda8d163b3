"""The paper's Fig. 1, moving: camera frames with the past, the ground truth and the accepted
intentions drawn, and a bird's-eye inset with the rejected proposals (``overlay_frame``,
``OverlayVideo``). Written with OpenCV (mp4v), readable back by OpenCV.

Colours (BGR on the frame): past white, ground truth green, accepted intentions from yellow
(least likely of the k) to red (most likely), rejected proposals grey (inset only); ground
the segmenter calls traversable is tinted green.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import cv2
import numpy as np

from intentnav.errors import OutputError
from intentnav.geometry.camera import Camera
from intentnav.io import atomic_path

PAST, TRUTH, REJECTED = (255, 255, 255), (60, 220, 60), (150, 150, 150)
INSET_PX, INSET_M = 200, 12.0  # inset side, pixels; metres from the vehicle to the inset's edge


def _likelihood_colours(likelihood: np.ndarray) -> list[tuple[int, int, int]]:
    lik = np.asarray(likelihood, dtype=np.float64)
    span = lik.max() - lik.min() if lik.size else 0.0
    w = (lik - lik.min()) / span if span > 0 else np.ones_like(lik)
    return [(0, int(230 * (1 - x)), 255) for x in w]  # yellow -> red


def _polyline(img: np.ndarray, pix: np.ndarray, ok: np.ndarray, colour: tuple[int, int, int], thick: int) -> None:
    """Segments between consecutive points that are both drawable."""
    for a, b, oa, ob in zip(pix[:-1], pix[1:], ok[:-1], ok[1:], strict=True):
        if oa and ob:
            p, q = np.round(a * 16).astype(np.int64), np.round(b * 16).astype(np.int64)
            cv2.line(img, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), colour, thick, cv2.LINE_AA, 4)


def overlay_frame(
    image: np.ndarray,
    camera: Camera,
    past: np.ndarray,
    intentions: np.ndarray,
    likelihood: np.ndarray,
    rejected: np.ndarray,
    truth: np.ndarray | None,
    traversability: np.ndarray | None = None,
    text: str = "",
    scale: int = 2,
) -> np.ndarray:
    """One video frame, (scale H, scale W, 3) uint8 BGR.

    image: (H, W, 3) uint8 RGB seen by ``camera``; past (M, 2), intentions (k, N, 2),
    rejected (R, N, 2), truth (N, 2) or None: metres, the camera's world frame; likelihood
    (k,); traversability: (H, W) P(traversable) or None.
    """
    rgb = np.asarray(image, dtype=np.uint8)
    h, w = rgb.shape[:2]
    frame = rgb[..., ::-1].astype(np.float32)
    if traversability is not None:
        tint = (np.asarray(traversability) > 0.5)[..., None]
        frame = np.where(tint, 0.7 * frame + 0.3 * np.array([60, 200, 60], np.float32), frame)
    out = np.ascontiguousarray(cv2.resize(frame.astype(np.uint8), (w * scale, h * scale)))
    current = np.asarray(past)[-1]

    def on_image(xy: np.ndarray, colour: tuple[int, int, int], thick: int) -> None:
        pts = np.concatenate([current[None], xy]) if xy is not past else xy
        pix, _, _ = camera.project(pts)
        ok = np.isfinite(pix).all(-1) & (np.abs(pix) < 1e4).all(-1)
        _polyline(out, (pix + 0.5) * scale - 0.5, ok, colour, thick)

    colours = _likelihood_colours(likelihood)
    order = np.argsort(likelihood, kind="stable")  # most likely drawn last, on top
    on_image(past, PAST, 2)
    for i in order:
        on_image(intentions[i], colours[i], 1)
    if truth is not None:
        on_image(truth, TRUTH, 2)
    # Bird's-eye inset: vehicle-centred, its heading (the last observed step) up.
    step = past[-1] - past[-2]
    yaw = np.arctan2(step[1], step[0]) if np.hypot(*step) > 1e-3 else 0.0
    c, s = np.cos(yaw), np.sin(yaw)
    inset = np.full((INSET_PX, INSET_PX, 3), 40, np.uint8)
    half = INSET_PX / 2

    def to_inset(xy: np.ndarray) -> np.ndarray:
        d = np.asarray(xy) - current
        fwd, left = d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c
        return np.stack([half - left / INSET_M * half, half - fwd / INSET_M * half], axis=-1)

    def on_inset(xy: np.ndarray, colour: tuple[int, int, int], thick: int) -> None:
        pts = to_inset(np.concatenate([current[None], xy]))
        _polyline(inset, pts, np.ones(len(pts), bool), colour, thick)

    for r in rejected[:200]:
        on_inset(r, REJECTED, 1)
    for i in order:
        on_inset(intentions[i], colours[i], 1)
    if truth is not None:
        on_inset(truth, TRUTH, 2)
    _polyline(inset, to_inset(past), np.ones(len(past), bool), PAST, 2)
    cv2.circle(inset, (int(half), int(half)), 3, PAST, -1)
    side = min(INSET_PX, out.shape[0] // 2, out.shape[1] // 2)
    out[:side, -side:] = cv2.resize(inset, (side, side))
    cv2.rectangle(out, (out.shape[1] - side, 0), (out.shape[1] - 1, side - 1), PAST, 1)
    if text:
        cv2.putText(out, text, (6, out.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, PAST, 1, cv2.LINE_AA)
    return out


class OverlayVideo:
    """An mp4 of ``overlay_frame`` frames, written under a temporary name and renamed into
    place when the ``with`` block ends (also after Ctrl-C: what was drawn is kept; removed
    only on an error)."""

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        self.fps = fps
        self.frames = 0
        self._writer: cv2.VideoWriter | None = None
        self._atomic: contextlib.AbstractContextManager[Path] | None = None
        self._tmp: Path | None = None

    def __enter__(self) -> OverlayVideo:
        self._atomic = atomic_path(self.path)
        self._tmp = self._atomic.__enter__()
        return self

    def add(self, frame: np.ndarray) -> None:
        if self._tmp is None:
            raise OutputError("OverlayVideo.add outside its with block")
        if self._writer is None:
            h, w = frame.shape[:2]
            self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter.fourcc(*"mp4v"), self.fps, (w, h))
            if not self._writer.isOpened():
                raise OutputError(f"{self.path}: OpenCV cannot write an mp4 video here")
        self._writer.write(frame)
        self.frames += 1

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        if self._writer is not None:
            self._writer.release()
        assert self._atomic is not None and self._tmp is not None
        if kind is not None and issubclass(kind, KeyboardInterrupt) and self._writer is not None:
            kind = exc = None  # keep what was drawn
        if self._writer is None and kind is None:  # no frame: no file
            with contextlib.suppress(_NoFrames):
                self._atomic.__exit__(_NoFrames, _NoFrames(), None)
            return
        self._atomic.__exit__(kind, exc, None)


class _NoFrames(Exception):
    pass
