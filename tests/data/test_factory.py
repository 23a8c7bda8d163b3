import numpy as np
import pytest

from intentnav.data.eth_ucy import EthUcy
from intentnav.data.factory import make_adapter
from intentnav.errors import ConfigError, DataError


def test_factory_builds_eth_ucy_with_its_scene_inputs(eth_ucy_root):
    ad = make_adapter("eth_ucy", eth_ucy_root, "hotel")
    assert isinstance(ad, EthUcy) and (ad.obs_len, ad.pred_len) == (8, 12)
    test = ad.load("test")
    scene = ad.scene_inputs("test", test)
    assert not scene.blind_zone and scene.maps.shape[0] == 1
    assert len(scene.cameras) == len(test) and (scene.map_index == 0).all()
    # The true positions project into the mask's image (homography camera of that size).
    pix, _, vis = scene.camera(0).project(test.future[:50].reshape(-1, 2))
    assert vis.mean() > 0.9 and np.isfinite(pix[vis]).all()
    with pytest.raises(DataError, match="only for the test split"):
        ad.scene_inputs("train", ad.load("val"))


def test_factory_refuses_what_it_cannot_build(tmp_path):
    with pytest.raises(ConfigError, match="needs --data"):
        make_adapter("bags")
    with pytest.raises(ConfigError, match="unknown dataset"):
        make_adapter("kitti")
    with pytest.raises(DataError, match="not a dataset cache"):
        make_adapter("bags", tmp_path)
