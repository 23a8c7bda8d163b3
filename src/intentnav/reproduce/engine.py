"""The cached-stage engine: each stage runs in ``<out>/<stage>/`` and records a ``stage.json``
fingerprint of its inputs; an unchanged stage is reused, a changed one redone from clean, an
interrupted one resumed from what it left."""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from intentnav.errors import ConfigError, IntentNavError
from intentnav.io import claim_folder, remove_owned, write_json

if TYPE_CHECKING:
    pass
from intentnav.layout import ReproduceLayout
from intentnav.reproduce.config import ReproduceConfig
from intentnav.reproduce.workers import fmt_seconds


def fingerprint(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


@dataclass
class Stage:
    name: str
    inputs: dict[str, Any]
    outputs: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    cached: bool = False
    resumed: bool = False  # it continued an interrupted attempt: wall_s misses that attempt's time


class Engine:
    def __init__(self, cfg: ReproduceConfig, force: bool = False, log: Callable[[str], None] = print) -> None:
        self.cfg, self.force, self.log = cfg, force, log
        self.out = Path(cfg.out)
        self.layout = ReproduceLayout(self.out)
        self.stages: list[Stage] = []
        self.total = 8

    # -- bookkeeping ---------------------------------------------------------------------
    def _preflight(self) -> None:
        claim_folder(self.out, "reproduce output")
        need = 0.2e9 if self.cfg.quick else 1.5e9
        free = shutil.disk_usage(self.out).free
        if free < need:
            raise ConfigError(f"{self.out}: {free / 1e9:.1f} GB free, the run needs about {need / 1e9:.1f} GB")

    def _run(
        self,
        name: str,
        inputs: dict[str, Any],
        fn: Callable[[Path], dict[str, Any]],
        valid: Callable[[Path], bool] = lambda p: True,
    ) -> Stage:
        folder = self.layout.stage(name)
        marker = self.layout.stage_record(name)
        fp = fingerprint(inputs)
        n = len(self.stages) + 1
        stage = Stage(name, inputs)
        if not self.force and marker.exists():
            try:
                done = json.loads(marker.read_text())
                if done["fingerprint"] == fp and valid(folder):
                    stage.outputs, stage.wall_s, stage.cached = done["outputs"], done["wall_s"], True
                    stage.resumed = bool(done.get("resumed", False))
                    self.log(f"[{n}/{self.total}] {name}: unchanged, reused ({folder})")
                    self.stages.append(stage)
                    return stage
            except (OSError, ValueError, KeyError, TypeError, RecursionError, IntentNavError):
                pass  # a corrupt or stale marker: redo the stage
            self.log(f"[{n}/{self.total}] {name}: inputs changed or cache invalid, redoing")
        self.log(f"[{n}/{self.total}] {name}: running")
        if self.force or marker.exists():
            # Forced, or finished with other inputs: start clean (a stage folder of the owned
            # output folder). Without a marker the stage was interrupted, and what it left
            # (e.g. the GAN's last.pt) lets it resume.
            remove_owned(folder, "reproduce stage")
        stage.resumed = folder.is_dir() and any(folder.iterdir())
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        stage.outputs = fn(folder)
        stage.wall_s = time.perf_counter() - t0
        write_json(
            {
                "fingerprint": fp,
                "inputs": inputs,
                "outputs": stage.outputs,
                "wall_s": stage.wall_s,
                "resumed": stage.resumed,
            },
            marker,
        )
        self.log(f"[{n}/{self.total}] {name}: done in {fmt_seconds(stage.wall_s)}")
        self.stages.append(stage)
        return stage

    # -- stages --------------------------------------------------------------------------
