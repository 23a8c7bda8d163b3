"""The ablation inside ``intentnav reproduce``: its world and its pieces run in processes."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from intentnav.evaluation.ablation.options import HIDDEN_MARGIN, options
from intentnav.evaluation.ablation.runs import hidden_truth, run_options
from intentnav.layout import ReproduceLayout

if TYPE_CHECKING:
    from intentnav.sim.world import World


def reproduce_world(out: Path) -> World:
    """The simulated city an ``intentnav reproduce`` output folder ``out`` recorded its bags in."""
    from intentnav.sim.world import WorldConfig, build_world

    record = ReproduceLayout(Path(out)).stage_inputs("simulate")["record"]
    return build_world(WorldConfig(**record["world"]))


def run_reproduce_part(
    job: tuple[str, str, str, str, int, int, list[str], bool, tuple[str, ...]],
) -> tuple[dict[str, dict[str, Any]], dict[str, np.ndarray]]:
    """In a worker process (one thread, progress per option): the options ``names`` of
    ``options(split, model)`` (the paper's rule first) for the ``model`` of ``seed`` on the ``split``
    bag of the ``intentnav reproduce`` output ``out``, scored against its world, with the
    segmentations ``seg``/builtin and ``seg``/oracle (with free-space rows). ``job`` is (out,
    seg, split, model, seed, k, names, first, keep); the paper's row is returned by the part
    marked ``first`` only. Returns the rows and the samples of the options named in keep."""
    import torch

    from intentnav.data.bags.cache import BagDataset
    from intentnav.model.training import load_model
    from intentnav.process import report_progress

    out_s, seg_s, split, model, seed, k, names, first, keep = job
    torch.set_num_threads(1)
    out, seg = Path(out_s), Path(seg_s)
    ds = BagDataset(ReproduceLayout(out).cache)
    windows = ds.load(split)
    scene = ds.scene_inputs(split, windows, seg / "builtin")
    oracle = ds.scene_inputs(split, windows, seg / "oracle")
    rows, kept = run_options(
        load_model(ReproduceLayout(out).checkpoint(model, seed)),
        windows,
        scene,
        ds.load("train"),
        seed,
        {name: o for name, o in options(split, model).items() if name in names},
        reproduce_world(out).blocked,
        hidden_truth(windows, oracle, HIDDEN_MARGIN),
        k,
        keep=keep,
        progress=lambda _: report_progress(),
    )
    if not first:
        rows.pop("paper")
    return rows, kept


def split_options(names: list[str], parts: int) -> list[list[str]]:
    """``names`` (the paper's rule first) in up to ``parts`` interleaved parts, each starting
    with the paper's rule (recovery is measured against it). Every option draws from the same
    seed, so how the options are split does not change a row."""
    rest = names[1:]
    return [[names[0], *rest[i::parts]] for i in range(max(1, min(parts, len(rest))))]
