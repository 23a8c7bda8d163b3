import cv2
import numpy as np
import pytest

from intentnav.errors import DataError
from intentnav.geometry.camera import Camera, look_at, project_ground, unproject_ground


def _random_camera(rng: np.random.Generator) -> Camera:
    w, h = 320, 240
    f = rng.uniform(150, 400)
    K = np.array([[f, 0, w / 2 + rng.normal(0, 5)], [0, f * rng.uniform(0.9, 1.1), h / 2], [0, 0, 1]])
    R, t = look_at(
        [rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(0.8, 2.0)],
        rng.uniform(-np.pi, np.pi),
        rng.uniform(0.05, 0.6),
    )
    return Camera.from_matrices(K, R, t, w, h)


def test_projection_matches_opencv_project_points():
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(50):
        cam = _random_camera(rng)
        pts = rng.uniform(-30, 30, (500, 2)) + cam.t[:2]
        depth = (np.c_[pts, np.zeros(len(pts))] - cam.t) @ cam.R[:, 2]
        pts = pts[depth > 0.5]  # in front of the camera
        ours, w, _ = cam.project(pts)
        rvec, _ = cv2.Rodrigues(cam.R.T)
        tvec = -cam.R.T @ cam.t
        ref, _ = cv2.projectPoints(np.c_[pts, np.zeros(len(pts))], rvec, tvec, cam.K, None)
        worst = max(worst, np.abs(ours - ref[:, 0]).max())
        np.testing.assert_allclose(w, depth[depth > 0.5], rtol=1e-9, atol=1e-9)
    assert worst < 1e-6


def test_behind_camera_and_horizon_are_never_visible():
    R, t = look_at([0, 0, 1.2], yaw=0.0, pitch=0.1)
    K = np.array([[160.0, 0, 160], [0, 160, 120], [0, 0, 1]])
    cam = Camera.from_matrices(K, R, t, 320, 240)
    # ahead; behind; depth exactly 0 (on the plane through the camera centre); to the side;
    # just ahead of the wheels; very far ahead (just below the horizon line: visible).
    zero_depth = -1.2 * np.tan(0.1)
    pts = np.array([[3.0, 0.0], [-3.0, 0.0], [zero_depth, 0.0], [0.0, 3.0], [0.5, 0.0], [1e6, 0]])
    pix, w, vis = cam.project(pts)
    assert vis.tolist() == [True, False, False, False, False, True]
    assert abs(w[2]) < 1e-12 and np.isnan(pix[2]).all()
    assert 120 - 160 * np.tan(0.1) < pix[5, 1] < 120 - 160 * np.tan(0.1) + 0.01
    assert np.isnan(pix[1]).all()  # behind: no wrapped pixel, NaN
    # The point straight ahead is on the image's vertical centre line, below the horizon.
    assert pix[0, 0] == pytest.approx(160) and pix[0, 1] > 120
    assert w[1] < 0 and w[4] > 0 and pix[4, 1] > 240  # below the bottom edge: blind zone


def test_camera_info_constructor_and_optical_frame():
    R, t = look_at([1.0, 2.0, 1.2], yaw=np.pi / 2, pitch=0.2)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    info = {"k": [200, 0, 160, 0, 200, 120, 0, 0, 1], "width": 320, "height": 240}
    cam = Camera.from_camera_info(info, T)
    # Heading +y in the world: a point 4 m ahead along +y lies on the centre column.
    pix, _, vis = cam.project(np.array([[1.0, 6.0]]))
    assert vis[0] and pix[0, 0] == pytest.approx(160)
    # Facing +y, the camera's right is world +x: a point at smaller x is left of centre.
    assert cam.project(np.array([[0.0, 6.0]]))[0][0, 0] < 160


def test_homography_camera_agrees_with_its_matrix_and_fixes_sign():
    h_pix2world = np.array([[0.021, 0, 0], [0, -0.0239, 13.7], [0, 0, 1]])
    cam = Camera.from_homography(np.linalg.inv(h_pix2world), 720, 576)
    cam_neg = Camera.from_homography(-np.linalg.inv(h_pix2world), 720, 576)
    world = h_pix2world @ np.array([100.0, 200.0, 1.0])
    for c in (cam, cam_neg):
        pix, _, vis = c.project(world[None, :2] / world[2])
        np.testing.assert_allclose(pix[0], [100.0, 200.0], atol=1e-9)
        assert vis[0]


def test_bad_cameras():
    K = np.diag([100.0, 100.0, 1.0])
    R, t = look_at([0, 0, 1], 0.0, 0.1)
    with pytest.raises(DataError, match="non-finite"):
        Camera.from_matrices(K, R, [0, np.nan, 1], 10, 10)
    with pytest.raises(DataError, match="K is singular"):
        Camera.from_matrices(np.zeros((3, 3)), R, t, 10, 10)
    with pytest.raises(DataError, match="not a rotation"):
        Camera.from_matrices(K, 2 * R, t, 10, 10)
    up = Camera.from_matrices(K, *look_at([0, 0, 1], 0.0, -1.2), 320, 240)  # looks at the sky
    assert not up.sees_ground()
    with pytest.raises(DataError, match="sees no ground"):
        up.require_ground()
    assert Camera.from_matrices(K, R, t, 320, 240).sees_ground()


def test_project_ground_broadcasts_per_window_homographies():
    rng = np.random.default_rng(1)
    cams = [_random_camera(rng) for _ in range(3)]
    g = np.stack([c.ground_to_pixel for c in cams])
    pts = rng.uniform(-5, 5, (3, 4, 2))
    pix, _, vis = project_ground(pts, g[:, None], 320, 240)
    for i, c in enumerate(cams):
        p, _, v = c.project(pts[i])
        np.testing.assert_allclose(np.nan_to_num(pix[i]), np.nan_to_num(p), atol=1e-9)
        np.testing.assert_array_equal(vis[i], v)


def test_unproject_ground_inverts_the_projection_and_gives_its_depth():
    K = np.array([[160.0, 0, 160], [0, 160, 120], [0, 0, 1]])
    cam = Camera.from_matrices(K, *look_at([1.0, 2.0, 1.2], 0.4, 0.3), 320, 240)
    g = cam.relative_to([1.0, 2.0])
    pts = np.array([[3.0, 1.0], [6.0, 3.5], [2.0, -0.5]])
    pix, depth, vis = project_ground(pts, g, 320, 240)
    assert vis.all()
    back, d = unproject_ground(pix, g)
    np.testing.assert_allclose(back, pts, atol=1e-9)
    np.testing.assert_allclose(d, depth, rtol=1e-12)
    sky, d_sky = unproject_ground(np.array([[160.0, 0.0]]), g)  # above the horizon: no ground
    assert np.isnan(sky).all() and np.isnan(d_sky).all()
