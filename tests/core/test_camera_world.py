"""The one camera convention (core/camera.py): a body-frame view turned by its heading about +Y,
world azimuth about +Y from +Z; the report's render camera and the window's views use it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sketchanim.core.camera import camera_axes, project, world_azimuth_deg, world_view


@pytest.mark.parametrize("az,yaw,want", [(30.0, 0.0, 30.0), (170.0, 20.0, -170.0), (-180.0, 0.0, -180.0),
                                         (0.0, -190.0, 170.0), (725.0, 0.0, 5.0)])
def test_world_azimuth_wraps_to_minus_180_180(az, yaw, want):
    assert world_azimuth_deg(az, yaw) == pytest.approx(want)


def test_world_view_is_the_body_view_turned_by_the_heading():
    rng = np.random.default_rng(3)
    for _ in range(200):
        az, el, yaw = rng.uniform(-360, 360), rng.uniform(-89, 89), rng.uniform(-360, 360)
        d, up = world_view(az, el, yaw)
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        _, up_b, d_b = camera_axes(math.radians(az), math.radians(el))
        np.testing.assert_allclose(d, rot @ d_b, atol=1e-12)
        np.testing.assert_allclose(up, rot @ up_b, atol=1e-12)
        assert abs(d @ up) < 1e-12 and np.linalg.norm(d) == pytest.approx(1.0)


def test_azimuth_0_is_on_plus_z_and_90_on_plus_x():
    np.testing.assert_allclose(world_view(0.0, 0.0)[0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(world_view(90.0, 0.0)[0], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(world_view(0.0, 90.0)[0], [0, 1, 0], atol=1e-15)
    # A figure facing +Z seen from azimuth 0: its left (+X) shows on the image's right.
    assert project(np.array([1.0, 0.0, 0.0]), 0.0, 0.0)[0] > 0


def test_the_report_camera_looks_from_world_view():
    from sketchanim.report.render import _camera_position

    target = np.array([1.0, 0.9, -2.0])
    eye, focus, up = _camera_position(target, {"azimuth_deg": 40.0, "elevation_deg": 12.0}, 5.0)
    d, u = world_view(40.0, 12.0)
    np.testing.assert_allclose(eye, target + 5.0 * d, atol=1e-12)
    np.testing.assert_allclose(focus, target) and np.testing.assert_allclose(up, u, atol=1e-12)
    # What the project leaves out comes from the default camera; nulls count as left out.
    eye, _, _ = _camera_position(target, {"azimuth_deg": None, "distance_m": 2.0}, 5.0)
    np.testing.assert_allclose(eye, target + 2.0 * world_view(35.0, 12.0)[0], atol=1e-12)
