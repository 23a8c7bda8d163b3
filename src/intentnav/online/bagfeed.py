"""A bag played into an ``IntentStream`` as a live vehicle would deliver it: ``feed_bag``.

Messages are delivered in recording order at ``rate`` times real time (by their log times;
``rate = 0``: as fast as possible). An estimate is made as soon as each camera frame is
segmented (the stream's ``on_frame``), and each one is scored against the bag's own future
once the odometry has reached it: min_k ADE (the best intention) and random ADE (the
average over intentions), metres, the positions interpolated from the odometry at the
intentions' times. Latency is wall-clock time from a frame's arrival to its intentions;
an estimate is late when its latency exceeds ``budget`` seconds.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.data.bags.live import stream_bag
from intentnav.data.rosmsgs import Topics
from intentnav.online.stream import IntentStream, OnlineEstimate
from intentnav.process import rss_mb


@dataclass
class FeedStats:
    """What a replay measured. Times in seconds, distances in metres."""

    messages: int = 0
    estimates: int = 0
    late: int = 0
    not_ready: Counter[str] = field(default_factory=Counter)
    latency: list[float] = field(default_factory=list)
    compute: list[float] = field(default_factory=list)
    acceptance: list[float] = field(default_factory=list)
    min_ade: list[float] = field(default_factory=list)
    random_ade: list[float] = field(default_factory=list)
    rss_mb: list[tuple[float, float]] = field(default_factory=list)  # (bag seconds, MB)
    bag_seconds: float = 0.0
    wall_seconds: float = 0.0
    interrupted: bool = False

    def summary(self) -> dict[str, Any]:
        lat = np.array(self.latency) * 1e3
        comp = np.array(self.compute) * 1e3

        def pct(a: np.ndarray, q: float) -> float:
            return float(np.percentile(a, q)) if a.size else float("nan")

        return {
            "messages": self.messages,
            "estimates": self.estimates,
            "late": self.late,
            "late_fraction": self.late / self.estimates if self.estimates else float("nan"),
            "latency_median_ms": pct(lat, 50),
            "latency_p99_ms": pct(lat, 99),
            "compute_median_ms": pct(comp, 50),
            "acceptance_mean": float(np.mean(self.acceptance)) if self.acceptance else float("nan"),
            "min_ade_m": float(np.mean(self.min_ade)) if self.min_ade else float("nan"),
            "random_ade_m": float(np.mean(self.random_ade)) if self.random_ade else float("nan"),
            "scored": len(self.min_ade),
            "not_ready": dict(self.not_ready),
            "bag_seconds": self.bag_seconds,
            "wall_seconds": self.wall_seconds,
            "interrupted": self.interrupted,
        }


Scored = Callable[[OnlineEstimate, "np.ndarray | None"], None]


def feed_bag(
    bag: str | Path,
    stream: IntentStream,
    rate: float = 1.0,
    topics: Topics = Topics(),
    budget: float = 0.06,
    on_scored: Scored | None = None,
    on_second: Callable[[FeedStats], None] | None = None,
    seconds: float | None = None,
) -> FeedStats:
    """Play ``bag`` into ``stream`` (see the module docstring).

    on_scored(estimate, truth): each estimate once its ground truth (N, 2) metres is known
        (None for the last ones, whose future the bag does not reach), in order.
    on_second(stats): about once per second of wall-clock time, e.g. for a status line.
    seconds: stop after this much of the bag (default: all of it). Ctrl-C stops the feed
    early; what was measured is returned (``interrupted`` set).
    """
    stats = FeedStats()
    lock = threading.Lock()
    waiting: deque[OnlineEstimate] = deque()
    odom_t: list[float] = []
    odom_xy: list[tuple[float, float]] = []
    dt, n = stream.cfg.dt, stream.estimator.motion.pred_len

    def on_frame() -> None:
        est = stream.estimate()
        with lock:
            if not est.ready:
                stats.not_ready[est.reason.split(":")[0].split(" (")[0]] += 1
                return
            stats.estimates += 1
            stats.latency.append(est.latency)
            stats.compute.append(est.compute)
            stats.acceptance.append(est.acceptance_rate)
            stats.late += est.latency > budget
            waiting.append(est)

    def score(final: bool = False) -> None:
        with lock:
            if not odom_t:
                return
            t = np.asarray(odom_t)
            xy = np.asarray(odom_xy)
            while waiting and (final or waiting[0].stamp + n * dt <= t[-1]):
                est = waiting.popleft()
                times = est.stamp + dt * np.arange(1, n + 1)
                truth = None
                if times[-1] <= t[-1]:
                    truth = np.stack([np.interp(times, t, xy[:, 0]), np.interp(times, t, xy[:, 1])], axis=1)
                    err = np.linalg.norm(est.trajectories - truth, axis=-1).mean(-1)
                    stats.min_ade.append(float(err.min()))
                    stats.random_ade.append(float(err.mean()))
                if on_scored is not None:
                    on_scored(est, truth)
            # Keep only the odometry the waiting estimates still need: memory stays bounded.
            keep_from = (waiting[0].stamp if waiting else t[-1]) - 1.0
            drop = int(np.searchsorted(t, keep_from))
            if drop > 1:
                del odom_t[: drop - 1], odom_xy[: drop - 1]

    stream.on_frame = on_frame
    wall0 = time.perf_counter()
    last_tick = wall0
    log0 = None
    try:
        for msg in stream_bag(bag, topics):
            log0 = msg.log_time if log0 is None else log0
            if seconds is not None and msg.log_time - log0 > seconds:
                break
            if rate > 0:
                delay = wall0 + (msg.log_time - log0) / rate - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            stats.messages += 1
            stats.bag_seconds = msg.log_time - log0
            if msg.kind == "camera_info":
                assert msg.K is not None
                stream.set_camera_info(msg.K, msg.width, msg.height)
            elif msg.kind == "pose":
                assert msg.position is not None and msg.orientation is not None
                if stream.add_pose(msg.stamp, msg.position, msg.orientation):
                    with lock:
                        if not odom_t or msg.stamp > odom_t[-1]:
                            odom_t.append(msg.stamp)
                            odom_xy.append((float(msg.position[0]), float(msg.position[1])))
            else:
                stream.add_encoded_image(msg.stamp, msg.data, msg.format)
            now = time.perf_counter()
            if now - last_tick >= 1.0:
                last_tick = now
                stats.wall_seconds = now - wall0
                score()
                stats.rss_mb.append((stats.bag_seconds, rss_mb()))
                if on_second is not None:
                    on_second(stats)
    except KeyboardInterrupt:  # Ctrl-C: stop feeding, keep what was measured
        stats.interrupted = True
    stream.close()  # waits for the frame being segmented
    score(final=True)
    stats.wall_seconds = time.perf_counter() - wall0
    stats.rss_mb.append((stats.bag_seconds, rss_mb()))
    return stats
