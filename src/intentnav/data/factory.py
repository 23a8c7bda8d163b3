"""One factory from a dataset name and its options to an adapter (``TrajectoryAdapter``).

A new dataset is a module in ``intentnav.data`` with a class that has ``name``, ``dt``,
``obs_len``, ``pred_len``, ``load(split)`` and ``scene_inputs(split, windows, segmentation)``,
plus one entry in ``make_adapter``.
"""

from __future__ import annotations

from pathlib import Path

from intentnav.data.windows import TrajectoryAdapter
from intentnav.errors import ConfigError

DATASETS = ("eth_ucy", "bags")


def make_adapter(
    dataset: str,
    data: Path | None = None,
    scene: str = "zara1",
    obs_len: int | None = None,
    pred_len: int | None = None,
) -> TrajectoryAdapter:
    """``eth_ucy``: the Social-GAN files under ``data`` (default ``../shared/data/eth_ucy``),
    ``scene`` held out, windows of ``obs_len`` (8) + ``pred_len`` (12) steps; ``bags``: the
    `intentnav dataset build` cache at ``data`` (its lengths are fixed when it is built)."""
    if dataset == "eth_ucy":
        from intentnav.data.eth_ucy import DEFAULT_ROOT, EthUcy

        return EthUcy(data or DEFAULT_ROOT, scene, obs_len or 8, pred_len or 12)
    if dataset == "bags":
        from intentnav.data.bags.cache import BagDataset

        if data is None:
            raise ConfigError("--dataset bags needs --data <cache folder>")
        ds = BagDataset(data)
        for name, want in (("obs_len", obs_len), ("pred_len", pred_len)):
            if want is not None and want != getattr(ds, name):
                raise ConfigError(f"the cache has {name} = {getattr(ds, name)}; rebuild it for {want}")
        return ds
    raise ConfigError(f"unknown dataset {dataset!r}; choose one of {', '.join(DATASETS)}")
