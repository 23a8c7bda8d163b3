import warnings

import numpy as np
import pytest
import torch

from intentnav.errors import ConfigError, DataError
from intentnav.labels import CITYSCAPES, CITYSCAPES_PALETTE
from intentnav.scene.segmenters import (
    OnnxSegmenter,
    OracleSegmenter,
    SegformerSegmenter,
    check_image,
    check_probs,
)


def test_oracle_from_ids_colours_and_mask():
    ids = np.array([[0, 1], [13, 255]])
    probs = OracleSegmenter()(ids)
    assert probs.shape == (19, 2, 2) and probs.dtype == np.float32
    assert probs[0, 0, 0] == 1 and probs[1, 0, 1] == 1 and probs[13, 1, 0] == 1
    assert probs[:, 1, 1].sum() == 0  # ignore: no class
    colours = CITYSCAPES_PALETTE[np.where(ids == 255, 2, ids)]
    colours[1, 1] = (1, 2, 3)  # not in the palette -> ignore
    np.testing.assert_array_equal(OracleSegmenter()(colours), probs)
    mask = OracleSegmenter.binary()(np.array([[0, 1]], dtype=np.uint8))
    assert mask.shape == (2, 1, 2) and mask[1].tolist() == [[0.0, 1.0]]
    with pytest.raises(DataError, match="outside 0..18"):
        OracleSegmenter()(np.array([[19]]))


def test_image_and_output_checks():
    with pytest.raises(DataError, match="grayscale"):
        check_image(np.zeros((4, 4), np.uint8))
    with pytest.raises(DataError, match="RGBA"):
        check_image(np.zeros((4, 4, 4), np.uint8))
    with pytest.raises(DataError, match="uint8"):
        check_image(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(DataError, match="expected \\(19, 4, 4\\)"):
        check_probs(np.zeros((18, 4, 4)), CITYSCAPES, (4, 4))


def _image(h=48, w=64):
    return np.random.default_rng(0).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_segformer_from_a_tiny_local_checkpoint(tmp_path):
    from transformers import (
        SegformerConfig,
        SegformerForSemanticSegmentation,
        SegformerImageProcessorPil,
    )

    cfg = SegformerConfig(
        num_encoder_blocks=2,
        depths=[1, 1],
        sr_ratios=[2, 1],
        hidden_sizes=[8, 16],
        patch_sizes=[7, 3],
        strides=[4, 2],
        num_attention_heads=[1, 1],
        mlp_ratios=[2, 2],
        decoder_hidden_size=16,
        num_labels=19,
        id2label=dict(enumerate(CITYSCAPES)),
        label2id={n: i for i, n in enumerate(CITYSCAPES)},
    )
    torch.manual_seed(0)
    SegformerForSemanticSegmentation(cfg).save_pretrained(tmp_path)
    SegformerImageProcessorPil(size={"height": 64, "width": 64}).save_pretrained(tmp_path)
    seg = SegformerSegmenter(tmp_path)
    assert seg.labels == CITYSCAPES
    probs = seg(_image())
    assert probs.shape == (19, 48, 64)
    np.testing.assert_allclose(probs.sum(0), 1.0, atol=1e-5)
    with pytest.raises(ConfigError, match="no config.json"):
        SegformerSegmenter(tmp_path / "missing")


def test_onnx_from_a_tiny_exported_model(tmp_path):
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Conv2d(3, 19, 3, stride=2, padding=1)).eval()
    path = tmp_path / "tiny.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            net,
            (torch.randn(1, 3, 48, 64),),
            str(path),
            dynamo=False,
            input_names=["image"],
            output_names=["logits"],
        )
    seg = OnnxSegmenter(path)
    img = _image()
    probs = seg(img)
    assert probs.shape == (19, 48, 64)
    np.testing.assert_allclose(probs.sum(0), 1.0, atol=1e-5)
    # Same numbers as the torch model it came from (logits at half size, upsampled).
    x = (
        torch.as_tensor(img).permute(2, 0, 1).float() / 255 - torch.tensor(seg.mean[:, 0, 0])[:, None, None]
    ) / torch.tensor(seg.std[:, 0, 0])[:, None, None]  # noqa: E501
    ref = torch.nn.functional.interpolate(net(x[None]), size=(48, 64), mode="bilinear").softmax(1)
    np.testing.assert_allclose(probs, ref[0].detach().numpy(), atol=1e-5)
    (tmp_path / "bad.onnx").write_bytes(b"junk")
    with pytest.raises(ConfigError, match="not a loadable ONNX model"):
        OnnxSegmenter(tmp_path / "bad.onnx")
