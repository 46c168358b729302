"""The compiled (numba) fast paths of core agree with their numpy references.

forward_kinematics and the retargeting joint loop must be bit-identical to the numpy code
they replace; Horn's quaternion Kabsch must find the same rotation as the SVD.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sketchanim.core import quat, retarget as rt, skeleton as sk
from sketchanim.core.skeleton import CANONICAL, Motion, Skeleton, canonical_skeleton, forward_kinematics


def _motion(f=50, j=12, seed=0, translations=False):
    rng = np.random.default_rng(seed)
    parents = np.array([-1] + [int(rng.integers(0, k)) for k in range(1, j)])
    skel = Skeleton(tuple(f"j{k}" for k in range(j)), parents, rng.normal(size=(j, 3)), ("ZYX",) * j)
    rot = quat.normalize(rng.normal(size=(f, j, 4)))
    tr = rng.normal(size=(f, j, 3)) if translations else None
    return Motion(skel, rot, rng.normal(size=(f, 3)), 30.0, tr)


@pytest.mark.parametrize("translations", [False, True])
def test_fk_kernel_is_bit_identical_to_numpy(translations):
    m = _motion(translations=translations)
    g_ref, p_ref = sk._forward_kinematics_np(m)
    g, p = forward_kinematics(m)
    assert g.tobytes() == g_ref.tobytes() and p.tobytes() == p_ref.tobytes()


def test_fk_joint_subset_matches_full_columns():
    m = _motion(j=20, seed=3)
    sel = [19, 4, 0, 7]
    g, p = forward_kinematics(m, sel)
    g_all, p_all = forward_kinematics(m)
    assert p.shape == (m.n_frames, 4, 3) and g.shape == (m.n_frames, 4, 4)
    np.testing.assert_array_equal(p, p_all[:, sel])
    np.testing.assert_array_equal(sk.world_positions(m, sel), p_all[:, sel])
    with pytest.raises(IndexError):
        forward_kinematics(m, [20])


def test_horn_matches_svd_kabsch_including_planar_children():
    rng = np.random.default_rng(1)
    f = 400
    rot = Rotation.random(f, random_state=2).as_matrix()
    w = np.array([5.0, 4.0, 4.0])
    for rest in (rng.normal(size=(3, 3)),
                 np.array([[0.0, 1.0, 0.0], [0.1, -0.05, 0.0], [-0.1, -0.05, 0.0]])):  # spine and hips in a plane
        vecs = np.einsum("fij,kj->fki", rot, rest) + 0.02 * rng.normal(size=(f, 3, 3))
        ref = rt._kabsch_svd(rest, vecs, w)
        got = rt._kabsch(rest, vecs, w)
        assert np.abs(got - ref).max() < 1e-12
        np.testing.assert_allclose(np.linalg.det(got), 1.0, atol=1e-12)


def test_local_rotation_kernel_matches_numpy_reference(monkeypatch):
    rng = np.random.default_rng(5)
    rot = quat.normalize(rng.normal(size=(40, 18, 4)) * [3.0, 1, 1, 1])
    p = sk.world_positions(Motion(canonical_skeleton(), rot, rng.normal(size=(40, 3)), 30.0))
    p[3, 4] = p[3, 3] - (p[3, 4] - p[3, 3])  # a bone turned onto the opposite of its rest direction
    a = rt.retarget(p, 30.0)
    monkeypatch.setattr(rt._local_kernel, "get", lambda: None)
    b = rt.retarget(p, 30.0)
    np.testing.assert_allclose(a.motion.rotations, b.motion.rotations, rtol=0, atol=1e-13)
    assert a.mean_error == pytest.approx(b.mean_error, abs=1e-13)
    assert CANONICAL.n_joints == 18


def test_kernels_fall_back_to_numpy_when_disabled(monkeypatch):
    """With the JIT off every caller takes its numpy path and gets the same numbers."""
    m = _motion(seed=9)
    angles = np.random.default_rng(2).uniform(-200, 200, (30, 3))
    fast_fk, fast_e = forward_kinematics(m), quat.from_euler(angles, "ZXY")
    from numba.core import config

    monkeypatch.setattr(config, "DISABLE_JIT", True)
    assert sk._fk_kernel.get() is None and quat._euler_kernel.get() is None
    slow_fk, slow_e = forward_kinematics(m), quat.from_euler(angles, "ZXY")
    assert fast_fk[1].tobytes() == slow_fk[1].tobytes() and fast_e.tobytes() == slow_e.tobytes()
