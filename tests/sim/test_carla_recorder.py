import numpy as np
import pytest

from intentnav.labels import CITYSCAPES_PALETTE
from intentnav.sim.carla_recorder import (
    BODY_TO_OPTICAL,
    carla_bgra_to_rgb,
    carla_depth_to_metres,
    carla_semantic_to_colours,
    carla_to_ros_position,
    carla_to_ros_rpy,
    carla_transform_to_ros,
)


def test_position_and_angles():
    assert carla_to_ros_position(1.0, 2.0, 3.0) == (1.0, -2.0, 3.0)
    r, p, y = carla_to_ros_rpy(10.0, 20.0, 90.0)
    assert r == pytest.approx(np.radians(10)) and p == pytest.approx(-np.radians(20))
    assert y == pytest.approx(-np.pi / 2)


def test_carla_yaw_90_faces_ros_minus_y():
    # CARLA yaw +90 deg turns from +x towards CARLA +y, which is ROS -y.
    T = carla_transform_to_ros((0, 0, 0), (0, 0, 90))
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)
    # CARLA pitch +10 deg looks up; in ROS the forward axis gains +z.
    T = carla_transform_to_ros((0, 0, 0), (0, 10, 0))
    assert T[2, 0] > 0
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_body_to_optical_axes():
    R = BODY_TO_OPTICAL[:3, :3]
    # optical z (forward) = body x; optical x (right) = body -y; optical y (down) = body -z
    np.testing.assert_array_equal(R @ [0, 0, 1], [1, 0, 0])
    np.testing.assert_array_equal(R @ [1, 0, 0], [0, -1, 0])
    np.testing.assert_array_equal(R @ [0, 1, 0], [0, 0, -1])


def test_sensor_data_conversions():
    bgra = np.array([[[1, 2, 3, 255], [10, 20, 30, 255]]], dtype=np.uint8)
    np.testing.assert_array_equal(carla_bgra_to_rgb(bgra.tobytes(), 2, 1), [[[3, 2, 1], [30, 20, 10]]])
    # depth: R + 256 G + 65536 B normalised to 1000 m; B = 255, G = 255, R = 255 -> 1000 m
    d = np.array([[[0, 0, 0, 255], [255, 255, 255, 255]]], dtype=np.uint8)
    np.testing.assert_allclose(carla_depth_to_metres(d.tobytes(), 2, 1), [[0.0, 1000.0]])
    sem = np.zeros((1, 3, 4), dtype=np.uint8)
    sem[0, :, 2] = (1, 2, 24)  # road, sidewalk, road line
    colours = carla_semantic_to_colours(sem.tobytes(), 3, 1)
    np.testing.assert_array_equal(colours[0], CITYSCAPES_PALETTE[[0, 1, 0]])


class _FakeCarla:
    """Just enough of the carla module for CarlaNavigation: one straight sidewalk along
    CARLA +x at CARLA y = 5 (ROS y = -5), beside a driving lane at y = 2."""

    class LaneType:
        Driving, Sidewalk = 1, 2

    class Location:
        def __init__(self, x=0.0, y=0.0, z=0.0):
            self.x, self.y, self.z = x, y, z

    class _T:
        def __init__(self, x, y):
            self.location = _FakeCarla.Location(x, y, 0.0)

    class Waypoint:
        def __init__(self, x, y, lane):
            self.transform, self.lane_type = _FakeCarla._T(x, y), lane

        def get_right_lane(self):
            return _FakeCarla.Waypoint(self.transform.location.x, 5.0, _FakeCarla.LaneType.Sidewalk)

        def next(self, d):
            x = self.transform.location.x + d
            return [_FakeCarla.Waypoint(x, self.transform.location.y, self.lane_type)] if x <= 40 else []

    class Map:
        def generate_waypoints(self, d):
            return [_FakeCarla.Waypoint(x, 2.0, _FakeCarla.LaneType.Driving) for x in np.arange(0, 41, d)]

        def get_waypoint(self, loc, project_to_road=False, lane_type=0):
            on = 0 <= loc.x <= 40 and 1.0 <= loc.y <= 6.5
            return object() if on else None


def test_carla_navigation_graph_from_a_fake_map():
    from intentnav.sim.carla_recorder import CarlaNavigation

    nav = CarlaNavigation(_FakeCarla, _FakeCarla.Map(), spacing=4.0)
    assert len(nav.nodes) == 11 and np.allclose(nav.nodes[:, 1], -5.0)  # ROS y = -CARLA y
    assert len(nav.edges) == 10 and (nav.edge_kind == 0).all()
    assert nav.blocked(np.array([[10.0, -5.0], [10.0, 5.0]])).tolist() == [False, True]
