"""``intentnav benchmark online``: the streaming estimator on the test bag, as a robot runs it.
Writes ``<results>/online.{json,md}``.

1. End to end, one thread: every frame of the test bag through ``IntentStream`` in one thread
   (segmentation inside ``add_image``), latency from a frame's arrival to its intentions, and
   the trajectory part alone (resampling, proposals, fusion); once with the paper's rule and
   once with every scene option on as the validation bag chose them for the checkpoint's kind of
   model (evaluation.ablation.COMBINATIONS; the flow's: occlusion awareness, the whole-path
   check, soft acceptance, unseen ground; whatever it holds).
2. Through ROS 2: ``intentnav ros2`` in its own process, the bag's messages published from a
   second node on loopback at real time for ``ros_seconds``; latency from publishing a frame to
   receiving the status of the intentions computed from it.
3. Soak: the whole bag replayed at 1x with segmentation on its own thread; the share of
   estimates later than the budget, and resident memory from minute 1 to the last minute.

Inputs: the dataset cache's test bag and a motion-model checkpoint, by default those of
``intentnav reproduce`` (its flow, seed 0).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.benchmarks.runner import one_thread, write_table
from intentnav.errors import ConfigError, DataError

BUDGET_MS = 60.0  # an estimate later than this (frame arrival to intentions) is late
K = 20


def test_bag(cache: Path) -> Path:
    """The test split's bag of a dataset cache."""
    meta = Path(cache) / "meta.json"
    if not meta.is_file():
        raise ConfigError(f"{cache}: no dataset cache; run `intentnav reproduce` or pass --cache")
    bags = json.loads(meta.read_text())["splits"]["test"]["bags"]
    path = Path(bags[0]["bag"])
    if not path.exists():
        raise DataError(f"{path}: the cache's test bag is gone (the cache was built from it)")
    return path


def _stream(checkpoint: Path, threaded: bool, online: Any = None) -> Any:
    from intentnav.online.build import build_stream
    from intentnav.online.stream import OnlineConfig

    return build_stream(checkpoint, k=K, threaded=threaded, online=online or OnlineConfig())


def all_options(cache: Path, folder: Path, kind: str = "flow") -> Any:
    """The stream's config with every scene option on, as the ablation chose them for a ``kind``
    (flow or gan) model's proposals; a prior (if the combination has one) from the cache's
    training tracks, written to ``folder`` (a temporary one)."""
    from intentnav.data.bags.cache import BagDataset
    from intentnav.evaluation.ablation import COMBINATIONS, training_prior
    from intentnav.online.stream import OnlineConfig

    c = COMBINATIONS[kind]
    prior = ""
    if c.prior:
        train = BagDataset(cache).load("train")
        prior = str(training_prior(train, c.prior_floor, c.prior_bandwidth).save(Path(folder) / "prior.npz"))
    return OnlineConfig(
        memory=c.memory,
        memory_trust=c.memory_trust,
        occlusion=c.occlusion,
        occlusion_margin=c.occlusion_margin,
        footprint_radius=c.footprint,
        footprint_structures=c.footprint_structures,
        path_spacing=c.path_spacing,
        beta=c.beta,
        prior=prior,
        prior_combine=c.prior or "fallback",
        unseen=c.unseen,
    )


def end_to_end(bag: Path, checkpoint: Path, online: Any = None) -> dict[str, Any]:
    from intentnav.online.bagfeed import feed_bag

    stream = _stream(checkpoint, False, online)
    stats = feed_bag(bag, stream, rate=0.0, budget=BUDGET_MS / 1e3)
    s = stats.summary()
    comp = np.array(stats.compute) * 1e3
    return {
        "estimates": s["estimates"],
        "latency_median_ms": s["latency_median_ms"],
        "latency_p99_ms": s["latency_p99_ms"],
        "trajectory_median_ms": s["compute_median_ms"],
        "trajectory_p99_ms": float(np.percentile(comp, 99)),
        "late_fraction": s["late_fraction"],
        "min_ade_m": s["min_ade_m"],
        "random_ade_m": s["random_ade_m"],
        "acceptance_mean": s["acceptance_mean"],
    }


def soak(bag: Path, checkpoint: Path, seconds: float | None = None) -> dict[str, Any]:
    from intentnav.online.bagfeed import feed_bag

    stream = _stream(checkpoint, True)
    stats = feed_bag(bag, stream, rate=1.0, budget=BUDGET_MS / 1e3, seconds=seconds)
    s = stats.summary()
    rss = np.array(stats.rss_mb)
    minute = 60.0 if rss[-1, 0] >= 180 else max(rss[-1, 0] / 3, 1e-9)  # short (test) bags: thirds
    first = rss[(rss[:, 0] >= minute) & (rss[:, 0] < 2 * minute), 1]
    last_minute = max(np.ceil(rss[-1, 0] / minute - 1e-6) - 1, 1)  # the last full minute
    last = rss[(rss[:, 0] >= last_minute * minute) & (rss[:, 0] <= (last_minute + 1) * minute), 1]
    return {
        "bag_seconds": s["bag_seconds"],
        "wall_seconds": s["wall_seconds"],
        "estimates": s["estimates"],
        "late": s["late"],
        "late_fraction": s["late_fraction"],
        "latency_median_ms": s["latency_median_ms"],
        "latency_p99_ms": s["latency_p99_ms"],
        "dropped_frames": stream.dropped_frames,
        "rss_minute_1_mb": float(np.median(first)) if first.size else float("nan"),
        "rss_last_minute_mb": float(np.median(last)) if last.size else float("nan"),
        "last_minute": int(last_minute) + 1,
        "rss_growth_pct": float(100 * (np.median(last) / np.median(first) - 1))
        if first.size and last.size
        else float("nan"),
        "min_ade_m": s["min_ade_m"],
        "random_ade_m": s["random_ade_m"],
    }


def through_ros2(bag: Path, checkpoint: Path, seconds: float) -> dict[str, Any]:
    """Node to node on loopback (see the module docstring); skipped without the extra."""
    try:
        import rclpy
    except ImportError:
        return {"skipped": "the [ros2] extra is not installed"}
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from intentnav.data.bags.live import stream_bag
    from intentnav.online.ros2 import BagPlayer, loopback_only

    loopback_only()
    env = {**os.environ, "ROS_DOMAIN_ID": str(150 + os.getpid() % 50)}
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    node_proc = subprocess.Popen(
        [sys.executable, "-m", "intentnav", "ros2", "--checkpoint", str(checkpoint), "--k", str(K)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    sent: dict[float, float] = {}
    received: list[tuple[float, dict[str, Any]]] = []
    rclpy.init()
    try:
        node = rclpy.create_node("intentnav_benchmark_player")
        player = BagPlayer(node)
        node.create_subscription(
            String, "/intentnav/status", lambda m: received.append((time.perf_counter(), json.loads(m.data))), 100
        )
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        deadline = time.time() + 180
        while not player.subscribed():
            if node_proc.poll() is not None or time.time() > deadline:
                raise DataError("benchmark online: the ROS 2 node did not start")
            ex.spin_once(timeout_sec=0.1)
        time.sleep(2.0)
        msgs = stream_bag(bag)
        first = next(msgs)
        wall0 = time.perf_counter()
        for msg in (first, *msgs):
            if msg.log_time - first.log_time > seconds:
                break
            while (delay := wall0 + (msg.log_time - first.log_time) - time.perf_counter()) > 0:
                ex.spin_once(timeout_sec=min(delay, 0.005))
            if msg.kind == "image":
                sent[round(msg.stamp, 6)] = time.perf_counter()
            player.publish(msg)
        end = time.perf_counter() + 2.0
        while time.perf_counter() < end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        rclpy.shutdown()
        node_proc.send_signal(signal.SIGINT)
        try:
            node_proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            node_proc.kill()
    e2e = np.array(
        [
            wall - sent[round(s["image_stamp"], 6)]
            for wall, s in received
            if s["ready"] and round(s["image_stamp"], 6) in sent
        ]
    )
    if not e2e.size:
        raise DataError("benchmark online: no intentions came back through ROS 2")
    return {
        "seconds": seconds,
        "frames_sent": len(sent),
        "estimates": int(e2e.size),
        "latency_median_ms": float(np.median(e2e) * 1e3),
        "latency_p99_ms": float(np.percentile(e2e, 99) * 1e3),
    }


def run(
    results: Path, cache: Path, checkpoint: Path, ros_seconds: float = 120.0, soak_seconds: float | None = None
) -> dict[str, Any]:
    """All three (see the module docstring); ``soak_seconds`` limits the soak (default: the
    whole bag)."""
    if not Path(checkpoint).is_file():
        raise ConfigError(f"{checkpoint}: missing; run `intentnav reproduce` or pass --checkpoint")
    one_thread()
    bag = test_bag(cache)
    from intentnav.model.training import load_checkpoint
    from intentnav.online.build import online_backend

    out: dict[str, Any] = {
        "bag": str(bag),
        "checkpoint": str(checkpoint),
        "backend": online_backend("auto"),
        "k": K,
        "budget_ms": BUDGET_MS,
        "threads": 1,
    }
    out["end_to_end"] = end_to_end(bag, checkpoint)
    with tempfile.TemporaryDirectory() as tmp:  # the prior file lives as long as the run
        kind = load_checkpoint(checkpoint)["kind"]
        out["end_to_end_all_options"] = end_to_end(bag, checkpoint, all_options(cache, Path(tmp), kind))
    out["ros2"] = through_ros2(bag, checkpoint, ros_seconds)
    out["soak"] = soak(bag, checkpoint, soak_seconds)
    e, r = out["end_to_end"], out["ros2"]
    lines = [
        "# Online: the streaming estimator on the test bag",
        "",
        f"Test bag `{Path(bag).name}` (320 × 240 frames at 2 Hz, odometry at 20 Hz), k = {K}, the shipped "
        f"segmenter ({out['backend']} backend), one thread, checkpoint `{checkpoint}`. "
        "Generated by `intentnav benchmark online`; "
        "latencies are medians and 99th percentiles of wall-clock time on the shared 2-core machine.",
        "",
        "| measurement | median (ms) | p99 (ms) | target |",
        "|---|---|---|---|",
        f"| frame arrival → intentions, one thread ({e['estimates']} frames) | {e['latency_median_ms']:.1f} "
        f"| {e['latency_p99_ms']:.1f} | ≤ 30 / ≤ 60 |",
        f"| trajectory part alone | {e['trajectory_median_ms']:.2f} | {e['trajectory_p99_ms']:.1f} | ≤ 5 median |",
    ]
    a = out["end_to_end_all_options"]
    lines += [
        f"| every scene option on: frame arrival → intentions | {a['latency_median_ms']:.1f} "
        f"| {a['latency_p99_ms']:.1f} | ≤ 30 / ≤ 60 |",
        f"| every scene option on: trajectory part alone | {a['trajectory_median_ms']:.2f} "
        f"| {a['trajectory_p99_ms']:.1f} | ≤ 5 median |",
    ]
    if "skipped" in r:
        lines.append(f"| through ROS 2 | skipped: {r['skipped']} | | ≤ 40 median |")
    else:
        lines.append(
            f"| through ROS 2, node to node on loopback ({r['estimates']} frames in {r['seconds']:.0f} s) "
            f"| {r['latency_median_ms']:.1f} | {r['latency_p99_ms']:.1f} | ≤ 40 median |"
        )
    sk = out["soak"]
    lines += [
        "",
        f"Soak: {sk['bag_seconds'] / 60:.1f} min of the bag at 1×, segmentation on its own thread: "
        f"{sk['estimates']} estimates, {sk['late']} ({sk['late_fraction']:.2%}) later than {BUDGET_MS:g} ms "
        f"(target ≤ 1 %); latency median {sk['latency_median_ms']:.1f} ms, p99 {sk['latency_p99_ms']:.1f} ms; "
        f"{sk['dropped_frames']} frames replaced before segmentation; resident memory minute 1 "
        f"{sk['rss_minute_1_mb']:.0f} MB → minute {sk['last_minute']} {sk['rss_last_minute_mb']:.0f} MB "
        f"({sk['rss_growth_pct']:+.2f} %, target ≤ 5 %). min_{K} ADE {sk['min_ade_m']:.3f} m, random "
        f"{sk['random_ade_m']:.3f} m against the bag's own future.",
    ]
    lines.append("")
    write_table(results, "online", out, "\n".join(lines))
    if Path(results).resolve() == Path("benchmarks/results").resolve():
        from intentnav.io import replace_block

        head = (
            "Measured by `intentnav benchmark online` (`benchmarks/results/online.md`; k = 20, one thread); not typed."
        )
        replace_block(Path("docs/benchmarks.md"), "online-results", head + "\n\n" + "\n".join(lines[4:]).strip())
    print("\n".join(lines))
    return out
