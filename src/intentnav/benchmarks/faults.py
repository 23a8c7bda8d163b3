"""``intentnav benchmark faults``: training interrupted by SIGINT, SIGTERM or SIGKILL at random
moments and resumed must end bit-identical to an uninterrupted run with the same seed
(weights, optimiser states, RNG stream, batch order, validation history). Writes
``<results>/faults.{json,md}``; the tests run a small version of the same check.

The child run is ``python -m intentnav.benchmarks.faults <folder>``: a small GAN on synthetic
random-walk windows, resumed from ``<folder>/last.pt`` when there is one.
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

from intentnav.benchmarks.runner import update_reliability, write_table

SIGNALS = {"SIGINT": signal.SIGINT, "SIGTERM": signal.SIGTERM, "SIGKILL": signal.SIGKILL}


def _config() -> Any:
    from intentnav.model.config import GanConfig

    return GanConfig(batch_size=32, k=4, steps=160, val_every=40, val_windows=64, seed=3)


def _windows(n: int, seed: int) -> Any:
    from intentnav.data.windows import WindowSet

    rng = np.random.default_rng(seed)
    steps = np.cumsum(rng.normal(0.4, 0.15, (n, 16, 2)), axis=1)
    return WindowSet(steps[:, :8], steps[:, 8:], np.arange(n), 0.5, f"walks{seed}")


def child(folder: Path) -> None:
    """One (possibly resumed) training run into ``folder``."""
    import torch

    from intentnav.model.training import train_run

    torch.set_num_threads(1)
    train_run(_config(), _windows(400, 0), _windows(100, 1), folder, mode="auto")


def _run_child(folder: Path, kill_after: float | None, signum: int) -> tuple[int, float]:
    """Start the child; with ``kill_after`` send ``signum`` that many seconds after the
    child reported it is training. Returns its exit code and when the signal went."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "intentnav.benchmarks.faults", str(folder)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    sent = float("nan")
    if kill_after is not None:
        t0 = time.perf_counter()
        ready = folder / "config.json"  # written when training starts
        while not ready.exists() and proc.poll() is None and time.perf_counter() - t0 < 120:
            time.sleep(0.01)
        time.sleep(kill_after)
        sent = time.perf_counter() - t0
        if proc.poll() is None:
            proc.send_signal(signum)
    return proc.wait(timeout=600), sent


def compare(a: Path, b: Path) -> list[str]:
    """Names of the checkpoint entries that differ between two last.pt (empty: identical)."""
    import torch

    x = torch.load(a, map_location="cpu", weights_only=False)
    y = torch.load(b, map_location="cpu", weights_only=False)

    def same(u: Any, v: Any) -> bool:
        if isinstance(u, torch.Tensor):
            return isinstance(v, torch.Tensor) and u.shape == v.shape and bool(torch.equal(u, v))
        if isinstance(u, dict):
            return isinstance(v, dict) and u.keys() == v.keys() and all(same(u[k], v[k]) for k in u)
        if isinstance(u, list | tuple):
            return isinstance(v, list | tuple) and len(u) == len(v) and all(map(same, u, v))
        return bool(u == v)

    return sorted(k for k in x if not same(x[k], y.get(k)))


def kill_and_resume(work: Path, signal_name: str, points: int, seed: int = 0) -> dict[str, Any]:
    """``points`` runs of: start, ``signal_name`` after a random delay, resume to the end;
    each compared with one uninterrupted reference run."""
    rng = np.random.default_rng(seed)
    ref = work / "reference"
    if not (ref / "last.pt").exists():
        _run_child(ref, None, 0)
    cases = []
    for i in range(points):
        folder = work / f"{signal_name}_{i}"
        delay = float(rng.uniform(0.0, 2.5))
        code, sent = _run_child(folder, delay, SIGNALS[signal_name])
        resumed_from = None
        if (folder / "last.pt").exists():
            import torch

            resumed_from = int(torch.load(folder / "last.pt", weights_only=False)["step"])
        code2, _ = _run_child(folder, None, 0)
        diff = compare(ref / "last.pt", folder / "last.pt") if code2 == 0 else ["resume failed"]
        cases.append(
            {"delay_s": delay, "exit": code, "resumed_from_step": resumed_from, "identical": not diff, "differ": diff}
        )
    return {"signal": signal_name, "points": points, "identical": sum(c["identical"] for c in cases), "cases": cases}


def run(results: Path, runs: Path, points: int = 10) -> dict[str, Any]:
    """Kill-and-resume at ``points`` random moments per signal; writes faults.{json,md}."""
    work = Path(runs) / "faults"
    out = {name: kill_and_resume(work, name, points, seed=i) for i, name in enumerate(SIGNALS)}
    lines = [
        "# Faults: kill and resume",
        "",
        f"A small GAN run (160 steps, checkpoint every 40) stopped by each signal at {points} random "
        "moments, then resumed to the end, compared with one uninterrupted run of the same seed "
        "(weights, optimiser states, RNG, batch order, history). Generated by `intentnav benchmark faults`.",
        "",
        "| signal | bit-identical | resumed from steps |",
        "|---|---|---|",
    ]
    for name, r in out.items():
        steps = ", ".join(str(c["resumed_from_step"]) for c in r["cases"])
        lines.append(f"| {name} | {r['identical']}/{r['points']} | {steps} |")
    write_table(results, "faults", out, "\n".join(lines) + "\n")
    update_reliability(results)
    print("\n".join(lines))
    return out


if __name__ == "__main__":
    child(Path(sys.argv[1]))
