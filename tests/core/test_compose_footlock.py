"""Foot contacts, lock corrections and the two-bone IK used through blends."""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.core import footlock, quat
from sketchanim.core.skeleton import CANONICAL, CANONICAL_INDEX, Motion, forward_kinematics

L_HIP, L_KNEE, L_FOOT = (CANONICAL_INDEX[n] for n in ("l_hip", "l_knee", "l_foot"))


def _bent_motion(n=40, seed=0) -> Motion:
    rng = np.random.default_rng(seed)
    rot = quat.identity((n, 18))
    # Hips flexed forward, knees bent backward by varying amounts, a little noise elsewhere.
    rot[:, L_HIP] = quat.from_axis_angle([1.0, 0, 0], -rng.uniform(0.2, 0.8, n))
    rot[:, L_KNEE] = quat.from_axis_angle([1.0, 0, 0], rng.uniform(0.3, 1.2, n))
    rot[:, 0] = quat.from_axis_angle([0, 1.0, 0], rng.uniform(-1, 1, n))
    root = np.column_stack([rng.uniform(-1, 1, n), np.full(n, 0.9), rng.uniform(-1, 1, n)])
    return Motion(CANONICAL, rot, root, 30.0)


def test_two_bone_ik_reaches_reachable_targets_and_keeps_the_foot_orientation():
    m = _bent_motion()
    grot, gpos = forward_kinematics(m)
    rng = np.random.default_rng(1)
    targets = np.zeros((m.n_frames, 2, 3))
    targets[:, 0] = gpos[:, L_FOOT] + rng.uniform(-0.06, 0.06, (m.n_frames, 3))
    targets[:, 1] = gpos[:, CANONICAL_INDEX["r_foot"]]
    active = np.zeros((m.n_frames, 2), bool)
    active[:, 0] = True
    out = footlock.apply_foot_targets(m, targets, active)
    g2, p2 = forward_kinematics(out)
    reach = np.linalg.norm(CANONICAL.offsets[L_KNEE]) + np.linalg.norm(CANONICAL.offsets[L_FOOT])
    # Reachable: within the leg's length less the margin IK leaves unstretched.
    ok = np.linalg.norm(targets[:, 0] - gpos[:, L_HIP], axis=-1) < (1 - footlock.CONTACT["reach_margin"]) * reach - 1e-3
    assert ok.sum() > 30
    np.testing.assert_allclose(p2[ok, L_FOOT], targets[ok, 0], atol=1e-9)
    # Bone lengths come from the skeleton; the hip stays; the foot keeps its world rotation.
    np.testing.assert_allclose(p2[:, L_HIP], gpos[:, L_HIP], atol=1e-12)
    assert np.all(quat.angle_between(g2[:, L_FOOT], grot[:, L_FOOT]) < 1e-6)  # arccos resolution
    # The untouched leg and the rest of the body are as they were.
    keep = [j for j in range(18) if j not in (L_HIP, L_KNEE, L_FOOT)]
    np.testing.assert_allclose(out.rotations[:, keep], m.rotations[:, keep], atol=0)
    # The knee bends the same way (forward of the hip-foot line, like the input's).
    def side(p):
        knee_off = p[:, L_KNEE] - p[:, L_HIP]
        foot_off = p[:, L_FOOT] - p[:, L_HIP]
        lateral = quat.rotate(m.rotations[:, 0], np.array([1.0, 0, 0]))
        return np.sum(np.cross(foot_off, knee_off) * lateral, axis=-1)
    assert np.all(np.sign(side(p2)) == np.sign(side(gpos)))


def test_two_bone_ik_out_of_reach_stretches_towards_the_target():
    hip = np.zeros((1, 3))
    knee = np.array([[0.0, -0.4, 0.05]])
    foot = np.array([[0.0, -0.8, 0.0]])
    target = np.array([[0.0, -2.0, 0.0]])
    q_hip, q_knee = footlock.two_bone_ik(hip, knee, foot, target, np.array([[1.0, 0, 0]]))
    new_knee = quat.rotate(q_hip, knee)
    new_foot = new_knee + quat.rotate(quat.mul(q_hip, q_knee), foot - knee)
    a = np.linalg.norm(knee)
    b = np.linalg.norm(foot - knee)
    assert np.linalg.norm(new_foot) == pytest.approx(a + b, abs=1e-3)
    np.testing.assert_allclose(new_foot[0] / np.linalg.norm(new_foot), [0, -1, 0], atol=1e-9)


def test_contacts_from_height_and_speed():
    n, fps, h = 60, 30.0, 1.4
    pos = np.zeros((n, 18, 3))
    # Left foot planted at 5 cm; right foot swings forward at 1 m/s, 20 cm up in the middle.
    pos[:, CANONICAL_INDEX["l_foot"], 1] = 0.05
    pos[:, CANONICAL_INDEX["r_foot"], 2] = np.arange(n) / fps
    pos[:, CANONICAL_INDEX["r_foot"], 1] = 0.05 + 0.2 * (np.arange(n) > 20) * (np.arange(n) < 40)
    c = footlock.detect_contacts(pos, fps, h, 0.0)
    assert c[:, 0].all() and not c[:, 1].any()
    assert footlock.floor_height(pos) == pytest.approx(0.05)
    s = footlock.foot_sliding(pos, np.ones((n, 2), bool), fps)
    np.testing.assert_allclose(s, [0.0, 1.0], atol=1e-9)
    assert np.isnan(footlock.foot_sliding(pos, np.zeros((n, 2), bool), fps)).all()


def test_clean_runs_fills_flicker_and_drops_blips():
    fps = 100.0
    m = np.zeros((60, 2), bool)
    m[5:20, 0] = True
    m[23:40, 0] = True  # a 3-frame hole: filled
    m[50:52, 1] = True  # a 2-frame blip: dropped
    out = footlock.clean_runs(m, fps)
    assert out[5:40, 0].all() and not out[:5, 0].any() and not out[40:, 0].any()
    assert not out[:, 1].any()


def test_lock_targets_hold_the_foot_and_vanish_at_the_blend_ends():
    n, fps = 90, 60.0
    feet = np.zeros((n, 2, 3))
    feet[:, 0, 0] = np.linspace(0, 0.3, n)  # left foot slides 30 cm through the blend
    feet[:, 1, 2] = np.linspace(0, 0.2, n)
    both = np.zeros((n, 2), bool)
    both[20:60, 0] = True  # a run inside the blend
    both[:30, 1] = True  # a run from the blend's start
    corr = footlock.lock_targets(feet, both, fps)
    locked = feet[..., [0, 2]] + corr
    # Held: no motion within the runs.
    np.testing.assert_allclose(np.diff(locked[20:60, 0], axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.diff(locked[:30, 1], axis=0), 0.0, atol=1e-12)
    # The run touching the blend's start is held where the blend starts: zero there.
    np.testing.assert_allclose(corr[0, 1], 0.0, atol=1e-12)
    # Corrections fade to zero before the ends and change smoothly.
    np.testing.assert_allclose(corr[-1], 0.0, atol=1e-12)
    assert np.abs(np.diff(corr, axis=0)).max() < 0.02


def test_lock_never_jumps_where_a_run_starts_next_to_the_blend_start():
    """A foot planted in both inputs 60 cm apart, its contact run starting 4 frames into the
    blend and held to the blend's end: holding it would need 60 cm in 4 frames (the 22 m/s of
    a CMU pair). The correction changes by at most max_correction_speed / fps per frame, from
    and to zero beyond the blend, and where it does have room it still holds the foot."""
    n, fps = 54, 120.0
    step = footlock.CONTACT["max_correction_speed"] / fps
    feet = np.zeros((n, 2, 3))
    feet[:, 0, 0] = np.linspace(0.0, -0.6, n)  # the blend drags the left foot 60 cm
    feet[:, 1, 2] = np.linspace(0.0, 0.05, n)  # the right foot slides 5 cm
    both = np.zeros((n, 2), bool)
    both[4:, 0] = True
    both[20:40, 1] = True
    corr = footlock.lock_targets(feet, both, fps)
    padded = np.concatenate([np.zeros((1, 2, 2)), corr, np.zeros((1, 2, 2))])
    per_frame = np.linalg.norm(np.diff(padded, axis=0), axis=-1)
    assert per_frame.max() <= step * (1 + 1e-9)
    # The locked foot moves no faster than the blend's foot plus that limit.
    locked = feet[..., [0, 2]] + corr
    v_plain = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1)
    v_locked = np.linalg.norm(np.diff(locked, axis=0), axis=-1)
    assert np.all(v_locked <= v_plain + step * (1 + 1e-9))
    # The right foot's run has room to fade: it is held still.
    np.testing.assert_allclose(np.diff(locked[20:40, 1], axis=0), 0.0, atol=1e-12)


def test_limit_rate_bounds_hostile_corrections():
    rng = np.random.default_rng(7)
    for _ in range(50):
        c = rng.normal(0.0, 1.0, (rng.integers(1, 40), 2))
        out = footlock.limit_rate(c, 0.01)
        padded = np.concatenate([np.zeros((1, 2)), out, np.zeros((1, 2))])
        assert np.linalg.norm(np.diff(padded, axis=0), axis=-1).max() <= 0.01 * (1 + 1e-9)
    small = np.full((10, 2), 1e-3)
    np.testing.assert_array_equal(footlock.limit_rate(small, 0.01), small)  # within bounds: kept
