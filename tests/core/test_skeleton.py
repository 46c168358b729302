"""Skeleton / Motion checks and forward kinematics."""

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.skeleton import (
    CANONICAL,
    CANONICAL_NAMES,
    MIRROR_INDEX,
    Motion,
    Skeleton,
    forward_kinematics,
    world_positions,
)


def chain():
    return Skeleton(("a", "b", "c"), [-1, 0, 1], [[0, 0, 0], [0, 1, 0], [0, 1, 0]])


def test_shape_checks_name_the_field():
    with pytest.raises(ValueError, match="offsets"):
        Skeleton(("a", "b"), [-1, 0], [[0, 0, 0]])
    with pytest.raises(ValueError, match="duplicate"):
        Skeleton(("a", "a"), [-1, 0], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="parents"):
        Skeleton(("a", "b"), [-1, 1], np.zeros((2, 3)))
    sk = chain()
    with pytest.raises(ValueError, match="rotations"):
        Motion(sk, np.zeros((4, 2, 4)), np.zeros((4, 3)), 30)
    with pytest.raises(ValueError, match="root_positions"):
        Motion(sk, quat.identity((4, 3)), np.zeros((3, 3)), 30)
    with pytest.raises(ValueError, match="fps"):
        Motion(sk, quat.identity((4, 3)), np.zeros((4, 3)), 0)


def test_frozen_and_read_only():
    sk = chain()
    with pytest.raises(Exception):
        sk.names = ("x",)
    with pytest.raises(ValueError):
        sk.offsets[0, 0] = 1.0


def test_fk_chain_rotation():
    sk = chain()
    rot = quat.identity((1, 3))
    rot[0, 1] = quat.from_axis_angle([0, 0, 1], np.pi / 2)  # b turns c's bone to -x
    m = Motion(sk, rot, [[1.0, 0.0, 0.0]], 30)
    grot, pos = forward_kinematics(m)
    np.testing.assert_allclose(pos[0], [[1, 0, 0], [1, 1, 0], [0, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(grot[0, 2], rot[0, 1], atol=1e-12)


def test_fk_translations_override_offsets():
    sk = chain()
    tr = np.broadcast_to(np.array([[0, 0, 0], [0, 2, 0], [0, 0, 3]], float), (2, 3, 3))
    m = Motion(sk, quat.identity((2, 3)), np.zeros((2, 3)), 30, translations=tr)
    np.testing.assert_allclose(world_positions(m)[1], [[0, 0, 0], [0, 2, 0], [0, 2, 3]])


def test_canonical_rest_pose_faces_plus_z_left_is_plus_x():
    rest = CANONICAL.rest_positions()
    idx = {n: i for i, n in enumerate(CANONICAL_NAMES)}
    assert len(CANONICAL_NAMES) == 18
    assert rest[idx["head"], 1] > rest[idx["pelvis"], 1] > rest[idx["l_foot"], 1]
    assert rest[idx["l_hand"], 0] > 0 > rest[idx["r_hand"], 0]
    # head joint is the head centre, the foot joint the ankle: about 90% of stature
    assert 1.5 < rest[idx["head"], 1] - rest[idx["l_foot"], 1] < 1.7
    # Mirror permutation swaps sides and is an involution.
    assert CANONICAL_NAMES[MIRROR_INDEX[idx["l_knee"]]] == "r_knee"
    np.testing.assert_array_equal(MIRROR_INDEX[MIRROR_INDEX], np.arange(18))
