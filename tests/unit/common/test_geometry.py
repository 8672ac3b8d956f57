from __future__ import annotations

import math

import numpy as np
import pytest

from services.common.geometry import GridSpec, Intrinsics, backproject, camera_pose, project, wrap_angle, yaw_of


def test_intrinsics_from_hfov():
    intr = Intrinsics.from_hfov(640, 480, 79.0)
    assert intr.fx_px == pytest.approx(320 / math.tan(math.radians(39.5)))
    half = intr.scaled(0.5)
    assert (half.width_px, half.height_px) == (320, 240)
    assert half.fx_px == pytest.approx(intr.fx_px / 2)
    with pytest.raises(ValueError):
        Intrinsics.from_hfov(640, 480, 0.0)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, math.pi])
def test_camera_pose_axes(yaw):
    T = camera_pose(1.0, -2.0, yaw, 0.88)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], [math.cos(yaw), math.sin(yaw), 0], atol=1e-12)  # optical axis = heading
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)  # image down = world down
    assert abs(wrap_angle(yaw_of(T) - yaw)) < 1e-9
    assert -math.pi <= wrap_angle(yaw) < math.pi
    # camera x (right) is heading rotated clockwise
    np.testing.assert_allclose(R[:, 0], [math.sin(yaw), -math.cos(yaw), 0], atol=1e-12)


def test_backproject_project_roundtrip():
    intr = Intrinsics.from_hfov(64, 48, 79.0)
    T = camera_pose(0.5, 0.2, 0.3, 0.88, pitch_rad=0.1)
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.5, 5.0, (48, 64)).astype(np.float32)
    depth[0, 0] = 0
    depth[1, 1] = np.nan
    pts, idx = backproject(depth, intr, T)
    assert len(pts) == 64 * 48 - 2
    uv, z = project(pts, intr, T)
    np.testing.assert_allclose(uv[:, 0], idx % 64, atol=1e-4)
    np.testing.assert_allclose(uv[:, 1], idx // 64, atol=1e-4)
    np.testing.assert_allclose(z, depth.ravel()[idx], rtol=1e-5)


def test_backproject_floor_point_lands_on_floor():
    intr = Intrinsics.from_hfov(640, 480, 79.0)
    T = camera_pose(0, 0, 0, 0.88)
    # A pixel below the principal point at the depth where its ray meets z=0.
    v = 400
    z = 0.88 * intr.fy_px / (v - intr.cy_px)
    depth = np.zeros((480, 640), np.float32)
    depth[v, 320] = z
    pts, _ = backproject(depth, intr, T)
    assert pts[0, 2] == pytest.approx(0.0, abs=1e-6)
    assert pts[0, 0] == pytest.approx(z)  # in front, along +x


def test_backproject_shape_mismatch():
    with pytest.raises(ValueError, match="depth shape"):
        backproject(np.zeros((10, 10)), Intrinsics.from_hfov(64, 48, 79), None)


def test_grid_conversions():
    g = GridSpec.centered(0.0, 0.0, 10.0, 0.05)
    assert g.shape == (200, 200)
    i, j = g.to_cell(np.array([0.0, -4.99, 4.99]), np.array([0.0, 1.0, -4.99]))
    assert g.inside(i, j).all()
    x, y = g.to_world(i, j)
    np.testing.assert_allclose(x, [0.025, -4.975, 4.975], atol=1e-9)
    np.testing.assert_allclose(y, [0.025, 1.025, -4.975], atol=1e-9)
    assert not g.inside(*g.to_cell(5.01, 0.0))
