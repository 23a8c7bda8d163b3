import numpy as np
import pytest

from intentnav.data.bags.cache import BagDataset, BuildConfig, build_dataset
from intentnav.data.bags.read import find_bags, read_bag
from intentnav.errors import DataError
from intentnav.geometry.camera import Camera
from intentnav.sim.recorder import RecordConfig, record_bag
from intentnav.sim.renderer import CameraConfig
from intentnav.sim.world import WorldConfig, build_world

WORLD = WorldConfig(blocks_x=2, blocks_y=2, block_size=30.0, margin=10.0, seed=1)
CAM = CameraConfig(width=64, height=48)


@pytest.fixture(scope="module")
def world():
    return build_world(WORLD)


def _bag(tmp_path, world, name="a.bag", seed=0, **kw):
    cfg = RecordConfig(minutes=kw.pop("minutes", 0.25), world=WORLD, camera=CAM, **kw)
    path = tmp_path / name
    record_bag(path, cfg, seed, world)
    return path


@pytest.mark.parametrize("kw", [{}, {"compressed": False}, {"storage": "mcap"}, {"rgb_format": "png"}])
def test_roundtrip_bag_formats(tmp_path, world, kw):
    path = _bag(tmp_path, world, "x" if kw.get("storage") == "mcap" else "x.bag", **kw)
    bag = read_bag(path)
    assert len(bag.odom_t) == 300 and len(bag.image_t) == 30  # 15 s at 20 Hz and 2 Hz
    assert np.allclose(np.diff(bag.odom_t), 0.05)
    assert (bag.width, bag.height) == (64, 48)
    np.testing.assert_allclose(bag.K, CAM.K)
    from intentnav.data.rosmsgs import decode_image

    rgb = decode_image(bag.rgb[3], bag.rgb_format[3])
    assert rgb.shape == (48, 64, 3) and rgb.dtype == np.uint8
    label = decode_image(bag.label[3], bag.label_format[3])
    assert label.shape == (48, 64, 3)
    # The camera sits 1.2 m above the ground, 0.3 m ahead of the odometry position.
    assert np.allclose(bag.cam_t[:, 2], 1.2)
    j = np.searchsorted(bag.odom_t, bag.image_t)
    np.testing.assert_allclose(np.linalg.norm(bag.cam_t[:, :2] - bag.odom_xy[j], axis=1), 0.3, atol=1e-6)


def test_build_dataset_splits_windows_and_cameras(tmp_path, world):
    bags = [_bag(tmp_path, world, f"b{i}.bag", seed=i, minutes=0.3) for i in range(3)]
    meta = build_dataset(bags, tmp_path / "cache", BuildConfig(obs_len=4, pred_len=4, split=(1, 1, 1)))
    assert {k: v["windows"] for k, v in meta["splits"].items()} == {
        "train": 29,
        "val": 29,
        "test": 29,
    }
    ds = BagDataset(tmp_path / "cache")
    test = ds.load("test")
    assert test.past.shape == (29, 4, 2) and test.future.shape == (29, 4, 2) and test.dt == 0.5
    assert (test.extras["bag"] == 2).all()
    # The vehicle's kinematics at each window's current step: the odometry's yaw (a unicycle
    # heads where it moves), a turn rate and a forward speed within the chair's limits.
    kin = test.kinematics
    assert kin is not None and kin.shape == (29, 3) and np.isfinite(kin).all()
    step = test.past[:, -1] - test.past[:, -2]
    moving = np.linalg.norm(step, axis=1) > 0.2
    off = (np.arctan2(step[:, 1], step[:, 0]) - kin[:, 0] + np.pi) % (2 * np.pi) - np.pi
    assert moving.sum() > 10 and np.abs(off[moving]).max() < 0.6
    assert (np.abs(kin[:, 1]) < 3.0).all() and (kin[:, 2] > -0.01).all()
    assert np.abs(kin[moving, 2] - np.linalg.norm(step[moving], axis=1) / test.dt).max() < 0.5
    # Future positions project into the window's image, in front of the camera.
    i = 10
    cam = ds.camera("test", test, i)
    e = test.extras
    direct = Camera.from_matrices(e["K"][i], e["cam_R"][i], e["cam_t"][i], 64, 48)
    np.testing.assert_array_equal(cam.ground_to_pixel, direct.ground_to_pixel)
    _, depth, _ = cam.project(test.future[i])
    moved = np.linalg.norm(test.future[i, -1] - test.past[i, -1]) > 0.5
    assert not moved or depth[-1] > 0
    assert ds.image("test", int(test.extras["image"][i])).shape == (48, 64, 3)
    assert ds.has_labels("test") and ds.label("test", 0).shape == (48, 64, 3)
    assert not list(tmp_path.glob(".cache.tmp*"))  # nothing half-written left behind


def test_bad_bags_are_one_line_errors(tmp_path, world):
    good = _bag(tmp_path, world, "good.bag")
    (tmp_path / "corrupt.bag").write_bytes(good.read_bytes()[:5000])
    with pytest.raises(DataError, match="corrupt.bag"):
        read_bag(tmp_path / "corrupt.bag")
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 100)
    with pytest.raises(DataError, match="junk.bag"):
        read_bag(tmp_path / "junk.bag")
    with pytest.raises(DataError, match="no such bag"):
        read_bag(tmp_path / "missing.bag")
    from intentnav.data.rosmsgs import Topics

    with pytest.raises(DataError, match=r"good.bag: no topic /nope/odom"):
        read_bag(good, Topics(odometry="/nope/odom"))
    with pytest.raises(DataError, match="needs 6 bags"):
        build_dataset([good], tmp_path / "c")
    with pytest.raises(DataError, match="no meta.json"):
        BagDataset(tmp_path)


def test_unknown_encoding_is_reported():
    from intentnav.data.rosmsgs import raw_to_array

    with pytest.raises(DataError, match="unknown image encoding 'yuv422'"):
        raw_to_array(np.zeros(10, np.uint8), "yuv422", 1, 5, "bag x, topic y")


def test_out_of_order_and_duplicated_stamps_are_sorted_and_counted(tmp_path):
    from intentnav.sim.recorder import START_NS, BagRecorder
    from intentnav.sim.rider import VehicleState

    cfg = RecordConfig(minutes=1, world=WORLD, camera=CAM)
    rec = BagRecorder(tmp_path / "odd.bag", cfg)
    img = np.zeros((48, 64, 3), np.uint8)
    order = [0, 1, 3, 2, 4, 4, 5]  # header stamps: one step back, one duplicate
    for k, i in enumerate(order):
        rec.tick(START_NS + i * 50_000_000, VehicleState(0.1 * i, 0.0, 0.0))
        # the same odometry again, recorded in arrival order k with the out-of-order stamp
        msg = rec.msgs.odometry(START_NS + i * 50_000_000, VehicleState(0.1 * i, 0.0, 0.0))
        rec.w.write(cfg.topics.odometry, START_NS + k * 50_000_000 + 1, msg)
    for i in (0, 2, 2):
        rec.frame(START_NS + i * 50_000_000, img, img, np.ones((48, 64), np.float32))
    rec.finish()
    bag = read_bag(tmp_path / "odd.bag")
    assert bag.skipped["out_of_order"] >= 1
    assert bag.skipped["image_duplicates"] == 2  # the RGB and the label image at stamp 2
    assert bag.skipped["odometry_duplicates"] == len(order) + 1  # every copy, and 4 twice
    assert (np.diff(bag.odom_t) > 0).all()
    np.testing.assert_allclose(bag.odom_xy[:, 0], [0, 0.1, 0.2, 0.3, 0.4, 0.5])


def test_bag_without_messages_is_reported(tmp_path):
    from intentnav.sim.recorder import BagRecorder

    rec = BagRecorder(tmp_path / "empty.bag", RecordConfig(minutes=1, world=WORLD, camera=CAM))
    rec.finish()
    with pytest.raises(DataError, match=r"empty.bag: topic /carla/ego_vehicle/odometry has no messages"):
        read_bag(tmp_path / "empty.bag")


def test_scene_inputs_pair_windows_with_maps_and_cameras(tmp_path, world):
    bags = [_bag(tmp_path, world, f"b{i}.bag", seed=i, minutes=0.3) for i in range(3)]
    build_dataset(bags, tmp_path / "cache", BuildConfig(obs_len=4, pred_len=4, split=(1, 1, 1)))
    ds = BagDataset(tmp_path / "cache")
    test = ds.load("test")
    with pytest.raises(DataError, match="intentnav segment .*--segmentation"):
        ds.scene_inputs("test", test)
    seg = tmp_path / "seg"
    seg.mkdir()
    maps = np.random.default_rng(0).integers(0, 256, (ds.num_images("test"), 48, 64), dtype=np.uint8)
    np.save(seg / "trav_test.npy", maps)
    scene = ds.scene_inputs("test", test, seg)
    assert scene.blind_zone and scene.maps.shape[1:] == (48, 64)
    for i in (0, 7, len(test) - 1):
        np.testing.assert_array_equal(scene.map(i), maps[test.extras["image"][i]])
        np.testing.assert_array_equal(scene.camera(i).ground_to_pixel, ds.camera("test", test, i).ground_to_pixel)
    np.save(seg / "trav_test.npy", maps[:, :10])
    with pytest.raises(DataError, match="does not match"):
        ds.scene_inputs("test", test, seg)


def test_find_bags_takes_bag_folders_and_folders_of_bags(tmp_path, world):
    ros2 = _bag(tmp_path, world, "r2", storage="mcap")  # a ROS 2 bag is a folder
    assert (ros2 / "metadata.yaml").is_file()
    assert find_bags([ros2]) == [ros2]
    box = tmp_path / "box"
    box.mkdir()
    a = _bag(box, world, "a.bag")
    (box / "notes.txt").write_text("not a bag")
    assert find_bags([box, ros2]) == [a, ros2]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match="no .bag files"):
        find_bags([empty])
    with pytest.raises(DataError, match="no such bag"):
        find_bags([tmp_path / "missing"])
