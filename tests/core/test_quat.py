"""Quaternion identities, checked against scipy.spatial.transform."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from sketchanim.core import quat

RNG = np.random.default_rng(7)


def rand_q(*shape):
    return quat.normalize(RNG.normal(size=shape + (4,)))


def to_sp(q):
    return Rotation.from_quat(q.reshape(-1, 4)[:, [1, 2, 3, 0]])


def test_mul_matches_scipy_composition():
    a, b = rand_q(50), rand_q(50)
    got = quat.to_matrix(quat.mul(a, b))
    want = (to_sp(a) * to_sp(b)).as_matrix()
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_rotate_matches_scipy_and_broadcasts():
    q = rand_q(5, 1)
    v = RNG.normal(size=(5, 7, 3))
    got = quat.rotate(q, v)
    for i in range(5):
        np.testing.assert_allclose(got[i], to_sp(q[i]).apply(v[i]), atol=1e-12)


def test_inverse_and_conjugate():
    q = rand_q(20)
    np.testing.assert_allclose(quat.mul(q, quat.inv(q)), quat.identity((20,)), atol=1e-12)
    np.testing.assert_allclose(quat.inv(q), quat.conj(q), atol=1e-12)
    nonunit = q * 3.0
    np.testing.assert_allclose(quat.mul(nonunit, quat.inv(nonunit)), quat.identity((20,)), atol=1e-12)


@pytest.mark.parametrize("order", quat.ORDERS)
def test_euler_round_trip_and_scipy_convention(order):
    angles = RNG.uniform(-80, 80, size=(30, 3))
    q = quat.from_euler(angles, order)
    # Intrinsic product R = R_order[0] @ R_order[1] @ R_order[2], as BVH channels compose.
    mats = [Rotation.from_euler(ax, angles[:, k:k + 1], degrees=True).as_matrix() for k, ax in enumerate(order)]
    want = mats[0] @ mats[1] @ mats[2]
    np.testing.assert_allclose(quat.to_matrix(q), want, atol=1e-12)
    np.testing.assert_allclose(quat.to_euler(q, order), angles, atol=1e-9)


def test_matrix_round_trip():
    q = quat.unroll_to_positive(rand_q(3, 4))
    np.testing.assert_allclose(quat.unroll_to_positive(quat.from_matrix(quat.to_matrix(q))), q, atol=1e-12)


def test_slerp_matches_scipy():
    a, b = rand_q(), rand_q()
    ts = np.linspace(0, 1, 11)
    got = quat.slerp(np.broadcast_to(a, (11, 4)), np.broadcast_to(b, (11, 4)), ts)
    key = Rotation.concatenate([to_sp(a), to_sp(b)])
    want = Slerp([0, 1], key)(ts).as_matrix()
    np.testing.assert_allclose(quat.to_matrix(got), want, atol=1e-10)
    np.testing.assert_allclose(quat.slerp(a, b, 0.0), a if a @ b >= 0 else a, atol=1e-12)


def test_slerp_takes_shorter_arc_and_handles_equal_inputs():
    a = quat.from_axis_angle([0, 1, 0], 0.1)
    b = -quat.from_axis_angle([0, 1, 0], 0.3)  # same rotation as +, other hemisphere
    mid = quat.slerp(a, b, 0.5)
    assert quat.angle_between(mid, quat.from_axis_angle([0, 1, 0], 0.2)) < 1e-9
    np.testing.assert_allclose(quat.slerp(a, a, 0.3), a, atol=1e-12)


def test_log_exp_and_rotvec_match_scipy():
    q = rand_q(40)
    np.testing.assert_allclose(quat.exp(quat.log(q)), q, atol=1e-12)
    rv = quat.to_rotvec(q)
    np.testing.assert_allclose(rv, to_sp(q).as_rotvec(), atol=1e-10)
    np.testing.assert_allclose(quat.to_matrix(quat.from_rotvec(rv)), to_sp(q).as_matrix(), atol=1e-12)
    assert np.allclose(quat.exp(np.zeros(3)), [1, 0, 0, 0])


def test_unroll_makes_sequence_continuous():
    base = quat.from_axis_angle([0, 0, 1], np.linspace(0, 6 * np.pi, 200))
    flipped = base * np.where(RNG.random(200) < 0.5, -1.0, 1.0)[:, None]
    u = quat.unroll(flipped)
    assert np.all(np.sum(u[1:] * u[:-1], axis=-1) > 0)
    np.testing.assert_allclose(np.abs(np.sum(u * base, axis=-1)), 1.0, atol=1e-12)
    # Along another axis too ([J, F, 4] with axis=1).
    u2 = quat.unroll(np.stack([flipped, flipped]), axis=1)
    np.testing.assert_allclose(u2[0], u, atol=0)


def test_between_and_axis_angle():
    u = RNG.normal(size=(10, 3))
    v = RNG.normal(size=(10, 3))
    q = quat.between(u, v)
    r = quat.rotate(q, u)
    np.testing.assert_allclose(r / np.linalg.norm(r, axis=-1, keepdims=True), v / np.linalg.norm(v, axis=-1, keepdims=True), atol=1e-10)
    opp = quat.between(np.array([0.0, 1.0, 0.0]), np.array([0.0, -1.0, 0.0]))
    np.testing.assert_allclose(quat.rotate(opp, np.array([0.0, 1.0, 0.0])), [0, -1, 0], atol=1e-12)
    axis, angle = quat.to_axis_angle(quat.from_axis_angle([0, 2, 0], 1.2))
    np.testing.assert_allclose(axis, [0, 1, 0], atol=1e-12)
    assert abs(angle - 1.2) < 1e-12


def test_yaw_of_turn_about_vertical():
    q = quat.from_axis_angle([0, 1, 0], np.radians([0, 30, 90, -120]))
    np.testing.assert_allclose(np.degrees(quat.yaw(q)), [0, 30, 90, -120], atol=1e-9)


def test_bad_order_is_rejected():
    with pytest.raises(ValueError, match="rotation order"):
        quat.from_euler(np.zeros(3), "XYX")
