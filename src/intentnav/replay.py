"""``intentnav replay BAG``: the streaming estimator fed from a bag at real time (or
``rate`` times it), a live status line, and optionally the overlay video.

The stream sees only what a robot would (odometry, camera frames, camera_info; the camera's
mounting is ``mount``); the bag's own later odometry is the ground truth the status line
scores against (min_k and random ADE so far, metres).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.data.rosmsgs import Topics
from intentnav.errors import ConfigError, DataError
from intentnav.online.bagfeed import FeedStats, feed_bag
from intentnav.online.stream import IntentStream, OnlineEstimate


def status_line(stats: FeedStats, total: float | None) -> str:
    s = stats.summary()
    where = f"{stats.bag_seconds:6.1f}" + (f"/{total:.0f} s" if total else " s")
    if total and stats.bag_seconds > 0 and stats.wall_seconds > 0:  # from this replay's own pace
        eta = (total - stats.bag_seconds) * stats.wall_seconds / stats.bag_seconds
        where += f" (ETA {eta:.0f} s)"
    parts = [where, f"{s['estimates']} estimates"]
    if s["estimates"]:
        parts.append(f"latency {s['latency_median_ms']:.0f} ms (p99 {s['latency_p99_ms']:.0f})")
        parts.append(f"late {s['late_fraction']:.1%}")
        parts.append(f"acceptance {s['acceptance_mean']:.2f}")
    if s["scored"]:
        parts.append(f"ADE min_k {s['min_ade_m']:.2f} m, random {s['random_ade_m']:.2f} m")
    if stats.not_ready and not s["estimates"]:
        parts.append("not ready: " + max(stats.not_ready, key=lambda k: stats.not_ready[k]))
    return " | ".join(parts)


def replay(
    bag: Path,
    make_stream: Callable[[bool], IntentStream],
    video: Path | None = None,
    rate: float = 1.0,
    budget_ms: float = 60.0,
    topics: Topics = Topics(),
    status: bool = True,
) -> dict[str, Any]:
    """Replay one bag through the stream ``make_stream(threaded)`` builds (threaded when
    ``rate`` > 0; at rate 0 every frame is segmented in turn); returns FeedStats.summary()
    plus the video's frame count. Ctrl-C stops early and keeps what was done (video
    included)."""
    from intentnav.viz.video import OverlayVideo, overlay_frame

    if not Path(bag).exists():
        raise DataError(f"{bag}: no such bag")
    if rate < 0 or not np.isfinite(rate):
        raise ConfigError(f"--rate must be >= 0 (0: as fast as possible), got {rate}")
    if video is not None and video.suffix.lower() != ".mp4":
        raise ConfigError(f"{video}: the video is written as mp4; name it .mp4")
    stream = make_stream(rate > 0)
    total = _duration(bag)
    frames: list[tuple[float, np.ndarray]] = []

    def line(stats: FeedStats) -> None:
        if status:
            print("\r" + status_line(stats, total)[:160].ljust(160), end="", file=sys.stderr, flush=True)

    def run(writer: OverlayVideo | None) -> FeedStats:
        def draw(e: OnlineEstimate, truth: np.ndarray | None) -> None:
            if writer is None:
                return
            assert e.image is not None and e.camera is not None
            text = (
                f"t {e.stamp:.1f} s  accepted {e.accepted}/{e.proposals}  "
                f"latency {e.latency * 1e3:.0f} ms  image age {e.image_age:.2f} s"
            )
            frame = overlay_frame(
                e.image, e.camera, e.past, e.trajectories, e.likelihood, e.rejected, truth, e.traversability, text
            )
            frames.append((e.stamp, frame))
            if writer.frames == 0 and len(frames) < 3:
                return  # the frame rate is known after a few frames
            if writer.frames == 0:
                gaps = np.diff([t for t, _ in frames])
                writer.fps = float(np.clip(1.0 / np.median(gaps), 0.5, 60.0)) if gaps.size else 2.0
            while frames:
                writer.add(frames.pop(0)[1])

        stats = feed_bag(bag, stream, rate, topics, budget_ms / 1e3, draw, line)
        if stats.interrupted and status:
            print("\nintentnav: replay interrupted; keeping what was done", file=sys.stderr)
        if writer is not None:
            for _, frame in frames:
                writer.add(frame)
        return stats

    if video is not None:
        with OverlayVideo(video, 2.0) as writer:
            stats = run(writer)
            written = writer.frames
    else:
        stats, written = run(None), 0
    if status:
        line(stats)
        print(file=sys.stderr)
    out = stats.summary()
    out.update({"video": str(video) if video else None, "video_frames": written})
    out["problems"] = dict(stream.problems)
    out["dropped_frames"] = stream.dropped_frames
    return out


def _duration(bag: Path) -> float | None:
    from rosbags.highlevel import AnyReader

    try:
        with AnyReader([Path(bag)]) as reader:
            return float((reader.end_time - reader.start_time) * 1e-9)
    except Exception:  # noqa: BLE001 - the feed itself reports a broken bag properly
        return None
