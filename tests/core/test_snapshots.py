"""Significant-frame selection and body-frame normalisation (core/snapshots.py)."""

import os
import subprocess
import sys

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core import snapshots as snap
from sketchanim.core.skeleton import CANONICAL_INDEX, Motion, canonical_skeleton, world_positions

X, Y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])


def random_walk(n_frames=600, seed=0, step=0.03):
    """A canonical motion with random-walk rotations (radians per frame ~ step)."""
    rng = np.random.default_rng(seed)
    rot = quat.from_rotvec(np.cumsum(rng.normal(0.0, step, (n_frames, 18, 3)), axis=0))
    root = np.cumsum(rng.normal(0.0, 0.01, (n_frames, 3)), axis=0) + [0.0, 0.95, 0.0]
    return Motion(canonical_skeleton(), rot, root, 120.0)


def still(n_frames):
    return quat.identity((n_frames, 18))


def test_kernel_matches_numpy_reference():
    for seed, (mean_deg, max_deg) in enumerate([(15, 45), (5, 20), (30, 90)]):
        m = random_walk(800, seed)
        q = snap.angle_quaternions(m.rotations)
        ref = snap._select_reference(q, np.radians(mean_deg), np.radians(max_deg))
        got = snap.select_frames(m.rotations, mean_deg=mean_deg, max_deg=max_deg)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, ref)
        assert got[0] == 0 and np.all(np.diff(got) > 0)
        assert 1 < len(got) < 800


def test_still_and_single_frame_keep_only_the_first():
    np.testing.assert_array_equal(snap.select_frames(still(50)), [0])
    np.testing.assert_array_equal(snap.select_frames(still(1)), [0])


def test_mean_threshold_counts_the_measured_joints():
    # Every joint turns 0.7 degrees per frame about X: the mean since the last kept frame is
    # 0.7 k degrees after k frames, so a frame is kept every 22 frames (15.4 > 15 > 14.7).
    n = 100
    rot = np.repeat(quat.from_axis_angle(X, np.radians(0.7 * np.arange(n)))[:, None], 18, axis=1)
    np.testing.assert_array_equal(snap.select_frames(rot), np.arange(0, n, 22))
    # A lower threshold keeps more (4.9 > 4.5 > 4.2).
    np.testing.assert_array_equal(snap.select_frames(rot, mean_deg=4.5, max_deg=45), np.arange(0, n, 7))


def test_single_joint_threshold_and_leaves_ignored():
    n = 91
    ramp = quat.from_axis_angle(X, np.radians(0.7 * np.arange(n)))  # 0..63 degrees
    rot = still(n)
    rot[:, CANONICAL_INDEX["l_knee"]] = ramp  # one joint: mean is ramp/13, max is ramp
    np.testing.assert_array_equal(snap.select_frames(rot), [0, 65])  # 45.5 > 45 > 44.8
    # A leaf's rotation moves no canonical joint: no snapshot, however far it turns.
    rot = still(n)
    rot[:, CANONICAL_INDEX["l_hand"]] = ramp
    rot[:, CANONICAL_INDEX["head"]] = ramp
    np.testing.assert_array_equal(snap.select_frames(rot), [0])


def test_turning_in_place_makes_no_snapshot_but_lying_down_does():
    n = 361
    turn = still(n)
    turn[:, 0] = quat.from_axis_angle(Y, np.radians(np.arange(n)))  # a full turn about +Y
    np.testing.assert_array_equal(snap.select_frames(turn), [0])
    lie = still(91)
    lie[:, 0] = quat.from_axis_angle(X, np.radians(0.7 * np.arange(91)))  # pelvis tilts 63 degrees
    np.testing.assert_array_equal(snap.select_frames(lie), [0, 65])
    # A turn while lying down is still only a heading change.
    both = quat.mul(quat.from_axis_angle(Y, np.radians(np.arange(91) * 3.0)), lie[:, 0])
    lie2 = lie.copy()
    lie2[:, 0] = both
    np.testing.assert_array_equal(snap.select_frames(lie2), [0, 65])


def test_positions_only_rule_agrees_on_turns_and_tilts():
    sk = canonical_skeleton()
    n = 91
    turn = still(n)
    turn[:, 0] = quat.from_axis_angle(Y, np.radians(np.arange(n) * 4.0))
    pos = world_positions(Motion(sk, turn, np.tile([0, 0.95, 0], (n, 1)), 30.0))
    np.testing.assert_array_equal(snap.select_frames(positions=pos), [0])
    lie = still(n)
    lie[:, 0] = quat.from_axis_angle(X, np.radians(0.7 * np.arange(n)))
    pos = world_positions(Motion(sk, lie, np.tile([0, 0.95, 0], (n, 1)), 30.0))
    # Measured in the body frame, every bone tilts with the pelvis except the four lying along
    # the tilt axis (collar->shoulders, shoulders->elbows): 9 of 13 move, the mean passes 15
    # degrees after 31 frames (0.7 * 31 * 9 / 13 = 15.02).
    np.testing.assert_array_equal(snap.select_frames(positions=pos), [0, 31, 62])


def test_thresholds_must_be_positive():
    with pytest.raises(ValueError, match="positive"):
        snap.select_frames(still(3), mean_deg=0)
    with pytest.raises(ValueError, match="rotations or positions"):
        snap.select_frames()


def test_stature_of_the_canonical_skeleton():
    sk = canonical_skeleton()
    # spine chain 0.12+0.14+0.17+0.08+0.17 plus leg 0.44+0.43
    assert snap.stature(offsets=sk.offsets) == pytest.approx(1.55)
    m = random_walk(50)
    assert snap.stature(positions=world_positions(m)) == pytest.approx(1.55, abs=1e-9)
    with pytest.raises(ValueError):
        snap.stature(offsets=np.zeros((18, 3)))


def test_rest_pose_faces_plus_z_with_yaw_zero():
    sk = canonical_skeleton()
    pos = sk.rest_positions()[None]
    assert snap.body_yaw(pos)[0] == pytest.approx(0.0)
    body, yaw, pelvis = snap.normalise(pos, [0], 1.55)
    np.testing.assert_allclose(body[0, 0], 0.0)
    np.testing.assert_allclose(pelvis[0], [0.0, 0.95, 0.0], atol=1e-7)
    assert body[0, CANONICAL_INDEX["l_hand"], 0] > 0  # the character's left is +X
    assert body[0, CANONICAL_INDEX["head"], 1] == pytest.approx((1.63 - 0.95) / 1.55, abs=1e-6)


def test_body_frame_ignores_place_heading_and_size():
    m = random_walk(300, seed=3)
    pos = world_positions(m)
    frames = snap.select_frames(m.rotations)
    body, yaw, pelvis = snap.normalise(pos, frames, snap.stature(offsets=m.skeleton.offsets))
    assert body.dtype == np.float32 and yaw.dtype == np.float32 and pelvis.dtype == np.float32
    np.testing.assert_allclose(body[:, 0], 0.0, atol=1e-7)
    # Hips level in the body frame: the hip line is along X, so facing is +Z.
    side = body[:, CANONICAL_INDEX["l_hip"]] - body[:, CANONICAL_INDEX["r_hip"]]
    np.testing.assert_allclose(side[:, 2], 0.0, atol=1e-6)
    assert np.all(side[:, 0] > 0)
    # Move, turn and scale the actor: the same body-frame poses.
    theta = 1.1
    turned = snap._rotate_y(pos * 2.0, np.full(len(pos), theta)) + [3.0, 0.0, -2.0]
    body2, yaw2, pelvis2 = snap.normalise(turned, frames, 2.0 * snap.stature(offsets=m.skeleton.offsets))
    np.testing.assert_allclose(body2, body, atol=2e-6)
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw2 - yaw - theta))), 0.0, atol=1e-5)
    # And back to the world.
    world = snap.denormalise(body, yaw, pelvis, snap.stature(offsets=m.skeleton.offsets))
    np.testing.assert_allclose(world, pos[frames], atol=1e-5)


def test_jit_off_gives_the_same_frames():
    code = (
        "import numpy as np\n"
        "from sketchanim.core import snapshots as snap, quat\n"
        "assert not snap.jit_enabled()\n"
        "rng = np.random.default_rng(5)\n"
        "rot = quat.from_rotvec(np.cumsum(rng.normal(0, 0.03, (300, 18, 3)), axis=0))\n"
        "q = snap.angle_quaternions(rot)\n"
        "a = snap.select_frames(rot)\n"
        "b = snap._select_reference(q, np.radians(15), np.radians(45))\n"
        "assert np.array_equal(a, b) and len(a) > 2, (a, b)\n"
        "print(len(a))\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    m_rot = quat.from_rotvec(np.cumsum(np.random.default_rng(5).normal(0, 0.03, (300, 18, 3)), axis=0))
    assert int(proc.stdout.strip()) == len(snap.select_frames(m_rot))
