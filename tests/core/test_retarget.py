"""Positions -> canonical rotations: exact on rigid canonical motion, continuous quaternions."""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.retarget import fk_error, retarget
from sketchanim.core.skeleton import CANONICAL, CANONICAL_INDEX, Motion, canonical_skeleton, world_positions


def _random_motion(f=60, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, f)[:, None, None]
    # Smooth rotations (with twist) of up to ~50 degrees about random axes.
    axes = rng.normal(size=(1, 18, 3))
    rv = 0.9 * np.sin(t + rng.uniform(0, 6, size=(1, 18, 1))) * axes / np.linalg.norm(axes, axis=-1, keepdims=True)
    rot = quat.from_rotvec(rv)
    root = np.stack([np.sin(t[:, 0, 0]), 0.9 + 0.05 * np.cos(t[:, 0, 0]), 0.3 * t[:, 0, 0]], axis=-1)
    sk = canonical_skeleton(CANONICAL.offsets * scale)
    return Motion(sk, rot, root, 60.0)


def test_rigid_canonical_motion_is_reproduced_exactly():
    m = _random_motion()
    p = world_positions(m)
    rt = retarget(p, 60.0)
    assert rt.mean_error < 1e-6 and rt.max_error < 1e-5
    assert rt.motion.fps == 60.0
    assert np.allclose(fk_error(rt.motion, p), 0.0, atol=1e-5)
    # Bone lengths are the clip's own.
    assert np.allclose(np.linalg.norm(rt.motion.skeleton.offsets[1:], axis=-1),
                       np.linalg.norm(CANONICAL.offsets[1:], axis=-1))


def test_offsets_follow_the_clip_size():
    m = _random_motion(scale=1.2, seed=3)
    rt = retarget(world_positions(m), 30.0)
    k = CANONICAL_INDEX["l_knee"]
    assert np.isclose(np.linalg.norm(rt.motion.skeleton.offsets[k]), 1.2 * 0.44)
    # Single-child chains keep the default rest directions (the T-pose).
    assert np.allclose(rt.motion.skeleton.offsets[CANONICAL_INDEX["l_elbow"]] / (1.2 * 0.29), [1, 0, 0])


def test_quaternions_are_unrolled_and_unit():
    rt = retarget(world_positions(_random_motion(f=200, seed=1)), 60.0)
    q = rt.motion.rotations
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0)
    assert np.all(np.sum(q[1:] * q[:-1], axis=-1) >= 0)


def test_non_rigid_positions_report_their_error():
    p = world_positions(_random_motion(seed=2)).copy()
    # A clavicle that stretches by 2 cm: the fixed shoulder offset cannot follow it exactly.
    ls, c = CANONICAL_INDEX["l_shoulder"], CANONICAL_INDEX["collar"]
    stretch = 0.02 * np.sin(np.linspace(0, 6, len(p)))[:, None]
    d = p[:, ls] - p[:, c]
    p[:, ls:ls + 3] += (stretch * d / np.linalg.norm(d, axis=-1, keepdims=True))[:, None]
    rt = retarget(p, 60.0)
    assert 1e-4 < rt.mean_error < 0.01
    assert rt.joint_mean_error[CANONICAL_INDEX["l_hand"]] > rt.joint_mean_error[CANONICAL_INDEX["l_foot"]]


def test_bad_shape_is_refused():
    with pytest.raises(ValueError, match="shape"):
        retarget(np.zeros((3, 17, 3)), 30.0)
