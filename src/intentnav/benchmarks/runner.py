"""What every benchmark suite shares: pieces run in their own processes, per-piece result
files merged into one table, Markdown + JSON output, statistics and timing."""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.io import write_json, write_text
from intentnav.process import map_isolated, progress_bar, show_progress

Job = dict[str, Any]


def one_thread() -> None:
    """One torch thread per process (two ran 10x slower under load on the 2-core machines)."""
    import torch

    torch.set_num_threads(1)


def piece_path(results: Path, suite: str, name: str) -> Path:
    """The result file of one piece of a suite: ``<results>/<suite>/runs/<name>.json``."""
    return Path(results) / suite / "runs" / f"{name}.json"


def run_pieces(
    worker: Callable[[Job], dict[str, Any]],
    jobs: list[Job],
    processes: int,
    desc: str,
    label: Callable[[dict[str, Any]], str],
) -> list[dict[str, Any]]:
    """Run ``worker`` on every job, each in a fresh process (so its peak memory is its own),
    ``processes`` at a time; returns the records in completion order."""

    if not jobs:
        return []
    done = []
    # Runs counted in fractions: workers call ``report_fraction``.
    fmt = "{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total} runs [{elapsed}<{remaining}]"
    with progress_bar(len(jobs), desc, bar_format=fmt) as bar:
        for rec in map_isolated(worker, jobs, processes, progress=lambda n, r: show_progress(bar, n, r)):
            bar.write(f"{label(rec)} done")
            done.append(rec)
    return done


def load_pieces(folder: Path) -> list[dict[str, Any]]:
    """Every piece record in ``folder``, in file-name order."""
    return [json.loads(p.read_text()) for p in sorted(Path(folder).glob("*.json"))]


def by_scene(records: list[dict[str, Any]], scenes: tuple[str, ...]) -> dict[str, list[dict[str, Any]]]:
    """Records grouped by their ``scene`` in the order of ``scenes`` (scenes with records)."""
    grouped = {scene: [r for r in records if r["scene"] == scene] for scene in scenes}
    return {scene: rs for scene, rs in grouped.items() if rs}


def stats(values: list[float]) -> dict[str, float]:
    return {
        "mean": float(np.mean(values)),
        "std": float(np.std(values)),
        "min": float(np.min(values)),
        "max": float(np.max(values)),
        "n": len(values),
    }


def fmt(stat: dict[str, float]) -> str:
    """``mean ± std`` over several values, the value alone for one."""
    return f"{stat['mean']:.3f} ± {stat['std']:.3f}" if stat["n"] > 1 else f"{stat['mean']:.3f}"


def write_table(
    results: Path, name: str, table: dict[str, Any], markdown: str | None = None, reliability: bool = False
) -> None:
    """``<results>/<name>.json`` and, given, ``<results>/<name>.md``; with ``reliability`` (a
    fault, fuzz or soak suite) also the README's Reliability block, when ``results`` is the
    committed ``benchmarks/results`` (runs elsewhere, e.g. the tests', leave the README alone)."""
    write_json(table, Path(results) / f"{name}.json")
    if markdown is not None:
        write_text(markdown, Path(results) / f"{name}.md")
    if reliability and Path(results).resolve() == Path("benchmarks/results").resolve():
        update_reliability(results)


def median_ms(fn: Callable[[], Any], repeats: int) -> float:
    """Median wall milliseconds of ``fn()`` over ``repeats`` calls, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def update_reliability(results: Path, readme: Path = Path("README.md")) -> None:
    """Regenerate the README's "Reliability" block from the fault and fuzz results on disk."""
    import json

    from intentnav.io import replace_block

    results = Path(results)
    lines = ["Measured by `intentnav benchmark faults`, `fuzz` and `soak` (`benchmarks/results/`); not typed."]
    faults = results / "faults.json"
    if faults.is_file():
        f = json.loads(faults.read_text())
        parts = ", ".join(f"{name}: {r['identical']}/{r['points']}" for name, r in f.items())
        lines.append(
            f"- **Interrupted training resumes bit-identically**: a run killed at random moments and resumed "
            f"ended identical to an uninterrupted one (weights, optimiser states, RNG, history): {parts}."
        )
    fuzz = results / "fuzz.json"
    if fuzz.is_file():
        from intentnav.benchmarks.hostile import KINDS as FILE_KINDS

        z = json.loads(fuzz.read_text())
        inputs = {k: r for k, r in z.items() if k not in FILE_KINDS}
        files = {k: r for k, r in z.items() if k in FILE_KINDS}
        if inputs:
            total = sum(r["cases"] for r in inputs.values())
            kinds = ", ".join(f"{k} {r['cases']}" for k, r in inputs.items())
            lines.append(
                f"- **Bad input gets one clear line**: {total} generated inputs ({kinds}); every one either "
                "worked with finite, in-range outputs or was refused with intentnav's own one-line error; "
                "no other exception, hang or NaN."
            )
        if files:
            total = sum(r["cases"] for r in files.values())
            kinds = ", ".join(f"{k.replace('_', ' ')} {r['cases']}" for k, r in files.items())
            calls = sum(sum(r.get("loader_calls", {}).values()) for r in files.values())
            lines.append(
                f"- **Files are data, never code**: {total} generated hostile files ({kinds}: pickles whose "
                "loading would run code, in bare files, torch archives and real checkpoints with their digest "
                "recomputed; truncated and flipped bytes, zip bombs, absurd header sizes, nested data, symlinks "
                f"to devices and FIFOs) through every loader of their kind ({calls} loads): "
                f"{sum(r.get('payloads_run', 0) for r in files.values())} payloads ran, and each load worked or "
                "was refused with one line."
            )
    soak = results / "soak.json"
    if soak.is_file():
        k = json.loads(soak.read_text())
        first, last = k["per_minute"][0], k["per_minute"][-1]
        p99 = np.array([m["p99_ms"] for m in k["per_minute"]])
        trend = 100 * np.polyfit(np.arange(len(p99)), p99, 1)[0] * (len(p99) - 1) / p99.mean()
        lines.append(
            f"- **Load held**: `estimate` on test-bag images (segmentation included) at {k['rate_hz']:g} Hz for "
            f"{k['minutes']} minutes, one thread: p50 / p99 latency {first['p50_ms']:.1f} / {first['p99_ms']:.1f} ms "
            f"in the first minute, {last['p50_ms']:.1f} / {last['p99_ms']:.1f} ms in the last (p99 drift "
            f"{k['p99_drift_pct']:+.1f} %, least-squares trend over the run {trend:+.1f} %, per-minute p99 "
            f"{p99.min():.0f}-{p99.max():.0f} ms); resident memory {k['rss_growth_pct']:+.2f} % from the first minute "
            f"to the last; {k['repeated_inputs']} repeated inputs gave {k['repeated_mismatches']} different outputs."
        )
    lines += [
        "- **What is trusted, and what is not**: every file a command reads is data. Checkpoints and segmenter "
        "weights carry a SHA-256 of their bytes in a header, checked before anything is parsed, and are read "
        "by torch with `weights_only=True` (plain data and tensors only); weights that are non-finite or "
        "beyond 1e6 are refused. Arrays are read without pickles, their headers checked against the file's "
        "size. Older checkpoints are refused with one line naming `intentnav checkpoint upgrade`, which "
        "converts them without running anything. Configs have memory and compute bounds (20 M parameters, "
        "2e11 multiply-adds a step). The Python packages you install are trusted; nothing is downloaded.",
        "- **Nothing of yours is touched**: every folder intentnav writes holds a manifest, `.intentnav`, "
        "naming each file it wrote (path, size, time, SHA-256). A command replaces or empties only bags, "
        "caches, run folders, segment outputs, segmenter runs, `reproduce` outputs and published reports, "
        "and only the files their manifest names that are unchanged since; a folder holding anything else "
        "(your notes, an edited file, a symlink) stops the command before any work with one line naming the "
        "files. Nothing is recognised by its name, a marker that is not a manifest grants nothing, and "
        "temporaries are removed only when a manifest names them and their writer has died. A single output "
        "file (`--json`, `predict --out`, `--video`) that exists and was not written by intentnav is refused "
        "unless you pass `--force`. A folder being written is locked: a second command gets one line.",
    ]
    replace_block(readme, "reliability", "\n".join(lines))
