import json

import numpy as np
import pytest
import torch

from intentnav.errors import ConfigError, DataError
from intentnav.io.checkpoint import load_checkpoint_file, save_checkpoint
from intentnav.scene.export import export_onnx
from intentnav.scene.network import (
    NetworkSegmenter,
    SegNet,
    SegNetConfig,
    load_weights,
    save_weights,
)
from intentnav.scene.segmenters import OnnxSegmenter
from intentnav.scene.training import SegTrainConfig, augment, class_weights, iou, train_segmenter


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("w") / "w.pt"
    save_weights(SegNet(), str(path))
    return path


def _image(h=48, w=64, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_shapes_probabilities_and_roundtrip(weights):
    seg = NetworkSegmenter(str(weights))
    probs = seg(_image())
    assert probs.shape == (19, 48, 64) and probs.dtype == np.float32
    np.testing.assert_allclose(probs.sum(0), 1.0, atol=1e-5)
    model, _ = load_weights(str(weights))
    assert sum(p.numel() for p in model.parameters()) < 1_500_000


def test_onnx_export_agrees_with_torch(weights, tmp_path):
    onnx = export_onnx(weights, tmp_path / "w.onnx", 48, 64)
    a = NetworkSegmenter(str(weights))(_image(96, 128))  # dynamic size
    b = OnnxSegmenter(onnx)(_image(96, 128))
    assert np.abs(a - b).max() < 1e-4


def test_bad_images_and_weights(weights, tmp_path):
    seg = NetworkSegmenter(str(weights))
    with pytest.raises(DataError, match="grayscale"):
        seg(np.zeros((48, 64), np.uint8))
    with pytest.raises(DataError, match="RGBA"):
        seg(np.zeros((48, 64, 4), np.uint8))
    with pytest.raises(DataError, match="divisible by 16"):
        seg(_image(50, 64))
    (tmp_path / "empty.pt").write_bytes(b"")
    with pytest.raises(ConfigError, match="missing or empty"):
        load_weights(str(tmp_path / "empty.pt"))
    (tmp_path / "junk.pt").write_bytes(b"junk" * 100)
    with pytest.raises(ConfigError, match="not an intentnav segmenter weights"):
        load_weights(str(tmp_path / "junk.pt"))
    torch.save({"format": "intentnav-segnet-2", "config": {}, "state": {}}, tmp_path / "bare.pt")
    with pytest.raises(ConfigError, match="older format.*intentnav checkpoint upgrade"):
        load_weights(str(tmp_path / "bare.pt"))
    save_checkpoint({"format": "intentnav-segnet-1", "config": {}, "state": {}}, tmp_path / "old.pt")
    with pytest.raises(ConfigError, match="format 'intentnav-segnet-1'.*retrain"):
        load_weights(str(tmp_path / "old.pt"))
    other = SegNet(SegNetConfig(labels=("a", "b")))
    save_weights(other, str(tmp_path / "ab.pt"))
    with pytest.raises(ConfigError, match="weights are for labels"):
        load_weights(str(tmp_path / "ab.pt"), labels=("road", "sidewalk"))


def test_iou_by_hand():
    pred = np.array([[0, 0, 1, 1]])
    truth = np.array([[0, 1, 1, 255]])
    inter, union = iou(pred, truth, 3)
    assert inter.tolist() == [1, 1, 0] and union.tolist() == [2, 2, 0]


def test_class_weights_favour_rare_classes():
    labels = np.zeros((1, 10, 100), np.uint8)  # class 0: 900 px, class 1: 99 px, class 2: 1 px
    labels[0, 9, :99] = 1
    labels[0, 9, 99] = 2
    w = class_weights(labels, 4, 0.5)
    np.testing.assert_allclose(w[:3], [np.sqrt(99 / 900), 1.0, np.sqrt(99)], rtol=1e-6)
    assert w[3] == 1.0  # absent
    assert torch.equal(class_weights(labels, 4, 0.0), torch.ones(4))
    labels[0, 0, :50] = 255  # ignored pixels do not count
    assert class_weights(labels, 4, 0.5)[0] > w[0]


def test_fused_batchnorm_and_probabilities_match_the_training_graph(weights):
    from intentnav.scene.network import fuse_batchnorm, normalise

    model, _ = load_weights(str(weights))
    for m in model.modules():  # non-trivial statistics, so that folding them matters
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
    x = normalise(_image()[None])
    with torch.inference_mode():
        a = model.probabilities(x)
        b = fuse_batchnorm(model).probabilities(x)
        ref = torch.nn.functional.interpolate(model(x).softmax(1), size=(48, 64), mode="bilinear")
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())
    assert (a - b).abs().max() < 1e-5 and (a - ref).abs().max() < 1e-5


def test_augment_keeps_range_and_is_seeded():
    imgs = np.stack([_image(seed=i) for i in range(3)])
    a = augment(imgs, torch.Generator().manual_seed(1))
    b = augment(imgs, torch.Generator().manual_seed(1))
    assert torch.equal(a, b) and a.shape == (3, 3, 48, 64)
    assert a.min() >= 0 and a.max() <= 1


def test_training_learns_a_two_class_scene(tmp_path):
    """Left half road, right half building, random textures: a few steps learn it."""
    rng = np.random.default_rng(0)
    imgs = rng.integers(0, 60, (16, 48, 64, 3), dtype=np.uint8)
    imgs[:, :, 32:] += 150
    labels = np.zeros((16, 48, 64), np.uint8)
    labels[:, :, 32:] = 2
    cfg = SegTrainConfig(steps=60, batch=4, crop=(48, 64), val_every=60, val_images=4, traversable_weight=0.5)
    best = train_segmenter(cfg, (imgs, labels), (imgs[:4], labels[:4]), tmp_path)
    assert best["miou"] > 0.9 and (tmp_path / "best.pt").exists()


class _Stop(Exception):
    pass


def test_segment_split_is_resumable(tmp_path, monkeypatch):
    """An interrupted segment run keeps its finished chunks and resumes after them."""
    from intentnav.data.bags.cache import BuildConfig, build_dataset
    from intentnav.scene import segment as seg_mod
    from intentnav.scene.segmenters import OracleSegmenter
    from intentnav.sim.recorder import RecordConfig, record_bag
    from intentnav.sim.renderer import CameraConfig
    from intentnav.sim.world import WorldConfig, build_world

    wc = WorldConfig(blocks_x=2, blocks_y=2, block_size=30.0, margin=10.0, seed=1)
    cfg = RecordConfig(minutes=0.3, world=wc, camera=CameraConfig(width=64, height=48))
    world = build_world(wc)
    bags = [tmp_path / f"{i}.bag" for i in range(3)]
    for i, b in enumerate(bags):
        record_bag(b, cfg, i, world)
    from intentnav.data.bags.cache import BagDataset

    build_dataset(bags, tmp_path / "cache", BuildConfig(split=(1, 1, 1)))
    ds = BagDataset(tmp_path / "cache")
    calls = []
    stop_at = [20]

    class Counting(OracleSegmenter):
        def __call__(self, img):
            calls.append(1)
            if len(calls) == stop_at[0]:
                raise _Stop  # stands in for Ctrl-C or a killed process
            return super().__call__(img)

    monkeypatch.setattr(seg_mod, "CHUNK", 8)
    with pytest.raises(_Stop):
        seg_mod.segment_split(ds, "test", Counting(), tmp_path / "seg", oracle=True)
    assert len(list((tmp_path / "seg").glob(".chunk_test_*.npz"))) == 2
    calls.clear()
    stop_at[0] = -1
    path = seg_mod.segment_split(ds, "test", Counting(), tmp_path / "seg", oracle=True)
    assert len(calls) == ds.num_images("test") - 16  # the two saved chunks are not redone
    trav = np.load(path)
    assert trav.shape == (36, 48, 64) and trav.dtype == np.uint8 and trav.max() == 255
    free = np.load(tmp_path / "seg" / "free_test.npy")
    assert free.shape == (36, 64) and free.dtype == np.float32
    oracle = OracleSegmenter()
    labels = np.stack([oracle(ds.label("test", i)).argmax(0) for i in range(36)])
    nonground = ~np.isin(labels, (0, 1, 9))  # ground = road, sidewalk, terrain
    first = 47 - np.argmax(nonground[:, ::-1], axis=1)  # (36, 64) rows
    structure = np.isin(np.take_along_axis(labels, first[:, None], 1)[:, 0], (2, 3, 4))  # building, wall, fence
    want = np.where(nonground.any(1) & ~structure, first, -1)
    assert structure.any() and (want >= 0).any()  # both kinds of occluder occur
    np.testing.assert_array_equal(free, want)
    assert json.loads((tmp_path / "seg" / "segment.json").read_text())["test"]["structures"] == [
        "building",
        "wall",
        "fence",
    ]
    scene = ds.scene_inputs("test", ds.load("test"), tmp_path / "seg")
    assert scene.free_space is not None and scene.free_space.shape == (36, 64)


def test_traversable_loss_is_the_binary_cross_entropy_of_the_class_sum():
    from intentnav.scene.training import traversable_loss

    torch.manual_seed(0)
    logits = torch.randn(2, 4, 3, 5)
    labels = torch.randint(0, 4, (2, 3, 5))
    labels[0, 0, 0] = 255
    trav = torch.tensor([True, True, False, False])
    p = logits.softmax(1)[:, :2].sum(1)
    target = (labels < 2).float()
    valid = labels != 255
    ref = torch.nn.functional.binary_cross_entropy(p[valid], target[valid])
    assert torch.allclose(traversable_loss(logits, labels, trav), ref, atol=1e-6)


def test_segmenter_training_resumes_bit_identically_after_a_signal(tmp_path):
    import signal

    from intentnav.errors import CheckpointError, Interrupted

    rng = np.random.default_rng(0)
    imgs = rng.integers(0, 256, (8, 32, 48, 3), dtype=np.uint8)
    labels = rng.integers(0, 3, (8, 32, 48), dtype=np.uint8)
    cfg = SegTrainConfig(steps=6, batch=2, crop=(32, 48), val_every=3, val_images=2)
    data = ((imgs, labels), (imgs[:2], labels[:2]))
    train_segmenter(cfg, *data, tmp_path / "ref")

    def interrupt_at_4(step, info):
        if step == 4:
            signal.raise_signal(signal.SIGTERM)  # deferred: step 4 finishes, then it stops

    with pytest.raises(Interrupted, match="after step 4"):
        train_segmenter(cfg, *data, tmp_path / "cut", interrupt_at_4)
    with pytest.raises(CheckpointError, match="pass --resume"):
        train_segmenter(cfg, *data, tmp_path / "cut")
    train_segmenter(cfg, *data, tmp_path / "cut", resume=True)
    for name in ("last.pt", "best.pt"):
        a = load_checkpoint_file(tmp_path / "ref" / name)["state"]
        b = load_checkpoint_file(tmp_path / "cut" / name)["state"]
        assert all(torch.equal(a[k], b[k]) for k in a), name
    with pytest.raises(CheckpointError, match="different config"):
        train_segmenter(
            SegTrainConfig(steps=6, batch=3, crop=(32, 48), val_every=3), *data, tmp_path / "cut", resume=True
        )
