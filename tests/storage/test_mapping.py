"""Name heuristics, hierarchy resolution, overrides, up axis, units and the human check (synthetic)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sketchanim.core.skeleton import CANONICAL, CANONICAL_INDEX, CANONICAL_NAMES, Skeleton
from sketchanim.storage import mapping as M


def _skeleton(spec):
    """[(name, parent, offset)] -> Skeleton and its rest positions [1, J, 3]."""
    names = [n for n, _, _ in spec]
    parents = [-1 if p is None else names.index(p) for _, p, _ in spec]
    sk = Skeleton(tuple(names), np.array(parents), np.array([o for _, _, o in spec], dtype=float))
    return sk, sk.rest_positions()[None]


def _mixamo(prefix="mixamorig:"):
    s = [("Hips", None, (0, 100, 0)), ("Spine", "Hips", (0, 10, 0)), ("Spine1", "Spine", (0, 12, 0)),
         ("Spine2", "Spine1", (0, 13, 0)), ("Neck", "Spine2", (0, 15, 0)), ("Head", "Neck", (0, 10, 3)),
         ("HeadTop_End", "Head", (0, 18, 0))]
    for side, sx in (("Left", 1), ("Right", -1)):
        s += [(f"{side}Shoulder", "Spine2", (6 * sx, 9, 0)), (f"{side}Arm", f"{side}Shoulder", (12 * sx, 0, 0)),
              (f"{side}ForeArm", f"{side}Arm", (27 * sx, 0, 0)), (f"{side}Hand", f"{side}ForeArm", (27 * sx, 0, 0)),
              (f"{side}HandIndex1", f"{side}Hand", (4 * sx, 0, 0)),
              (f"{side}UpLeg", "Hips", (9 * sx, -5, 0)), (f"{side}Leg", f"{side}UpLeg", (0, -42, 0)),
              (f"{side}Foot", f"{side}Leg", (0, -42, 0)), (f"{side}ToeBase", f"{side}Foot", (0, -5, 12))]
    return _skeleton([(prefix + n, prefix + p if p else None, o) for n, p, o in s])


@pytest.mark.parametrize(
    "name, side, skip",
    [
        ("mixamorig:LeftForeArm", "l", False), ("CC_Base_R_ForearmTwist01", "r", True),
        ("CC_Base_NeckTwist01", "", False), ("CC_Base_L_ToeBaseShareBone", "l", True),
        ("Bip01 L Thigh", "l", False), ("Bip01_R_Calf", "r", False), ("lhumerus", "l", False),
        ("rfemur", "r", False), ("lowerback", "", False), ("root", "", False), ("lCollar", "l", False),
        ("rShin", "r", False), ("LHipJoint", "l", False), ("Hand_L", "l", False), ("R_Foot", "r", False),
        ("LeftHandIndex1", "l", True), ("HeadTop_End", "", True), ("lfingers_end", "l", True),
        ("LowerSpineJoint_dum", "", True), ("leftEye", "l", True), ("LeftAnkleJoint", "l", False),
    ],
)
def test_parse_name_side_and_skip(name, side, skip):
    info = M.parse_name(name)
    assert (info.side, info.skip) == (side, skip)


def test_mixamo_maps_by_hierarchy():
    sk, pos = _mixamo()
    m = M.map_skeleton(sk, pos)
    n = {k: v.replace("mixamorig:", "") for k, v in m.names.items()}
    assert n["l_shoulder"] == "LeftArm" and n["l_elbow"] == "LeftForeArm" and n["l_hand"] == "LeftHand"
    assert n["r_hip"] == "RightUpLeg" and n["r_knee"] == "RightLeg" and n["r_foot"] == "RightFoot"
    assert n["pelvis"] == "Hips" and n["head"] == "Head" and n["neck"] == "Neck"
    assert n["spine_lower"] == "Spine" and n["spine_upper"] == "Spine2"
    # The collar sits where the clavicles start: 9 of the 15 units from Spine2 to Neck.
    assert n["collar"] == "Spine2..Neck@0.60"
    c = m.apply(pos)[0]
    assert np.allclose(c[CANONICAL_INDEX["collar"]], pos[0, sk.index("mixamorig:Spine2")] + [0, 9, 0])


def test_left_shoulder_is_the_shoulder_when_a_collar_exists():
    s = [("Hips", None, (0, 0, 0)), ("Chest", "Hips", (0, 30, 0)), ("Neck", "Chest", (0, 22, 0)),
         ("Head", "Neck", (0, 11, 0))]
    for side, sx in (("Left", 1), ("Right", -1)):
        s += [(f"{side}Collar", "Chest", (0, 22, 0)), (f"{side}Shoulder", f"{side}Collar", (20 * sx, 0, 0)),
              (f"{side}Elbow", f"{side}Shoulder", (25 * sx, 0, 0)), (f"{side}Wrist", f"{side}Elbow", (23 * sx, 0, 0)),
              (f"{side}Hip", "Hips", (12 * sx, 0, 0)), (f"{side}Knee", f"{side}Hip", (0, -42, 0)),
              (f"{side}Ankle", f"{side}Knee", (0, -43, 0))]
    sk, pos = _skeleton(s)
    m = M.map_skeleton(sk, pos)
    assert m.names["l_shoulder"] == "LeftShoulder" and m.names["l_hand"] == "LeftWrist"
    assert m.names["collar"] == "Neck"  # the clavicles start at the neck's position
    assert m.names["neck"] == "Neck..Head@0.50"
    assert m.names["spine_upper"] == "Chest"  # 30 of the 52 units up to the collar
    assert m.interpolated == ("spine_lower", "neck")
    c = m.apply(pos)[0]
    assert np.allclose(c[CANONICAL_INDEX["neck"]], [0, 57.5, 0])


def test_missing_joints_are_listed():
    sk, pos = _skeleton([("root", None, (0, 0, 0)), ("lfemur", "root", (10, 0, 0)), ("ltibia", "lfemur", (0, -40, 0)),
                         ("lfoot", "ltibia", (0, -40, 0)), ("rfemur", "root", (-10, 0, 0)),
                         ("rtibia", "rfemur", (0, -40, 0)), ("rfoot", "rtibia", (0, -40, 0))])
    with pytest.raises(M.MappingError) as e:
        M.map_skeleton(sk, pos, source="legs.bvh")
    assert "legs.bvh" in str(e.value)
    assert set(e.value.missing) == {"spine_lower", "spine_upper", "collar", "neck", "head", "l_shoulder", "l_elbow",
                                    "l_hand", "r_shoulder", "r_elbow", "r_hand"}
    assert "l_hand" in str(e.value)


def test_override_replaces_and_validates(tmp_path):
    sk, pos = _mixamo(prefix="")
    m = M.map_skeleton(sk, pos, override={"l_hand": "LeftHandIndex1", "neck": "Head"})
    assert m.names["l_hand"] == "LeftHandIndex1"
    assert m.names["l_elbow"] == "LeftHand"  # derived from the overridden hand
    assert m.names["neck"] == "Head"
    with pytest.raises(M.MappingError, match="nope"):
        M.map_skeleton(sk, pos, override={"l_hand": "nope"})
    with pytest.raises(M.MappingError, match="unknown canonical"):
        M.map_skeleton(sk, pos, override={"left_hand": "LeftHand"})
    f = tmp_path / "map.json"
    f.write_text(json.dumps({"l_wrist": "LeftHand"}))
    with pytest.raises(M.MappingError, match="l_wrist"):
        M.read_mapping_file(f)
    f.write_text("{not json")
    with pytest.raises(M.MappingError, match="not valid JSON"):
        M.read_mapping_file(f)
    f.write_text(json.dumps({"mapping": {"pelvis": "Hips"}}))
    assert M.read_mapping_file(f) == {"pelvis": "Hips"}


def test_up_axis_rotation_keeps_left_on_the_left():
    rest = CANONICAL.rest_positions()[None]  # Y up, left = +X, facing +Z
    # The same figure in a Z-up world (a proper rotation: Y -> Z, Z -> -Y).
    to_z = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    zup = rest @ to_z.T
    assert M.detect_up_axis(zup) == "z"
    r = M.up_rotation("z")
    assert np.isclose(np.linalg.det(r), 1.0)
    assert np.allclose(zup @ r.T, rest)
    assert M.detect_up_axis(rest) == "y"
    assert M.detect_up_axis(rest * [1, -1, -1]) == "-y"
    for ax in ("y", "z", "-y", "-z"):
        assert np.isclose(np.linalg.det(M.up_rotation(ax)), 1.0)


@pytest.mark.parametrize(
    "height, hint, unit",
    [(1.72, None, "m"), (172.0, None, "cm"), (1720.0, None, "mm"), (67.0, None, "inch"), (30.0, None, "cmu"),
     (5.6, None, "feet"), (30.0, 0.45, "cmu"), (1.8, 0.01, "m")],
)
def test_units_from_height(height, hint, unit):
    name, scale = M.detect_units(height, hint)
    assert name == unit
    assert 1.3 < height * scale < 2.2


def test_stature_of_the_default_skeleton():
    assert 1.6 < M.stature(CANONICAL.rest_positions()[None]) < 1.9


def test_human_check_refuses_a_quadruped_pose():
    rest = CANONICAL.rest_positions()[None]
    assert M.check_human(rest) == []
    # Tip the figure forward onto its hands (torso horizontal, arms down to the floor).
    quad = rest.copy()
    pel = quad[0, CANONICAL_INDEX["pelvis"]].copy()
    for n in ("spine_lower", "spine_upper", "collar", "neck", "head", "l_shoulder", "r_shoulder",
              "l_elbow", "r_elbow", "l_hand", "r_hand"):
        v = quad[0, CANONICAL_INDEX[n]] - pel
        quad[0, CANONICAL_INDEX[n]] = pel + [v[0], 0.0, v[1]]
    for n, d in (("l_elbow", 0.45), ("r_elbow", 0.45), ("l_hand", 0.9), ("r_hand", 0.9)):
        quad[0, CANONICAL_INDEX[n], 1] -= d
    problems = M.check_human(quad)
    assert any("torso" in p for p in problems) and any("hands" in p for p in problems)


def test_weights_rows_sum_to_one():
    sk, pos = _mixamo()
    m = M.map_skeleton(sk, pos)
    assert m.weights.shape == (18, sk.n_joints)
    assert np.allclose(m.weights.sum(axis=1), 1.0)
    assert list(m.names) == list(CANONICAL_NAMES)


def test_two_bone_arms_on_the_spine_are_refused():
    s = [("Hips", None, (0, 100, 0)), ("Spine", "Hips", (0, 40, 0)), ("Head", "Spine", (0, 20, 0))]
    for side, sx in (("Left", 1), ("Right", -1)):
        s += [(f"{side}ForeArm", "Spine", (20 * sx, 0, 0)), (f"{side}Hand", f"{side}ForeArm", (25 * sx, 0, 0)),
              (f"{side}UpLeg", "Hips", (9 * sx, 0, 0)), (f"{side}Leg", f"{side}UpLeg", (0, -45, 0)),
              (f"{side}Foot", f"{side}Leg", (0, -45, 0))]
    sk, pos = _skeleton(s)
    with pytest.raises(M.MappingError, match="l_shoulder and r_shoulder are both 'Spine'"):
        M.map_skeleton(sk, pos, source="short.bvh")
