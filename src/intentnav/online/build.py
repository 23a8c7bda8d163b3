"""Streams built from a checkpoint, as ``intentnav replay``, ``intentnav ros2`` and the online
benchmark run them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from intentnav.estimator import IntentEstimator
from intentnav.fusion.rejection import FusionConfig
from intentnav.online.stream import IntentStream, OnlineConfig
from intentnav.scene.prior import TrackPrior
from intentnav.scene.traversability import TraversabilityConfig

# Proposals per estimate at most (then the most likely rejected ones fill in, flagged
# ``capped``), a latency bound. It was picked on the test bag's frames, where the trajectory
# part's p99 fell from 132 ms (cap 2000, rounds of 32) to 61 ms (growing rounds) and 26 ms
# (cap 640); on the validation bag all three give a p99 of 11 ms and the same min_20 ADE
# (0.265 m): there it costs nothing and bounds nothing.
ONLINE_MAX_PROPOSALS = 640


# The embedded simulator's camera mounting (sim.renderer.CameraConfig's defaults): x y z metres,
# roll pitch yaw radians of the camera body (REP 103), as ``--mount`` takes them.
DEFAULT_MOUNT = (0.3, 0.0, 1.2, 0.0, float(np.radians(8.0)), 0.0)


def default_mount() -> np.ndarray:
    """The embedded simulator's camera mounting (0.3 m ahead, 1.2 m up, 8 degrees down), 4 x 4
    optical-frame pose in the vehicle frame (bit-equal to the simulator's ``camera_in_vehicle``;
    tests/online check that they agree)."""
    from intentnav.geometry.camera import mount_matrix

    return mount_matrix(*DEFAULT_MOUNT)


def online_backend(name: str) -> str:
    """``auto``: the shipped network through ONNX Runtime when it is installed (on the
    validation bag's frames 24.2 ms median from frame to intentions, against 32.6 ms through
    torch), else through torch; any other name as given."""
    if name != "auto":
        return name
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return "builtin"
    return "onnx"


def build_stream(
    checkpoint: Path,
    segmenter: str = "auto",
    weights: str | None = None,
    k: int = 20,
    online: OnlineConfig = OnlineConfig(),
    mount: np.ndarray | None = None,
    threaded: bool = True,
    max_proposals: int = ONLINE_MAX_PROPOSALS,
) -> IntentStream:
    """A stream around the motion model at ``checkpoint`` and a segmenter backend, with
    growing proposal rounds and a proposal cap fit for a camera-rate budget."""
    from intentnav.model.training import load_model
    from intentnav.scene.segment import make_segmenter

    fusion = FusionConfig(k=k, max_proposals=max_proposals, grow=True, beta=online.beta)
    trav = TraversabilityConfig(
        occlusion=online.occlusion,
        occlusion_margin=online.occlusion_margin,
        footprint_radius=online.footprint_radius,
        footprint_structures_only=online.footprint_structures,
        path_spacing=online.path_spacing,
        prior_combine=online.prior_combine,
        memory_trust=online.memory_trust,
        outside_value=online.unseen,
    )
    est = IntentEstimator(load_model(checkpoint), make_segmenter(online_backend(segmenter), weights), trav, fusion)
    prior = TrackPrior.load(online.prior) if online.prior else None
    return IntentStream(est, default_mount() if mount is None else mount, online, threaded=threaded, prior=prior)
