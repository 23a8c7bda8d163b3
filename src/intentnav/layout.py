"""Every output path that more than one module agrees on, named once: what ``intentnav
segment`` writes and the dataset adapter reads back, and the folders of an ``intentnav
reproduce`` run that its stages, the evaluation, the ablation, the report and the benchmarks
read. No other module spells these names (``tests/test_layers.py`` checks).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any


# -- segment outputs -------------------------------------------------------------------------
def segment_maps(folder: Path, split: str) -> Path:
    """(I, H, W) uint8 P(traversable) x 255 of each image of ``split``."""
    return Path(folder) / f"trav_{split}.npy"


def segment_free_rows(folder: Path, split: str) -> Path:
    """(I, W) float32 free-space boundary rows of each image of ``split``."""
    return Path(folder) / f"free_{split}.npy"


def segment_record(folder: Path) -> Path:
    """segment.json: per split, the segmenter and the class sets it was run with."""
    return Path(folder) / "segment.json"


def segment_chunk(folder: Path, split: str, index: int) -> Path:
    """One chunk of an unfinished split (an interrupted run resumes from the chunks)."""
    return Path(folder) / f".chunk_{split}_{index:05d}.npz"


def default_segmentation(cache: Path, backend: str = "builtin") -> Path:
    """Where ``intentnav segment`` writes a cache's maps by default."""
    return Path(cache) / f"segment_{backend}"


# -- a reproduce run ---------------------------------------------------------------------------
STAGE_RECORD = "stage.json"  # in every stage's folder
RESULTS = "results.json"  # the evaluation's results, in its stage and in a published report


@dataclass(frozen=True)
class ReproduceLayout:
    """The folders and files of an ``intentnav reproduce`` output folder ``out``."""

    out: Path

    def stage(self, name: str) -> Path:
        """The folder of one stage (simulate, dataset, train, segmenter, segment, evaluate,
        ablation, report)."""
        return Path(self.out) / name

    def stage_record(self, name: str) -> Path:
        """The stage's ``stage.json``: its inputs' fingerprint and its outputs."""
        return self.stage(name) / STAGE_RECORD

    def stage_outputs(self, name: str) -> dict[str, Any]:
        """What a finished stage recorded as its outputs."""
        outputs: dict[str, Any] = json.loads(self.stage_record(name).read_text())["outputs"]
        return outputs

    def stage_inputs(self, name: str) -> dict[str, Any]:
        """What a finished stage recorded as its inputs."""
        inputs: dict[str, Any] = json.loads(self.stage_record(name).read_text())["inputs"]
        return inputs

    @property
    def bags(self) -> Path:
        return self.stage("simulate") / "bags"

    @property
    def cache(self) -> Path:
        return self.stage("dataset") / "cache"

    def run(self, kind: str, seed: int) -> Path:
        """The training run of model ``kind`` (gan, flow) with ``seed``."""
        return self.stage("train") / kind / f"seed{seed}"

    def checkpoint(self, kind: str, seed: int) -> Path:
        """Its best-validation checkpoint."""
        return self.run(kind, seed) / "best.pt"

    def segmenter_weights(self) -> Path:
        """The segmentation weights the run used: the shipped ones (an absolute path) or its own
        trained ones (recorded relative to ``out``)."""
        return Path(self.out) / str(self.stage_outputs("segmenter")["weights"])

    def segmentation(self, source: str) -> Path:
        """The test maps of one source (builtin, oracle)."""
        return self.stage("segment") / source

    @property
    def results(self) -> Path:
        return self.stage("evaluate") / RESULTS

    @property
    def ablation(self) -> Path:
        return self.stage("ablation") / "ablation.json"

    @property
    def ablation_cases(self) -> Path:
        return self.stage("ablation") / "cases.npz"
