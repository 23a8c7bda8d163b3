from pathlib import Path

import numpy as np
import pytest

from intentnav.data.windows import WindowSet
from intentnav.model.flow import FlowConfig
from intentnav.model.training import train_run
from intentnav.sim.recorder import RecordConfig, record_bag
from intentnav.sim.renderer import CameraConfig
from intentnav.sim.world import WorldConfig, build_world

WORLD = WorldConfig(blocks_x=2, blocks_y=2, block_size=30.0, margin=10.0, seed=1)
CAM = CameraConfig(width=64, height=48)


def _straight(n: int, seed: int, split: str) -> WindowSet:
    rng = np.random.default_rng(seed)
    heading = rng.uniform(0, 2 * np.pi, n)
    speed = rng.uniform(0.3, 0.7, n)
    steps = np.arange(-7, 9)[None, :, None] * (speed[:, None, None] * np.c_[np.cos(heading), np.sin(heading)][:, None])
    return WindowSet(steps[:, :8], steps[:, 8:], np.arange(n), 0.5, f"straight/{split}")


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small flow trained for a few steps on straight walking."""
    out = tmp_path_factory.mktemp("flow") / "run"
    cfg = FlowConfig(steps=40, val_every=40, hidden_dim=32, layers=2, val_windows=16)
    train_run(cfg, _straight(128, 0, "train"), _straight(16, 1, "val"), out)
    return out / "best.pt"


@pytest.fixture(scope="session")
def sim_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """12 s of the embedded simulator: odometry at 20 Hz, 64 x 48 frames at 2 Hz."""
    path = tmp_path_factory.mktemp("bag") / "drive.bag"
    record_bag(path, RecordConfig(minutes=0.2, world=WORLD, camera=CAM), 0, build_world(WORLD))
    return path
