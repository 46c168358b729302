"""Calibration to a stated subject: stature exactly the stated height, limb lengths, feet kept on
the floor (the exported BVH's scale is checked in tests/test_cli_report.py)."""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.core.calibrate import LIMBS, Calibration, CalibrationError, calibrate, limb_lengths
from sketchanim.core.skeleton import CANONICAL_INDEX, Motion, canonical_skeleton, forward_kinematics
from sketchanim.core.snapshots import stature


def _motion(frames=4):
    sk = canonical_skeleton()
    rng = np.random.default_rng(3)
    rot = np.zeros((frames, 18, 4))
    rot[..., 0] = 1.0
    rot[:, 1:, 1:] = rng.normal(0, 0.1, (frames, 17, 3))
    rot /= np.linalg.norm(rot, axis=-1, keepdims=True)
    root = np.c_[np.linspace(0, 1, frames), np.full(frames, sk.rest_positions()[0, 1]), np.zeros(frames)]
    return Motion(sk, rot, root, 30.0)


def test_stature_is_the_stated_height():
    m = _motion()
    h0 = stature(offsets=m.skeleton.offsets)
    for h in (1.80, 1.52, 2.05):
        c = calibrate(m, Calibration(h))
        assert stature(offsets=c.skeleton.offsets) == pytest.approx(h, rel=1e-12)
        # One uniform factor: every bone and the root translation scale alike, rotations stay.
        s = h / h0
        np.testing.assert_allclose(c.skeleton.offsets, np.asarray(m.skeleton.offsets) * s, rtol=1e-12)
        np.testing.assert_allclose(c.root_positions, m.root_positions * s, rtol=1e-12)
        np.testing.assert_array_equal(c.rotations, m.rotations)
        np.testing.assert_allclose(forward_kinematics(c)[1], forward_kinematics(m)[1] * s, rtol=1e-9, atol=1e-12)


def test_limb_lengths_are_set_and_stature_kept():
    m = _motion()
    cal = Calibration(1.80, {"upper_arm": 0.31, "thigh": 0.47, "l_forearm": 0.26})
    c = calibrate(m, cal)
    n = np.linalg.norm(c.skeleton.offsets, axis=-1)
    assert n[CANONICAL_INDEX["l_elbow"]] == pytest.approx(0.31) and n[CANONICAL_INDEX["r_elbow"]] == pytest.approx(0.31)
    assert n[CANONICAL_INDEX["l_knee"]] == pytest.approx(0.47) and n[CANONICAL_INDEX["r_knee"]] == pytest.approx(0.47)
    assert n[CANONICAL_INDEX["l_hand"]] == pytest.approx(0.26)
    assert n[CANONICAL_INDEX["r_hand"]] != pytest.approx(0.26)
    assert stature(offsets=c.skeleton.offsets) == pytest.approx(1.80, rel=1e-12)
    assert limb_lengths(c.skeleton.offsets)["thigh"] == pytest.approx(0.47)
    # The feet stay on the floor: the rest foot height is unchanged relative to the root.
    rest = c.skeleton.rest_positions()
    leg = rest[0, 1] - rest[CANONICAL_INDEX["l_foot"], 1]
    rest0 = m.skeleton.rest_positions()
    leg0 = rest0[0, 1] - rest0[CANONICAL_INDEX["l_foot"], 1]
    np.testing.assert_allclose(c.root_positions, m.root_positions * leg / leg0)
    assert set(limb_lengths(m.skeleton.offsets)) == set(LIMBS)


def test_bad_calibrations_are_clear_errors():
    with pytest.raises(CalibrationError, match="between 0.2 and 3.5"):
        Calibration(18.0)
    with pytest.raises(CalibrationError, match="unknown limb 'wing'"):
        Calibration(1.8, {"wing": 0.5})
    with pytest.raises(CalibrationError, match="limb 'thigh'"):
        Calibration(1.8, {"thigh": -1})
    with pytest.raises(CalibrationError, match="leave no room"):
        calibrate(_motion(), Calibration(1.0, {"thigh": 0.9, "shin": 0.9}))
    assert Calibration.from_dict({"height_m": 1.7, "limbs_m": {"shin": 0.4}}).to_dict() == {
        "height_m": 1.7, "limbs_m": {"shin": 0.4}}
