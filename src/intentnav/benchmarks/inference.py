"""``intentnav benchmark inference``: median latencies on one thread, written to
``<results>/inference.json``: k = 20 samples for 1 and 64 windows (the GAN, the checkpoint's
model, noisy constant velocity), one ``estimate`` call
(segmentation excluded: a precomputed map), the traversability lookup of 10^6 waypoints, and
the shipped segmenter at 320 x 240 (torch and ONNX)."""

from __future__ import annotations

import functools
import json
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.benchmarks.runner import median_ms, one_thread, write_table
from intentnav.errors import ConfigError


def run(results: Path, data: Path, checkpoint: Path, repeats: int = 300) -> dict[str, Any]:
    """Median latencies (ms, one thread); see the module docstring."""
    import torch

    from intentnav.data.eth_ucy import EthUcy
    from intentnav.evaluation.experiments import scene_estimator
    from intentnav.geometry.camera import Camera, look_at
    from intentnav.model.baselines import NoisyConstantVelocity
    from intentnav.model.config import GanConfig
    from intentnav.model.generator import Generator
    from intentnav.model.motion import MotionModel, sample_futures
    from intentnav.model.training import load_model
    from intentnav.scene.traversability import waypoint_likelihood

    if not Path(checkpoint).exists():
        raise ConfigError(f"{checkpoint}: missing; run `intentnav benchmark eth-ucy --scenes zara1 --seeds 0`")
    waypoint_likelihood(np.zeros((1, 1, 1, 2)), np.eye(3), np.ones((1, 1, 1)))  # compile
    one_thread()
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {"threads": 1, "k": 20, "repeats": repeats, "torch": torch.__version__}
    # k = 20 for 1 and 64 windows: the paper's GAN (untrained weights: the same cost), the
    # checkpoint's model and noisy constant velocity.
    models: dict[str, MotionModel] = {
        "gan": Generator(GanConfig(obs_len=8, pred_len=12)).eval(),
        "checkpoint": load_model(checkpoint),
        "noisy_cv": NoisyConstantVelocity(8, 12),
    }
    out["checkpoint_model"] = models["checkpoint"].kind
    for name, model in models.items():
        for w in (1, 64):
            past = np.cumsum(rng.normal(0, 0.3, (w, 8, 2)), axis=1)
            out[f"sample_median_ms_{name}_{w}_windows"] = median_ms(
                functools.partial(sample_futures, model, past, 20, seed=0), repeats
            )
    # One estimate per call: the zara1 model of the eth-ucy benchmark on zara1's test windows
    # with its walkable mask and homography.
    adapter = EthUcy(data, "zara1")
    test = adapter.load("test")
    scene = adapter.scene_inputs("test", test)
    est = scene_estimator(load_model(checkpoint), scene, k=20)
    pick = rng.choice(len(test), repeats, replace=False)
    times, proposals = [], []
    for i in pick:
        t0 = time.perf_counter()
        e = est.estimate(test.past[i], None, scene.camera(i), traversability=scene.map(i))
        times.append((time.perf_counter() - t0) * 1e3)
        proposals.append(e.proposals)
    out["estimate_median_ms"] = statistics.median(times)
    out["estimate_p90_ms"] = float(np.percentile(times, 90))
    out["estimate_mean_proposals"] = float(np.mean(proposals))
    out["estimate_setting"] = f"{checkpoint}, zara1 test windows, walkable mask, k = 20"
    camera = Camera.from_matrices(
        np.array([[160.0, 0, 160], [0, 160, 120], [0, 0, 1]]),
        *look_at([0, 0, 1.2], 0.0, 0.25),
        320,
        240,
    )
    trav = rng.random((240, 320)).astype(np.float32)
    pts = rng.uniform(-2, 10, (1000, 50, 20, 2))  # 10^6 waypoints, 320 x 240 vehicle camera
    g = camera.relative_to([0.0, 0.0])  # the windows' current position: the origin
    out["lookup_median_ms_1e6_waypoints"] = median_ms(
        lambda: waypoint_likelihood(pts, g, trav[None], np.zeros(1000, int)),
        max(5, repeats // 30),
    )
    # The shipped segmenter at 320 x 240 (torch and ONNX), on a rendered frame.
    from intentnav.scene.network import NetworkSegmenter
    from intentnav.scene.segmenters import OnnxSegmenter
    from intentnav.scene.weights import default_onnx
    from intentnav.sim.renderer import render
    from intentnav.sim.world import build_world

    world = build_world()
    R, t = look_at([*world.nodes[5], 1.2], 1.9, np.radians(8))
    frame = render(world, R, t).rgb
    torch_seg, onnx_seg = NetworkSegmenter(), OnnxSegmenter(default_onnx())
    n = max(10, repeats // 6)
    out["segment_torch_median_ms_320x240"] = median_ms(lambda: torch_seg(frame), n)
    out["segment_onnx_median_ms_320x240"] = median_ms(lambda: onnx_seg(frame), n)
    out["segment_torch_onnx_max_abs_diff"] = float(np.abs(torch_seg(frame) - onnx_seg(frame)).max())
    write_table(results, "inference", out)
    print(json.dumps(out, indent=2))
    return out
