import numpy as np
import pytest

from intentnav.geometry.camera import Camera, look_at
from intentnav.sim.renderer import CameraConfig, render
from intentnav.sim.rider import Rider, RiderConfig
from intentnav.sim.world import ID, WorldConfig, build_world

SMALL = WorldConfig(blocks_x=2, blocks_y=2, block_size=30.0, margin=10.0, seed=3)


@pytest.fixture(scope="module")
def world():
    return build_world(SMALL)


def test_same_seed_same_world_and_pixels(world):
    again = build_world(SMALL)
    np.testing.assert_array_equal(world.ground_label, again.ground_label)
    np.testing.assert_array_equal(world.boxes, again.boxes)
    other = build_world(WorldConfig(**{**SMALL.__dict__, "seed": 4}))
    assert not np.array_equal(world.boxes, other.boxes)
    R, t = look_at([*world.nodes[0], 1.2], 0.7, 0.14)
    a = render(world, R, t, CameraConfig(width=64, height=48))
    b = render(again, R, t, CameraConfig(width=64, height=48))
    np.testing.assert_array_equal(a.rgb, b.rgb)


def test_world_has_the_classes_the_issue_names(world):
    labels = set(np.unique(world.ground_label)) | set(world.box_label) | set(world.cyl_label)
    for name in (
        "road",
        "sidewalk",
        "terrain",
        "building",
        "pole",
        "vegetation",
        "car",
        "traffic light",
    ):
        assert ID[name] in labels, name


@pytest.mark.parametrize("view", range(4))
def test_numba_and_numpy_backends_give_identical_pixels(world, view):
    rng = np.random.default_rng(view)
    x, y = world.nodes[view * 3]
    R, t = look_at([x, y, 1.2], rng.uniform(-np.pi, np.pi), np.radians(8))
    cam = CameraConfig(width=80, height=60)
    a, b = render(world, R, t, cam), render(world, R, t, cam, backend="numpy")
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.label, b.label)
    np.testing.assert_array_equal(a.depth, b.depth)
    assert len(np.unique(a.label)) >= 3  # sky, ground and something else in view


def test_depth_and_labels_agree_with_geometry(world):
    """A ground pixel's depth re-projects to the ground point the label image shows."""
    cam = CameraConfig(width=64, height=48)
    x, y = world.nodes[0]
    R, t = look_at([x, y, 1.2], 0.3, np.radians(20))
    f = render(world, R, t, cam)
    camera = Camera.from_matrices(cam.K, R, t, cam.width, cam.height)
    v, u = 47, 32  # bottom centre: ground right ahead
    ray = R @ np.linalg.solve(cam.K, [u, v, 1.0])
    ground = t + f.depth[v, u] * ray
    assert abs(ground[2]) < 1e-6
    pix, _, vis = camera.project(ground[None, :2])
    assert vis[0] and np.allclose(pix[0], [u, v], atol=1e-6)
    assert f.label[v, u] == world.ground_at(ground[None, :2])[0]
    assert (f.label[0] == ID["sky"]).any() or np.isfinite(f.depth[0]).all()


def test_rider_never_enters_solid_cells_and_is_multimodal(world):
    cfg = RiderConfig()
    rider = Rider(world, cfg, np.random.default_rng(0))
    xy, yaw = [], []
    for _ in range(6000):  # 5 minutes
        s = rider.step()
        xy.append((s.x, s.y))
        yaw.append(s.yaw)
        assert 0 <= s.v <= cfg.max_speed + 1e-9 and abs(s.omega) <= cfg.max_turn_rate + 1e-9
    xy = np.asarray(xy)
    assert not world.blocked(xy).any()
    assert np.linalg.norm(np.diff(xy, axis=0), axis=1).sum() > 100  # it does drive
    assert np.ptp(np.unwrap(yaw)) > np.pi  # and turns


def _look_at_box(world, label: str, distance: float, pitch: float):
    """A camera ``distance`` metres in front of the -x face of the first box with ``label``."""
    i = int(np.flatnonzero(world.box_label == ID[label])[0])
    x0, y0, _, _, y1, _ = world.boxes[i]
    return look_at([x0 - distance, (y0 + y1) / 2, 1.2], 0.0, pitch)


def test_surfaces_carry_the_details_a_segmenter_needs(world):
    """Traffic lights show a lit red or green lamp; building faces have dark windows."""
    cam = CameraConfig(width=160, height=120)
    f = render(world, *_look_at_box(world, "traffic light", 2.0, -0.6), cam)
    light = f.rgb[f.label == ID["traffic light"]].astype(int)
    assert len(light) > 20
    red = (light[:, 0] > 200) & (light[:, 1] < 120)
    green = (light[:, 1] > 200) & (light[:, 0] < 120)
    assert (red | green).sum() > 2 and not (red.any() and green.any())  # one lamp lit
    f = render(world, *_look_at_box(world, "building", 6.0, -0.3), cam)
    grey = f.rgb[f.label == ID["building"]].mean(axis=1)
    dark = (grey < 0.65 * np.median(grey)).mean()
    assert 0.05 < dark < 0.6  # windows
