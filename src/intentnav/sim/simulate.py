"""``intentnav simulate``: several recorded drives, one bag per process."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from intentnav.io import claim_folder
from intentnav.process import map_with_progress, report_progress
from intentnav.sim.recorder import RecordConfig, record_bag


def _record(job: tuple[str, RecordConfig, int]) -> dict[str, Any]:
    from intentnav.sim.world import build_world

    path, cfg, seed = job
    return record_bag(path, cfg, seed, build_world(cfg.world), progress=report_progress)


def bag_name(i: int, cfg: RecordConfig) -> str:
    return f"drive_{i:02d}" + (".bag" if cfg.storage == "ros1" else "")


def simulate(
    out: str | Path,
    bags: int,
    cfg: RecordConfig,
    seed: int = 0,
    jobs: int | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Record ``bags`` drives into ``out`` (rider seeds seed * 100 + i; one shared world).

    Existing bags are kept unless ``force``. ``out`` must be new, empty or an earlier
    ``simulate`` output. Returns a summary of what is on disk.
    """

    out = claim_folder(out, "bag")
    paths = [out / bag_name(i, cfg) for i in range(bags)]
    todo = [(str(p), cfg, seed * 100 + i) for i, p in enumerate(paths) if force or not p.exists()]
    per_bag = int(round(cfg.minutes * 60 * cfg.image_rate))
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo) or 1))
    w0 = time.perf_counter()
    if todo:
        map_with_progress(_record, todo, jobs, per_bag * len(todo), f"simulate {len(todo)} bags", "frame")

    def size(p: Path) -> int:
        return p.stat().st_size if p.is_file() else sum(q.stat().st_size for q in p.rglob("*"))

    return {
        "bags": [str(p) for p in paths],
        "minutes": bags * cfg.minutes,
        "images": bags * per_bag,
        "bytes": sum(size(p) for p in paths),
        "wall_s": time.perf_counter() - w0,
    }
