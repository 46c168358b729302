"""Motion and rotation curve features (paper section 5.3) on analytic curves."""

import numpy as np
import pytest

from sketchanim.core.sketch import (
    DOWN_RIGHT,
    UP_LEFT,
    UP_RIGHT,
    SketchError,
    Stroke,
    curve_frame,
    monotone_blocks,
    motion_curve,
    motion_curve_features,
    reconstruct,
    rotation_curve,
)
from sketchanim.core.skeleton import CANONICAL_INDEX

from sketch_shapes import T, figure  # noqa: E402


def arch(x0=100, x1=300, y=200, h=60, n=120):
    """A '∩' drawn left to right on screen (y down: the middle is higher, smaller y)."""
    x = np.linspace(x0, x1, n)
    return np.column_stack([x, y - h * np.sin(np.pi * (x - x0) / (x1 - x0))])


def pose_arrays():
    pose = reconstruct(figure())
    return pose.positions, pose.present


def test_arch_is_up_right_then_down_right():
    pts, origin, axes, aligned, length, blocks, codes, der, cur = motion_curve_features(arch())
    assert pts.shape == (100, 2)
    assert np.allclose(origin, [100, 200], atol=0.5)
    assert np.allclose(aligned[0], 0, atol=1e-9)
    assert aligned[-1, 0] > 190 and abs(aligned[-1, 1]) < 1
    assert codes.tolist() == [UP_RIGHT, DOWN_RIGHT]
    assert blocks[0, 0] == 0 and blocks[-1, 1] == 99 and blocks[0, 1] == blocks[1, 0]
    assert abs(blocks[0, 1] - 50) <= 3
    # Tangent: rising in the first block, falling in the second; curvature negative (clockwise).
    assert der[0, 0] > 0.5 and der[1, -1] < -0.5
    assert (cur < 0).all()
    assert der.shape == cur.shape == (2, 8)


def test_reversed_arch_runs_right_in_its_own_frame():
    # Drawn right to left: the frame's x axis follows the curve (a rotation by 180 degrees,
    # never a mirror), so the arch reads as a 'U' drawn left to right.
    _, _, axes, _, _, _, codes, _, _ = motion_curve_features(arch()[::-1])
    assert codes.tolist() == [DOWN_RIGHT, UP_RIGHT]
    assert axes[0] @ [-1, 0] > 0.99


def test_features_are_translation_and_scale_invariant():
    a = motion_curve_features(arch())
    b = motion_curve_features(arch() * 2 + [50, -30])
    assert a[6].tolist() == b[6].tolist()
    assert np.allclose(a[7], b[7], atol=0.02)   # tangent angles
    assert np.allclose(a[8], b[8], rtol=0.05, atol=0.05)  # curvature x length


def test_semicircle_curvature_times_length_is_pi():
    th = np.linspace(0, np.pi, 200)
    # Counter-clockwise on screen (y up) = clockwise in image coordinates.
    xy = np.column_stack([200 + 80 * np.cos(th), 200 - 80 * np.sin(th)])
    *_, blocks, codes, der, cur = motion_curve_features(xy)
    inner = cur[:, 1:-1]
    assert np.allclose(inner, np.pi, rtol=0.08)


def test_other_curve_in_a_given_frame():
    ref = motion_curve_features(arch())
    other = motion_curve_features(arch() + [0, 40], frame=(ref[1], ref[2]))
    assert np.allclose(other[3][:, 1], ref[3][:, 1] - 40, atol=0.5)  # 40 px lower on screen


def test_zigzag_blocks_and_jitter_merges():
    x = np.linspace(0, 300, 301)
    y = 200 - 40 * np.abs(((x / 75) % 2) - 1)  # up, down, up, down on screen
    rng = np.random.default_rng(0)
    noisy = np.column_stack([x, y + rng.normal(0, 0.3, x.size)])
    codes = motion_curve_features(noisy)[6]
    assert len(codes) == 4
    assert set(codes.tolist()) <= {UP_RIGHT, DOWN_RIGHT}


def test_monotone_blocks_codes_for_a_hook_shape():
    # Right, then back up-left: two blocks.
    a = np.column_stack([np.linspace(0, 100, 50), np.linspace(0, -20, 50)])
    b = np.column_stack([np.linspace(100, 60, 30), np.linspace(-20, 40, 30)])
    blocks, codes = monotone_blocks(np.vstack([a, b[1:]]))
    assert codes.tolist() == [DOWN_RIGHT, UP_LEFT]


def test_motion_curve_joint_nearest_bbox_centre_or_given():
    pos, present = pose_arrays()
    hand = np.array(T["l_hand"], float)
    c = motion_curve(arch(hand[0] - 40, hand[0] + 40, hand[1] + 10, 20), pos, present)
    assert c.joint == "l_hand" and not c.joint_given
    c2 = motion_curve(arch(), pos, present, joint="head")
    assert c2.joint == "head" and c2.joint_given
    assert np.allclose(c.to_frame(c.points), c.aligned)


def test_rotation_curve_radii_tilt_and_angle():
    pos, present = pose_arrays()
    centre = np.array(T["pelvis"], float) + [3, 2]
    th = np.linspace(0, 1.5 * np.pi, 150)  # three quarters, counter-clockwise on screen
    xy = np.column_stack([centre[0] + 60 * np.cos(th), centre[1] - 30 * np.sin(th)])
    r = rotation_curve(xy, pos, present)
    assert r.joint == "pelvis"
    assert np.allclose(r.centre, centre, atol=1.5)
    assert np.allclose(r.radii, [60, 30], rtol=0.05)
    assert r.axis_angle == pytest.approx(0, abs=0.05) or r.axis_angle == pytest.approx(np.pi, abs=0.05)
    assert r.tilt == pytest.approx(np.arccos(0.5), abs=0.05)
    assert r.angle == pytest.approx(1.5 * np.pi, abs=0.1)
    assert np.allclose(np.linalg.norm(r.normals, axis=1), 1)
    # Tilted about the (horizontal) major axis: the normals lean up or down, not sideways.
    assert np.allclose(np.abs(r.normals[:, 1]), np.sin(r.tilt), atol=0.05)
    assert np.allclose(r.normals[:, 0], 0, atol=0.05)
    # Clockwise drawing: negative angle, flipped normals.
    r2 = rotation_curve(xy[::-1], pos, present)
    assert r2.angle == pytest.approx(-1.5 * np.pi, abs=0.1)
    assert np.allclose(r2.normals, -r.normals, atol=0.05)


def test_full_circle_rotation_faces_the_camera():
    pos, present = pose_arrays()
    th = np.linspace(0, 2 * np.pi, 120)
    xy = np.column_stack([T["l_hand"][0] + 40 * np.cos(th), T["l_hand"][1] + 40 * np.sin(th)])
    r = rotation_curve(xy, pos, present, joint="l_elbow")
    assert r.joint == "l_elbow" and r.joint_given
    assert r.tilt == pytest.approx(0, abs=0.2)
    assert abs(r.angle) == pytest.approx(2 * np.pi, abs=0.1)
    assert abs(r.normals[0, 2]) > 0.98


def test_curves_through_reconstruct():
    hand = np.array(T["r_hand"], float)
    strokes = figure() + [Stroke("motion", arch(hand[0] - 30, hand[0] + 30, hand[1], 15)),
                          Stroke("rotation", np.column_stack(
                              [300 + 30 * np.cos(np.linspace(0, 4, 60)),
                               400 + 15 * np.sin(np.linspace(0, 4, 60))]), joint="l_hip")]
    pose = reconstruct(strokes)
    assert [c.joint for c in pose.motion_curves] == ["r_hand"]
    assert [c.joint for c in pose.rotation_curves] == ["l_hip"]
    assert pose.rotation_curves[0].joint_given
    assert pose.present[CANONICAL_INDEX["r_hand"]]


def test_curve_errors():
    pos, present = pose_arrays()
    with pytest.raises(SketchError, match="dot"):
        motion_curve(np.array([[1.0, 1.0]] * 3), pos, present)
    with pytest.raises(SketchError, match="stroke 7 \\(rotation\\)"):
        reconstruct(figure() + [Stroke("motion", arch()), Stroke("rotation", np.array([[1.0, 2.0], [np.nan, 1]]))])


def test_curve_frame_axes_are_orthonormal():
    _, axes = curve_frame(arch())
    assert np.allclose(axes @ axes.T, np.eye(2), atol=1e-9)
    assert np.linalg.det(axes) == pytest.approx(1.0)


def test_edge_on_rotation_curve_is_finite():
    pos, present = pose_arrays()
    rng = np.random.default_rng(2)
    x = np.linspace(250, 350, 60)
    xy = np.column_stack([x, 400 + rng.normal(0, 0.2, x.size)])
    r = rotation_curve(xy, pos, present)
    assert np.isfinite(r.angle) and abs(r.angle) < 2 * np.pi
    assert r.tilt > np.deg2rad(70)
    assert np.isfinite(r.normals).all()
