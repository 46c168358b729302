"""Camera conventions: azimuth/elevation, image y down, principal views, the reference search."""

import numpy as np
import pytest

from sketchanim.core import camera as cam
from sketchanim.core.skeleton import CANONICAL, CANONICAL_INDEX

J = CANONICAL_INDEX
REST = CANONICAL.rest_positions() - CANONICAL.rest_positions()[0]


def test_front_view_left_hand_on_image_right_head_up():
    p = cam.project(REST, 0.0, 0.0)
    # the character's left (+X) is on the image right when we face it
    assert p[J["l_hand"], 0] == pytest.approx(0.73)
    assert p[J["r_hand"], 0] == pytest.approx(-0.73)
    # image y points down: the head is above (smaller y than) the pelvis, the feet below
    assert p[J["head"], 1] == pytest.approx(-(0.12 + 0.14 + 0.17 + 0.08 + 0.17))
    assert p[J["l_foot"], 1] == pytest.approx(0.03 + 0.44 + 0.43)


def test_back_view_mirrors_x():
    p = cam.project(REST, np.pi, 0.0)
    assert p[J["l_hand"], 0] == pytest.approx(-0.73)
    assert p[J["head"], 1] < 0


def test_left_view_sees_the_depth_axis():
    # camera on the character's left (+X): its facing direction (+Z) points to the image right
    pts = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    p = cam.project(pts, np.pi / 2, 0.0)
    np.testing.assert_allclose(p, [[-1.0, 0.0], [0.0, 0.0]], atol=1e-12)
    p = cam.project(pts, -np.pi / 2, 0.0)  # from the right side
    np.testing.assert_allclose(p, [[1.0, 0.0], [0.0, 0.0]], atol=1e-12)


def test_top_view_front_at_image_bottom():
    p = cam.project(REST, 0.0, np.pi / 2)
    # from above the head and pelvis coincide; +Z (the front) is at the image bottom (y down)
    assert p[J["head"]] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert cam.project(np.array([0.0, 0.0, 1.0]), 0.0, np.pi / 2) == pytest.approx([0.0, 1.0])
    assert p[J["l_hand"], 0] == pytest.approx(0.73)


def test_axes_orthonormal_and_view_direction():
    az = np.radians([10.0, -120.0, 33.0])
    el = np.radians([0.0, 45.0, -70.0])
    r, u, v = cam.camera_axes(az, el)
    for a, b in ((r, u), (r, v), (u, v)):
        np.testing.assert_allclose((a * b).sum(-1), 0.0, atol=1e-12)
    for a in (r, u, v):
        np.testing.assert_allclose(np.linalg.norm(a, axis=-1), 1.0)
    # positive elevation: the camera is above the subject
    assert v[1, 1] > 0 and v[2, 1] < 0
    # right-handed image frame: right x up = toward the camera
    np.testing.assert_allclose(np.cross(r, u), v, atol=1e-12)


def test_principal_views_and_schedule():
    names = [v[0] for v in cam.PRINCIPAL_VIEWS]
    assert names == ["front", "back", "left", "right", "top", "bottom"]
    assert cam.VIEW_PENALTY[names.index("top")] > 0 and cam.VIEW_PENALTY[names.index("front")] == 0
    np.testing.assert_allclose(np.degrees(cam.REFINE_STEPS[:3]), [45.0, 22.5, 11.25])


def test_reference_refinement_finds_a_smooth_optimum():
    # error = angular distance to a target camera's view and image-right directions (like an
    # upright sketch, the image orientation matters even at the poles): the search lands on it
    target = np.radians([[37.0, 21.0], [-150.0, -12.0], [100.0, 55.0]])
    tr, _, tv = cam.camera_axes(target[:, 0], target[:, 1])

    def err(az, el):
        r, _, v = cam.camera_axes(az, el)
        a = np.arccos(np.clip((v * tv).sum(-1), -1, 1)) + np.arccos(np.clip((r * tr).sum(-1), -1, 1))
        return a / (2 * np.pi), np.zeros(len(az), int)

    e, az, el, _ = cam.refine_reference(err, 3)
    assert np.degrees(e * 2 * np.pi).max() < 3.0
    a, l = cam.canonical_camera(az, el)
    np.testing.assert_allclose(np.degrees(a), np.degrees(target[:, 0]), atol=2.0)
    np.testing.assert_allclose(np.degrees(l), np.degrees(target[:, 1]), atol=2.0)
