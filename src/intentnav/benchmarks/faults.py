"""``intentnav benchmark faults``: training interrupted by SIGINT, SIGTERM or SIGKILL at random
moments and resumed must end bit-identical to an uninterrupted run with the same seed
(weights, optimiser states, RNG stream, batch order, validation history), for the GAN and for
the built-in segmenter. Writes ``<results>/faults.{json,md}``; the tests run a small version.

The child run is ``python -m intentnav.benchmarks.faults <folder> <gan|segmenter>``: a small
GAN on synthetic random-walk windows, or a small segmenter on synthetic images, resumed from
what an earlier run left in ``<folder>``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.benchmarks.runner import write_table
from intentnav.io import MARKER, remove_owned
from intentnav.io.checkpoint import load_checkpoint_file

SIGNALS = {"SIGINT": signal.SIGINT, "SIGTERM": signal.SIGTERM, "SIGKILL": signal.SIGKILL}


def _config() -> Any:
    from intentnav.model.config import GanConfig

    return GanConfig(batch_size=32, k=4, steps=160, val_every=40, val_windows=64, seed=3)


def _windows(n: int, seed: int) -> Any:
    from intentnav.data.windows import WindowSet

    rng = np.random.default_rng(seed)
    steps = np.cumsum(rng.normal(0.4, 0.15, (n, 16, 2)), axis=1)
    return WindowSet(steps[:, :8], steps[:, 8:], np.arange(n), 0.5, f"walks{seed}")


MODELS = {"gan": "last.pt", "segmenter": "state.pt"}  # what each run's resume reads


def child(folder: Path, model: str) -> None:
    """One (possibly resumed) training run into ``folder``."""
    import torch

    torch.set_num_threads(1)
    if model == "gan":
        from intentnav.model.training import train_run

        train_run(_config(), _windows(400, 0), _windows(100, 1), folder, mode="auto")
        return
    from intentnav.scene.training import SegTrainConfig, train_segmenter

    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (8, 32, 48, 3), dtype=np.uint8)
    labels = rng.integers(0, 3, (8, 32, 48), dtype=np.uint8)
    cfg = SegTrainConfig(steps=80, batch=2, crop=(32, 48), val_every=20, val_images=2)
    resume = (folder / "state.pt").exists()
    train_segmenter(cfg, (images, labels), (images[:2], labels[:2]), folder, resume=resume)


def _run_child(folder: Path, model: str, kill_after: float | None, signum: int) -> tuple[int, float]:
    """Start the child; with ``kill_after`` send ``signum`` that many seconds after the
    child reported it is training. Returns its exit code and when the signal went."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "intentnav.benchmarks.faults", str(folder), model],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    sent = float("nan")
    if kill_after is not None:
        t0 = time.perf_counter()
        ready = folder / MARKER  # written when the run claims its folder
        while not ready.exists() and proc.poll() is None and time.perf_counter() - t0 < 120:
            time.sleep(0.01)
        time.sleep(kill_after)
        sent = time.perf_counter() - t0
        if proc.poll() is None:
            proc.send_signal(signum)
    return proc.wait(timeout=600), sent


TIMES = {"train_wall_s", "train_cpu_s"}  # checkpoint entries that say how long a run took


def compare(a: Path, b: Path) -> list[str]:
    """Names of the checkpoint entries that differ between two checkpoints (empty: identical);
    the wall and CPU time a run spent are not compared, nor the digest that covers them."""
    import torch

    x = load_checkpoint_file(a)
    y = load_checkpoint_file(b)

    def same(u: Any, v: Any) -> bool:
        if isinstance(u, torch.Tensor):
            return isinstance(v, torch.Tensor) and u.shape == v.shape and bool(torch.equal(u, v))
        if isinstance(u, dict):  # the time a run spent is no part of its result
            keys = set(u) - TIMES
            return isinstance(v, dict) and keys == set(v) - TIMES and all(same(u[k], v[k]) for k in keys)
        if isinstance(u, list | tuple):
            return isinstance(v, list | tuple) and len(u) == len(v) and all(map(same, u, v))
        return bool(u == v)

    return sorted(k for k in x if k not in TIMES and not same(x[k], y.get(k)))


def kill_and_resume(work: Path, signal_name: str, points: int, seed: int = 0, model: str = "gan") -> dict[str, Any]:
    """``points`` runs of: start, ``signal_name`` after a random delay, resume to the end;
    each compared with one uninterrupted reference run (the final checkpoint and state)."""

    rng = np.random.default_rng(seed)
    state = MODELS[model]
    ref = work / f"{model}_reference"
    if not (ref / state).exists():
        _run_child(ref, model, None, 0)
    cases: list[dict[str, Any]] = []
    for i in range(points):
        folder = work / f"{model}_{signal_name}_{i}"
        remove_owned(folder)  # a rerun's point starts afresh, not from the last run's finished one
        delay = float(rng.uniform(0.0, 2.5 if model == "gan" else 2.0))
        code, sent = _run_child(folder, model, delay, SIGNALS[signal_name])
        resumed_from = None
        if (folder / state).exists():
            resumed_from = int(load_checkpoint_file(folder / state)["step"])
        code2, _ = _run_child(folder, model, None, 0)
        diff = []
        for name in (state, "best.pt", "last.pt"):
            if code2 != 0 or not (folder / name).exists():
                diff = ["resume failed"]
                break
            diff += [f"{name}:{k}" for k in compare(ref / name, folder / name)]
        cases.append(
            {"delay_s": delay, "exit": code, "resumed_from_step": resumed_from, "identical": not diff, "differ": diff}
        )
    identical = sum(c["identical"] for c in cases)
    return {"model": model, "signal": signal_name, "points": points, "identical": identical, "cases": cases}


def run(results: Path, runs: Path, points: int = 10) -> dict[str, Any]:
    """Kill-and-resume at ``points`` random moments per signal; writes faults.{json,md}."""
    work = Path(runs) / "faults"
    out = {
        f"{model} {name}": kill_and_resume(work, name, points, seed=i, model=model)
        for model in MODELS
        for i, name in enumerate(SIGNALS)
    }
    lines = [
        "# Faults: kill and resume",
        "",
        f"A small GAN run (160 steps, checkpoint every 40) and a small segmenter run (80 steps, state "
        f"saved every 20) stopped by each signal at {points} random moments, then resumed to the end, "
        "compared with one uninterrupted run of the same seed (weights, optimiser states, schedule, RNG, "
        "batch order, history; the last and best checkpoints). None: stopped before anything was saved, "
        "so the resume started afresh. Generated by `intentnav benchmark faults`.",
        "",
        "| run | signal | bit-identical | resumed from steps |",
        "|---|---|---|---|",
    ]
    for r in out.values():
        steps = ", ".join(str(c["resumed_from_step"]) for c in r["cases"])
        lines.append(f"| {r['model']} | {r['signal']} | {r['identical']}/{r['points']} | {steps} |")
    write_table(results, "faults", out, "\n".join(lines) + "\n", reliability=True)
    print("\n".join(lines))
    return out


if __name__ == "__main__":
    child(Path(sys.argv[1]), sys.argv[2])
