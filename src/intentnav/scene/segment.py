"""``intentnav segment``: run a segmenter over a dataset cache and store P(traversable).

Output folder: ``trav_<split>.npy`` (I, H, W) uint8, P(traversable) x 255 per image of the
split (the same image indices as the cache), ``free_<split>.npy`` (I, W) float32, each image's
free-space boundary rows (for occlusion awareness, see scene.traversability), plus
``segment.json`` (backend, traversable and ground classes). Work is saved in chunks
(``.chunk_<split>_<n>.npz``) so an interrupted run resumes where it stopped; the final files
are written under temporary names and renamed.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.data.bags.cache import BagDataset
from intentnav.io import atomic_path, claim_folder, remove_file, write_json
from intentnav.io.arrays import load_npz
from intentnav.layout import segment_chunk, segment_free_rows, segment_maps, segment_record
from intentnav.scene.segmenters import Segmenter, check_probs
from intentnav.scene.traversability import (
    TraversabilityConfig,
    free_space_rows,
    traversability_map,
    traversable_indices,
)

CHUNK = 64


def make_segmenter(backend: str, path: str | None = None) -> Segmenter:
    """``builtin`` (shipped weights or ``path``), ``onnx`` (shipped export or ``path``),
    ``segformer`` (a checkpoint folder at ``path``) or ``oracle`` (ground-truth labels)."""
    from intentnav.errors import ConfigError

    if backend == "builtin":
        from intentnav.scene.network import NetworkSegmenter

        return NetworkSegmenter(path)
    if backend == "onnx":
        from intentnav.scene.segmenters import OnnxSegmenter
        from intentnav.scene.weights import default_onnx

        return OnnxSegmenter(path or default_onnx())
    if backend == "segformer":
        from intentnav.scene.segmenters import SegformerSegmenter

        if path is None:
            raise ConfigError("the segformer backend needs --weights <checkpoint folder>")
        return SegformerSegmenter(path)
    if backend == "oracle":
        from intentnav.scene.segmenters import OracleSegmenter

        return OracleSegmenter()
    raise ConfigError(f"unknown segmenter backend {backend!r}")


def segment_chunks(
    ds: BagDataset,
    split: str,
    segmenter: Segmenter,
    out: str | Path,
    traversable: tuple[str, ...] = TraversabilityConfig.traversable,
    oracle: bool = False,
    ground: tuple[str, ...] = TraversabilityConfig.ground,
    structures: tuple[str, ...] = TraversabilityConfig.structures,
    progress: Callable[[int, bool], None] | None = None,
    part: tuple[int, int] = (0, 1),
) -> list[Path]:
    """The chunk files of ``segment_split`` (every chunk's path, in order); computes those
    numbered ``part[0]`` modulo ``part[1]`` that are not on disk yet, so ``part[1]`` processes
    can share a split (then one ``segment_split`` call assembles it). ``progress(n, found)``
    counts images, ``found`` when they were on disk already."""
    out = claim_folder(out, "segment output")
    n = ds.num_images(split)
    w, h = ds.image_size(split)
    idx = traversable_indices(tuple(segmenter.labels), traversable)
    ground_idx = traversable_indices(tuple(segmenter.labels), ground)
    structure_idx = traversable_indices(tuple(segmenter.labels), structures)
    chunks = []
    for c, start in enumerate(range(0, n, CHUNK)):
        path = segment_chunk(out, split, c)
        chunks.append(path)
        stop = min(start + CHUNK, n)
        if c % part[1] != part[0]:
            continue
        if path.exists():
            if progress is not None:
                progress(stop - start, True)  # images found done: no part of this run's rate
            continue
        block = np.empty((stop - start, h, w), dtype=np.uint8)
        free = np.empty((stop - start, w), dtype=np.float32)
        for k, i in enumerate(range(start, stop)):
            img = ds.label(split, i) if oracle else ds.image(split, i)
            probs = check_probs(segmenter(img), tuple(segmenter.labels), (h, w))
            block[k] = np.round(traversability_map(probs, idx) * 255).astype(np.uint8)
            free[k] = free_space_rows(traversability_map(probs, ground_idx), traversability_map(probs, structure_idx))
            if progress is not None:
                progress(1, False)
        with atomic_path(path) as tmp:  # one chunk file holds both (np.savez)
            np.savez(tmp, trav=block, free=free)
    return chunks


def segment_split(
    ds: BagDataset,
    split: str,
    segmenter: Segmenter,
    out: str | Path,
    traversable: tuple[str, ...] = TraversabilityConfig.traversable,
    oracle: bool = False,
    ground: tuple[str, ...] = TraversabilityConfig.ground,
    structures: tuple[str, ...] = TraversabilityConfig.structures,
    progress: Callable[[int, bool], None] | None = None,
) -> Path:
    """P(traversable) and the free-space rows of every image of ``split``; returns the
    traversability .npy path. ``oracle`` feeds the label images instead of the RGB ones.
    Chunks already on disk (an interrupted run's, or ``segment_chunks``' from other
    processes) are not computed again."""
    out = claim_folder(out, "segment output")
    final, final_free = segment_maps(out, split), segment_free_rows(out, split)
    n = ds.num_images(split)
    w, h = ds.image_size(split)
    chunks = segment_chunks(ds, split, segmenter, out, traversable, oracle, ground, structures, progress)
    parts = [load_npz(p) for p in chunks]
    full = np.concatenate([q["trav"] for q in parts]) if parts else np.zeros((0, h, w), np.uint8)
    full_free = np.concatenate([q["free"] for q in parts]) if parts else np.zeros((0, w), np.float32)
    with atomic_path(final_free) as tmp:
        np.save(tmp, full_free)
    with atomic_path(final) as tmp:  # last: its presence means the split is done
        np.save(tmp, full)
    for p in chunks:
        remove_file(p)
    meta_path = segment_record(out)
    meta: dict[str, Any] = {}
    if meta_path.exists():  # the other splits' records (a file of intentnav's: claim_folder checked)
        try:
            meta = json.loads(meta_path.read_text())
        except (ValueError, RecursionError):
            meta = {}
        meta = meta if isinstance(meta, dict) else {}
    meta[split] = {
        "segmenter": type(segmenter).__name__,
        "traversable": list(traversable),
        "ground": list(ground),
        "structures": list(structures),
        "images": n,
    }
    write_json(meta, meta_path)
    return final
