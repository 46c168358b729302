"""Joint-joint and joint-ground distances at a frame."""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.core.measure import MeasureError, joint_distance, measure, measure_all
from sketchanim.core.skeleton import CANONICAL_INDEX, Motion, canonical_skeleton


def _rest(frames=3, lift=0.0):
    sk = canonical_skeleton()
    rot = np.zeros((frames, 18, 4))
    rot[..., 0] = 1.0
    root = np.tile(sk.rest_positions()[0], (frames, 1))
    root[:, 1] += lift * np.arange(frames)
    return Motion(sk, rot, root, 30.0)


def test_distances_in_the_rest_pose():
    m = _rest(lift=0.1)
    rest = m.skeleton.rest_positions()
    d = measure(m, 0, "l_hand", "r_hand")
    assert d.kind == "joint_joint" and d.distance_m == pytest.approx(np.linalg.norm(rest[8] - rest[11]))
    # The hands of the rest pose are mirror images: their distance is twice |x|.
    assert d.distance_m == pytest.approx(2 * abs(rest[CANONICAL_INDEX["l_hand"], 0]))
    g = measure(m, 2, "head", label="head height")
    assert g.kind == "joint_ground" and g.b is None and g.time_s == pytest.approx(2 / 30)
    assert g.distance_m == pytest.approx(rest[CANONICAL_INDEX["head"], 1] + 0.2)
    assert measure(m, 2, "head", ground_y=0.5).distance_m == pytest.approx(g.distance_m - 0.5)
    assert g.to_dict()["label"] == "head height"
    # A bone's length is the distance between its two joints in every pose.
    assert joint_distance(np.asarray(rest)[None], 0, "l_knee", "l_foot") == pytest.approx(
        np.linalg.norm(m.skeleton.offsets[CANONICAL_INDEX["l_foot"]]))


def test_measure_all_and_errors():
    m = _rest()
    out = measure_all(m, [{"frame": 1, "a": "head", "b": "pelvis"}, {"frame": 0, "a": "l_foot"}])
    assert [o.kind for o in out] == ["joint_joint", "joint_ground"]
    with pytest.raises(MeasureError, match="measurement 1: frame 5 is out of range"):
        measure_all(m, [{"frame": 0, "a": "head"}, {"frame": 5, "a": "head"}])
    with pytest.raises(MeasureError, match="unknown joint 'nose'"):
        measure(m, 0, "nose")
    with pytest.raises(MeasureError, match="missing 'a'"):
        measure_all(m, [{"frame": 0}])
