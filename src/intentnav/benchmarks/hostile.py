"""Hostile files for every kind of file a command reads: checkpoints, segmenter weights and
training states, dataset caches (``.npz`` and ``meta.json``), JSON records (manifests, a
prior's config), and ONNX models. (Bags are ``fuzz.py``'s ``bag`` kind.)

Each case writes one generated file (or folder) and hands it to every loader of its kind.
The contract is ``fuzz.py``'s: each loader works, with finite outputs, or refuses with the
project's one-line error. On top of it, no file may run code: the payloads are pickles whose
unpickling would create a sentinel file (``builtins.open`` or ``os.system``), placed in bare
pickles, in ``torch.save`` archives and in real checkpoints whose header digest the attacker
recomputed; the sentinel's existence after any case is a failure. Also generated: truncated
and flipped bytes (with the digest recomputed, so they reach the parser), zip bombs, absurd
sizes in archive and array headers, deeply nested data, and symlinks to devices and FIFOs.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.benchmarks.payloads import (
    Opens,
    absurd_sizes,
    archive,
    checkpoint_files,
    deep_json,
    mutate,
    npy_bytes,
    npy_header,
    object_npy,
    open_payload,
    system_payload,
    torch_zip,
    zip_bomb,
)
from intentnav.layout import default_segmentation, segment_maps

SENTINEL = "PAYLOAD_RAN"


# -- valid samples ---------------------------------------------------------------------------
class Samples:
    """Valid files of every kind, built once per run in ``folder`` (small, CPU-cheap)."""

    def __init__(self, folder: Path) -> None:
        import torch

        from intentnav.data.windows import WindowSet
        from intentnav.io.checkpoint import load_checkpoint_file
        from intentnav.model.config import GanConfig
        from intentnav.model.training import make_trainer
        from intentnav.scene.network import SegNet, SegNetConfig, save_weights

        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        rng = np.random.default_rng(0)
        w = np.cumsum(rng.normal(0.3, 0.05, (32, 16, 2)), axis=1)
        self.windows = WindowSet(w[:, :8], w[:, 8:], np.arange(32), 0.5, "walks")
        self.gan_cfg = GanConfig(batch_size=8, k=2, steps=1, val_every=1, hidden_dim=16, mlp_dim=16)
        trainer = make_trainer(self.gan_cfg, self.windows, self.windows, folder / "run")
        trainer.train()
        self.checkpoint = (folder / "run" / "last.pt").read_bytes()
        self.checkpoint_content = load_checkpoint_file(folder / "run" / "last.pt")
        torch.manual_seed(0)
        seg = SegNet(SegNetConfig(labels=("road", "sidewalk", "building")))
        save_weights(seg, str(folder / "seg.pt"))
        self.weights = (folder / "seg.pt").read_bytes()
        from intentnav.scene.export import export_onnx

        export_onnx(folder / "seg.pt", folder / "seg.onnx")
        self.onnx = (folder / "seg.onnx").read_bytes()
        self.image = np.full((64, 96, 3), 128, np.uint8)
        from intentnav.benchmarks.contract import small_bag
        from intentnav.data.bags.cache import BuildConfig, build_dataset

        bag = folder / "valid.bag"
        if not bag.exists():
            bag.write_bytes(small_bag(folder / "bagwork"))
        bags = [folder / f"b{i}.bag" for i in range(3)]
        for b in bags:
            if not b.exists():
                b.write_bytes(bag.read_bytes())
        build_dataset(bags, folder / "cache", BuildConfig(obs_len=4, pred_len=4, split=(1, 1, 1)))
        self.meta = (folder / "cache" / "meta.json").read_text()
        from intentnav.data.bags.cache import BagDataset

        ds = BagDataset(folder / "cache")
        width, height = ds.image_size("train")
        self.trav = npy_bytes(np.full((ds.num_images("train"), height, width), 200, np.uint8))
        self.npz = (folder / "cache" / "train.npz").read_bytes()
        self.torch_payload_ckpt = self._real_with_payload(torch)

    def _real_with_payload(self, torch: Any) -> bytes:
        """A real checkpoint's content with an object added whose unpickling runs code."""
        content = dict(self.checkpoint_content)
        content["history"] = [*content["history"], {"note": Opens(self.folder / "case" / SENTINEL)}]
        buf = io.BytesIO()
        torch.save(content, buf)
        return buf.getvalue()


# -- the cases ---------------------------------------------------------------------------------
class HostileCases:
    """One method per file kind: write the generated file, hand it to every loader of its kind,
    and check that no payload ran."""

    def __init__(self, folder: Path) -> None:
        self.samples = Samples(folder / "samples")
        self.case = folder / "samples" / "case"
        self.case.mkdir(parents=True, exist_ok=True)
        self.sentinel = self.case / SENTINEL
        s = self.samples
        self.payloads = [
            open_payload(self.sentinel),
            system_payload(self.sentinel),
            archive(open_payload(self.sentinel)),
            archive(system_payload(self.sentinel)),
            s.torch_payload_ckpt,
        ]
        from intentnav.model.training import make_trainer

        self.trainer = make_trainer(s.gan_cfg, s.windows, s.windows, folder / "samples" / "resume")

    def _clean(self) -> None:
        import shutil

        if self.case.exists():
            shutil.rmtree(self.case)
        self.case.mkdir(parents=True)

    def _after(self) -> None:
        if self.sentinel.exists():
            raise AssertionError("a payload ran: the sentinel file exists")

    def checkpoint(self, data: bytes) -> list[str]:
        from intentnav.benchmarks.contract import finite, outcome
        from intentnav.io.checkpoint import upgrade_checkpoint
        from intentnav.model.motion import sample_futures
        from intentnav.model.training import load_checkpoint, load_model

        self._clean()
        path = self.case / "last.pt"
        path.write_bytes(data)

        def model() -> None:
            m = load_model(path)
            finite(sample_futures(m, self.samples.windows.past[:2], 2, seed=0), "samples")

        outs = [
            outcome(lambda: load_checkpoint(path)),
            outcome(model),
            outcome(lambda: self.trainer.resume(path)),
            outcome(lambda: upgrade_checkpoint(path, self.case / "upgraded.pt")),
        ]
        self._after()
        return outs

    def segmenter_weights(self, data: bytes) -> list[str]:
        from intentnav.benchmarks.contract import finite, outcome
        from intentnav.scene.network import NetworkSegmenter, load_weights
        from intentnav.scene.training import SegTrainConfig, _load_state

        self._clean()
        path = self.case / "best.pt"
        path.write_bytes(data)

        def segment() -> None:
            seg = NetworkSegmenter(path)
            finite(seg(self.samples.image), "probabilities", 0.0, 1.0)

        outs = [
            outcome(lambda: load_weights(str(path))),
            outcome(segment),
            outcome(lambda: _load_state(path, SegTrainConfig())),
        ]
        self._after()
        return outs

    def onnx(self, data: bytes) -> list[str]:
        from intentnav.benchmarks.contract import finite, outcome
        from intentnav.scene.segmenters import OnnxSegmenter

        self._clean()
        path = self.case / "seg.onnx"
        path.write_bytes(data)

        def segment() -> None:
            seg = OnnxSegmenter(path, labels=("road", "sidewalk", "building"))
            finite(seg(self.samples.image), "probabilities", 0.0, 1.0)

        outs = [outcome(segment)]
        self._after()
        return outs

    def cache(self, meta: str | None, npz: bytes | None, link: str | None, trav: bytes | None) -> list[str]:
        """A cache folder: meta.json (None: a symlink ``link`` instead), train.npz (likewise),
        and a segment output's trav_train.npy."""
        from intentnav.benchmarks.contract import finite, outcome
        from intentnav.data.bags.cache import BagDataset

        self._clean()
        folder = self.case / "cache"
        folder.mkdir()
        for name, content in (("meta.json", meta), ("train.npz", npz)):
            target = folder / name
            if content is None:
                _link(target, link, self.case)
            elif isinstance(content, str):
                target.write_text(content)
            else:
                target.write_bytes(content)
        seg = default_segmentation(folder)
        seg.mkdir()
        if trav is not None:
            segment_maps(seg, "train").write_bytes(trav)
        else:
            _link(segment_maps(seg, "train"), link, self.case)

        def load() -> None:
            ds = BagDataset(folder)
            ws = ds.load("train")
            finite(ws.past, "past")
            ds.image("train", 0)
            ds.scene_inputs("train", ws)

        outs = [outcome(load)]
        self._after()
        return outs

    def json_record(self, manifest: str, prior_config: str) -> list[str]:
        """A folder's manifest (with a file of the user's beside it that must survive) and a
        prior whose stored config is ``prior_config``."""
        from intentnav.benchmarks.contract import outcome
        from intentnav.io import claim_folder, foreign_files, release_locks, remove_owned
        from intentnav.io.manifest import read_manifest
        from intentnav.scene.prior import TrackPrior

        self._clean()
        folder = self.case / "owned"
        folder.mkdir()
        (folder / ".intentnav").write_text(manifest)
        precious = folder / "precious.txt"
        precious.write_text("the user's")
        outs = [
            outcome(lambda: read_manifest(folder)),
            outcome(lambda: foreign_files(folder)),
            outcome(lambda: claim_folder(folder)),
            outcome(lambda: remove_owned(folder)),
        ]
        release_locks()
        if not precious.is_file() or precious.read_text() != "the user's":
            raise AssertionError("a forged manifest removed or changed a file of the user's")
        prior = self.case / "prior.npz"
        np.savez_compressed(prior, visits=np.ones((4, 4)), origin=np.zeros(2), config=prior_config)
        outs.append(outcome(lambda: TrackPrior.load(prior)))
        self._after()
        return outs


def _link(target: Path, kind: str | None, case: Path) -> None:
    """A symlink at ``target`` to a device, a FIFO, a missing file or a folder."""
    if kind == "fifo":
        fifo = case / "fifo"
        if not fifo.exists():
            os.mkfifo(fifo)
        target.symlink_to(fifo)
    elif kind == "folder":
        target.symlink_to(case)
    elif kind == "missing":
        target.symlink_to(case / "nowhere")
    else:
        target.symlink_to("/dev/zero")


def strategies(cases: HostileCases) -> dict[str, Any]:
    """Hypothesis strategies of the hostile file kinds (arguments of ``HostileCases``' methods)."""
    from hypothesis import strategies as st

    s = cases.samples
    sentinel = cases.sentinel
    npz_payload = torch_zip({"past.npy": object_npy(sentinel)})
    npz_absurd = torch_zip({"past.npy": npy_header((10**6, 10**6))})
    npz_bomb = zip_bomb()
    edits = st.lists(st.tuples(st.integers(0, 2**31), st.integers(0, 255)), max_size=8)
    cuts = st.one_of(st.none(), st.integers(0, 2**31))
    npz_files = st.one_of(
        st.just(s.npz),
        st.sampled_from([npz_payload, npz_absurd, npz_bomb, absurd_sizes(s.npz), object_npy(sentinel)]),
        st.tuples(edits, cuts).map(lambda e: mutate(s.npz, e[0], e[1])),
        st.binary(max_size=2000),
        st.none(),
    )
    meta_valid = json.loads(s.meta)
    digest = hashlib.sha256
    metas = st.one_of(
        st.just(s.meta),
        st.integers(1, 100_000).map(deep_json),
        st.sampled_from(['{"version": 2}', '{"version": 2, "config": []}', "[]", "nan", '"x"' * 3, ""]),
        st.dictionaries(
            st.sampled_from(["dt", "obs_len", "pred_len"]),
            st.one_of(st.integers(-(2**70), 2**70), st.floats(allow_nan=True), st.text(max_size=3), st.none()),
        ).map(lambda c: json.dumps({**meta_valid, "config": {**meta_valid["config"], **c}})),
        st.text(max_size=200),
        st.none(),
    )

    def with_digest(npz: bytes | None, meta: str | None) -> str | None:
        """Recompute meta.json's digest of train.npz, as an attacker would."""
        if npz is None or meta is None:
            return meta
        try:
            m = json.loads(meta)
            m["sha256"]["train"] = digest(npz).hexdigest()
            return json.dumps(m)
        except (ValueError, TypeError, KeyError, RecursionError):
            return meta

    travs = st.one_of(
        st.just(s.trav),
        st.sampled_from([npy_header((10**9, 48, 64), "|u1"), object_npy(sentinel), b"", b"\x93NUMPY\x09\x09"]),
        st.binary(max_size=500),
        st.none(),
    )
    caches = st.tuples(npz_files, metas, st.booleans()).flatmap(
        lambda t: st.tuples(
            st.just(with_digest(t[0], t[1]) if t[2] else t[1]),
            st.just(t[0]),
            st.sampled_from(["dev", "fifo", "folder", "missing"]),
            travs,
        )
    )
    entries = st.one_of(
        st.lists(st.one_of(st.integers(-(2**70), 2**70), st.text(max_size=64)), max_size=4),
        st.text(max_size=5),
        st.none(),
    )
    names = st.one_of(
        st.sampled_from(["precious.txt", "../precious.txt", "/etc/passwd", "./precious.txt", "a/../precious.txt", ""]),
        st.text(max_size=12),
    )
    manifests = st.one_of(
        st.dictionaries(names, entries, max_size=4).map(
            lambda f: json.dumps({"format": "intentnav-manifest", "version": 1, "files": f, "temporaries": {}})
        ),
        st.dictionaries(names, st.one_of(st.integers(-(2**70), 2**70), st.text(max_size=4)), max_size=3).map(
            lambda t: json.dumps({"format": "intentnav-manifest", "version": 1, "files": {}, "temporaries": t})
        ),
        st.integers(1, 100_000).map(deep_json),
        st.text(max_size=200),
        st.just(""),
    )
    prior_configs = st.one_of(
        st.just("{}"),
        st.integers(1, 100_000).map(deep_json),
        st.dictionaries(
            st.text(max_size=8), st.one_of(st.integers(), st.floats(allow_nan=True), st.text()), max_size=3
        ).map(json.dumps),
        st.text(max_size=50),
    )
    return {
        "checkpoint": st.tuples(checkpoint_files(s.checkpoint, cases.payloads)),
        "segmenter_weights": st.tuples(checkpoint_files(s.weights, cases.payloads)),
        "onnx": st.tuples(
            st.one_of(
                st.tuples(edits, cuts).map(lambda e: mutate(s.onnx, e[0], e[1])),
                st.binary(max_size=3000),
                st.sampled_from(cases.payloads),
            )
        ),
        "cache": caches.map(lambda t: (t[0], t[1], t[2], t[3])),
        "json_record": st.tuples(manifests, prior_configs),
    }


KINDS = ("checkpoint", "segmenter_weights", "cache", "json_record", "onnx")
