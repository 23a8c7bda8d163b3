"""``intentnav benchmark fuzz``: generated inputs for every public entry point, each of which
must either work, giving finite, in-range outputs, or raise the project's own error
(``IntentNavError``) with a one-line message. Anything else (another exception, a NaN, an
out-of-range value, a multi-line message) is a failure. Writes ``<results>/fuzz.{json,md}``.

The same properties run in the tests with a few hundred cases each (``tests/test_fuzz.py``);
the benchmark runs ``cases`` (default 10 000) per input kind. Needs the ``[test]`` extra
(hypothesis).
"""

from __future__ import annotations

import os
import re
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.benchmarks.contract import Outcome, finite, outcome, small_bag
from intentnav.benchmarks.fuzz_inputs import bag_bytes, config_classes, strategies


# -- the properties ------------------------------------------------------------------------
class Cases:
    """One method per input kind; each takes generated raw inputs and checks the contract.
    ``cli``: the command line's ``main`` (the CLI sits above the benchmarks, so it passes
    itself in)."""

    def __init__(self, cli: Callable[[list[str]], int] | None = None) -> None:
        self.main = cli
        import torch

        from intentnav.estimator import IntentEstimator
        from intentnav.fusion.rejection import FusionConfig
        from intentnav.geometry.camera import Camera, look_at
        from intentnav.model.config import GanConfig
        from intentnav.model.generator import Generator
        from intentnav.scene.segmenters import OracleSegmenter

        torch.manual_seed(0)
        self.generator = Generator(GanConfig()).eval()
        fusion = FusionConfig(k=4, max_proposals=64)
        self.estimator = IntentEstimator(self.generator, OracleSegmenter(), fusion=fusion)
        K = np.array([[40.0, 0, 32], [0, 40, 24], [0, 0, 1]])
        self.cam = Camera.from_matrices(K, *look_at([0.0, 0.0, 1.2], 0.0, 0.3), 64, 48)
        self.K = K
        self._stream: Any = None

    def trajectory(self, past: np.ndarray, seed: Any, k: Any) -> Outcome:
        from intentnav.model.motion import sample_futures

        def run() -> None:
            out = sample_futures(self.generator, past, k, seed=seed)
            finite(out, "samples")

        return outcome(run)

    def camera(self, K: np.ndarray, yaw: float, pitch: float, t: np.ndarray, size: tuple[int, int]) -> Outcome:
        from intentnav.geometry.camera import Camera, look_at

        def run() -> None:
            R, _ = look_at([0.0, 0.0, 1.0], yaw, pitch)
            cam = Camera.from_matrices(K, R, t, *size)
            pts = cam.reference_point() + np.random.default_rng(0).uniform(-20, 20, (50, 2))
            pix, _, vis = cam.project(pts)
            finite(pix[vis], "visible pixels", -0.5, max(size) + 0.5)

        return outcome(run)

    def _estimate(self, past: Any, image: Any, trav: Any, seed: Any) -> None:
        e = self.estimator.estimate(past, image, self.cam, traversability=trav, seed=seed)
        finite(e.trajectories, "trajectories")
        finite(e.likelihood, "likelihood", 0.0, 1.0)
        finite(e.acceptance_rate, "acceptance rate", 0.0, 1.0)

    def batch(self, past: Any, maps: Any, cameras: str, map_index: Any, seed: Any) -> Outcome:
        """``estimate_batch`` with cameras given right or wrong (``cameras`` names how)."""
        n = len(past) if isinstance(past, np.ndarray) and past.ndim == 3 else 1
        cams: Any = {
            "list": [self.cam] * n,
            "tuple": (self.cam,) * n,
            "short": [self.cam] * max(0, n - 1),
            "none": [None] * n,
            "array": np.zeros((n, 3, 3)),
            "single": self.cam,
        }[cameras]

        def run() -> None:
            r = self.estimator.estimate_batch(past, maps, cams, map_index=map_index, seed=seed)
            finite(r.samples, "samples")

        return outcome(run)

    def estimate(self, past: np.ndarray, trav: Any, seed: Any) -> Outcome:
        return outcome(lambda: self._estimate(past, None, trav, seed))

    def image(self, image: np.ndarray) -> Outcome:
        past = np.cumsum(np.full((8, 2), 0.3), axis=0)
        return outcome(lambda: self._estimate(past, image, None, 0))

    def map(self, trav: Any) -> Outcome:
        from intentnav import checks

        def run() -> None:
            m = checks.traversability(trav)
            scale = 255.0 if m.dtype == np.uint8 else 1.0
            finite(m / scale, "map", 0.0, 1.0)

        return outcome(run)

    def segmenter_output(self, probs: np.ndarray, shape: tuple[int, int]) -> Outcome:
        from intentnav.labels import CITYSCAPES
        from intentnav.scene.segmenters import check_probs
        from intentnav.scene.traversability import traversability_map

        def run() -> None:
            p = check_probs(probs, CITYSCAPES, shape)
            finite(traversability_map(p, [0, 1]), "traversability", 0.0, 1.0)

        return outcome(run)

    def config(self, name: str, kwargs: dict[str, Any]) -> Outcome:
        cls = config_classes()[name]

        def run() -> None:
            try:
                cls(**kwargs)
            except TypeError as exc:  # an unknown keyword: not reachable from the CLI
                raise AssertionError("generated an unknown field") from exc

        return outcome(run)

    def cli(self, argv: list[str], folder: Path) -> Outcome:
        """A command line whose inputs do not exist (so no long work can start): it must end
        with status 2 and one line ``intentnav: error: ...``, whatever its options."""
        import contextlib
        import io

        if self.main is None:
            raise ValueError("the cli kind needs the command line's main")
        main = self.main
        err = io.StringIO()
        cwd = os.getcwd()
        os.chdir(folder)
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                try:
                    code = main(argv)
                except SystemExit as exc:  # argparse's own errors
                    code = exc.code if isinstance(exc.code, int) else 2
        finally:
            os.chdir(cwd)
        bar = re.compile(r"\d+%\|")  # tqdm's progress lines
        lines = [line for line in err.getvalue().splitlines() if line.strip() and not bar.search(line)]
        if code != 2 or not lines or not lines[-1].startswith("intentnav: error:") or "Traceback" in err.getvalue():
            raise AssertionError(f"{argv}: exit {code}, stderr {err.getvalue()[-500:]!r}")
        return "refused"

    def stream(self, events: list[tuple[Any, ...]]) -> Outcome:
        """A sequence of odometry, camera_info, frames and estimate requests, valid or not:
        every input is taken or dropped (never raises) and every ready estimate is finite."""
        from intentnav.geometry.camera import mount_matrix
        from intentnav.online.stream import IntentStream

        if self._stream is None:
            self._stream = IntentStream(self.estimator, mount_matrix(0.3, 0, 1.2, 0, 0.3, 0), threaded=False)
        s = self._stream
        for ev in events:
            if ev[0] == "pose":
                s.add_pose(ev[1], ev[2], ev[3])
            elif ev[0] == "info":
                s.set_camera_info(ev[1], ev[2], ev[3])
            elif ev[0] == "image":
                s.add_image(ev[1], ev[2])
            else:
                out = s.estimate()
                if out.ready:
                    finite(out.trajectories, "stream trajectories")
                    finite(out.likelihood, "stream likelihood", 0.0, 1.0)
                elif not out.reason or "\n" in out.reason:
                    raise AssertionError(f"not ready without a one-line reason: {out.reason!r}")
        return "ok"

    def safety(self, traj: Any, polygon: Any, points: Any, horizon: Any) -> Outcome:
        from intentnav.online.safety import heading_distribution, probability_enters, probability_near

        def run() -> None:
            cur = np.zeros(2)
            finite(probability_enters(traj, cur, [polygon], horizon), "P(enter)", 0.0, 1.0)
            finite(probability_near(traj, cur, points, 1.0, horizon), "P(near)", 0.0, 1.0)
            h = heading_distribution(traj, cur, float(np.ravel(horizon)[0]) if np.size(horizon) else 1.0)
            finite(h.probability, "heading probabilities", 0.0, 1.0)

        return outcome(run)

    def bag(self, data: bytes, folder: Path) -> Outcome:
        from intentnav.data.bags.read import read_bag

        path = folder / "fuzz.bag"
        path.write_bytes(data)
        return outcome(lambda: read_bag(path))


CommandLine = tuple[Callable[[list[str]], int], Callable[[], Any]]  # main, build_parser


def run_kind(kind: str, cases: int, folder: Path, seed: int = 0, cli: CommandLine | None = None) -> dict[str, Any]:
    """``cases`` generated inputs of one kind through its property; returns the counts.
    ``cli``: the command line's (main, build_parser), for the ``cli`` kind."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import seed as hseed

    from intentnav.benchmarks import hostile

    if kind == "cli" and cli is None:
        raise ValueError("the cli kind needs the command line's main and parser")
    counts: Counter[str] = Counter()
    if kind in hostile.KINDS:  # files: every loader of the kind on each generated file
        files = hostile.HostileCases(folder)
        file_strategy = hostile.strategies(files)[kind]
        return _run(kind, cases, seed, file_strategy, lambda args: getattr(files, kind)(*args), counts)
    target = Cases(cli[0] if cli else None)
    strategy = bag_bytes(small_bag(folder)) if kind == "bag" else strategies(cli[1]() if cli else None)[kind]

    @hseed(seed)
    @settings(
        max_examples=cases,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
        derandomize=False,
    )
    @given(strategy)
    def prop(args: Any) -> None:
        if kind == "bag":
            counts[target.bag(args, folder)] += 1
        elif kind == "cli":
            counts[target.cli(args[0], folder)] += 1
        else:
            counts[getattr(target, kind)(*args)] += 1

    t0 = time.perf_counter()
    prop()
    return {"kind": kind, "cases": sum(counts.values()), **counts, "wall_s": time.perf_counter() - t0}


def _run(
    kind: str, cases: int, seed: int, strategy: Any, check: Callable[[Any], list[str]], counts: Counter[str]
) -> dict[str, Any]:
    """``cases`` inputs of a file kind: each one's loaders' outcomes, and the loader calls."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import seed as hseed

    calls: Counter[str] = Counter()

    @hseed(seed)
    @settings(max_examples=cases, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(strategy)
    def prop(args: Any) -> None:
        outs = check(args)
        calls.update(outs)
        counts["ok" if all(o == "ok" for o in outs) else "refused"] += 1

    t0 = time.perf_counter()
    prop()
    return {
        "kind": kind,
        "cases": sum(counts.values()),
        **counts,
        "loader_calls": dict(calls),
        "payloads_run": 0,  # any would have stopped the run
        "wall_s": time.perf_counter() - t0,
    }


KINDS = (
    "checkpoint",
    "segmenter_weights",
    "cache",
    "json_record",
    "onnx",
    "trajectory",
    "camera",
    "estimate",
    "batch",
    "image",
    "map",
    "segmenter_output",
    "config",
    "cli",
    "bag",
    "stream",
    "safety",
)


def run(
    results: Path, runs: Path, cases: int = 10_000, kinds: tuple[str, ...] = KINDS, cli: CommandLine | None = None
) -> dict[str, Any]:
    """``kinds`` with ``cases`` inputs each (merged with the other kinds' earlier results);
    any failure stops with hypothesis's minimal example. ``cli``: (main, build_parser)."""
    import json

    from intentnav.benchmarks.runner import write_table

    folder = Path(runs) / "fuzz"
    folder.mkdir(parents=True, exist_ok=True)
    earlier = Path(results) / "fuzz.json"
    out = json.loads(earlier.read_text()) if earlier.is_file() and set(kinds) != set(KINDS) else {}
    out.update({kind: run_kind(kind, cases, folder, cli=cli) for kind in kinds})
    out = {kind: out[kind] for kind in KINDS if kind in out}
    lines = [
        "# Fuzzing: every bad input gets the project's own one-line error",
        "",
        f"{cases} generated cases per input kind (hypothesis); each either worked with finite, in-range "
        "outputs or was refused with an `IntentNavError` of one line. No other exception, hang, NaN or "
        "out-of-range output occurred (one would have stopped the run). File kinds (checkpoint, segmenter weights, "
        "cache, JSON record, ONNX) hand each generated file to every loader of the kind: a case worked when "
        "every loader did; the loads column counts each loader's outcome; a payload that ran would have "
        "stopped the run. Generated by `intentnav benchmark fuzz`.",
        "",
        "| input kind | cases | worked | refused | loads worked / refused | payloads run | wall (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind, r in out.items():
        calls = r.get("loader_calls")
        loads = f"{calls.get('ok', 0)} / {calls.get('refused', 0)}" if calls else ""
        ran = str(r.get("payloads_run", "")) if calls else ""
        counts = f"{r['cases']} | {r.get('ok', 0)} | {r.get('refused', 0)}"
        lines.append(f"| {kind} | {counts} | {loads} | {ran} | {r['wall_s']:.0f} |")
    write_table(results, "fuzz", out, "\n".join(lines) + "\n", reliability=True)
    print("\n".join(lines))
    return out
