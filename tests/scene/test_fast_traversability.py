import numpy as np
import pytest

from intentnav.labels import CITYSCAPES_PALETTE
from intentnav.scene.network import NetworkSegmenter
from intentnav.scene.traversability import traversability_map, traversable_indices


def _image() -> np.ndarray:
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 5, (15, 20)).repeat(16, 0).repeat(16, 1)
    return np.clip(CITYSCAPES_PALETTE[labels].astype(int) + rng.integers(-20, 20, (240, 320, 3)), 0, 255).astype(
        np.uint8
    )


@pytest.mark.parametrize("backend", ["builtin", "onnx"])
def test_summed_classes_upsampled_once_equal_the_full_path(backend):
    if backend == "onnx":
        pytest.importorskip("onnxruntime")
        from intentnav.scene.segmenters import OnnxSegmenter
        from intentnav.scene.weights import default_onnx

        seg = OnnxSegmenter(default_onnx())
    else:
        seg = NetworkSegmenter()
    idx = traversable_indices(tuple(seg.labels), ("road", "sidewalk"))
    img = _image()
    slow = traversability_map(seg(img), idx)
    ground = traversable_indices(tuple(seg.labels), ("road", "sidewalk", "terrain"))
    sums = seg.class_sums(img, [idx, ground])
    assert sums.shape == (2, 240, 320) and sums.dtype == np.float32
    np.testing.assert_allclose(sums[0], slow, atol=2e-6)
    np.testing.assert_allclose(sums[1], traversability_map(seg(img), ground), atol=2e-6)
