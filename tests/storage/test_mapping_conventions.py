"""Every skeleton convention of tests/data/synthetic/conventions imports and maps onto the joints
the generator (tests/make_convention_fixtures.py) says, at the positions its own forward
kinematics gives; the shape settles what names do not; a failure shows the joints and a
mapping to start from."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES, world_positions
from sketchanim.storage import loader
from sketchanim.storage import mapping as M

HERE = Path(__file__).resolve().parents[1]
FIXTURES = HERE / "data" / "synthetic" / "conventions"
EXPECTED = json.loads((FIXTURES / "expected.json").read_text())


def _generator():
    spec = importlib.util.spec_from_file_location("make_convention_fixtures", HERE / "make_convention_fixtures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fixtures_are_what_the_generator_writes(tmp_path, monkeypatch):
    gen = _generator()
    monkeypatch.setattr(gen, "OUT", tmp_path)
    gen.main()
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == sorted(p.name for p in FIXTURES.iterdir())
    for name in written:
        assert (tmp_path / name).read_bytes() == (FIXTURES / name).read_bytes(), name


def test_every_convention_named_in_the_issue_has_a_fixture():
    assert {"compound_segments", "compound_head_end", "compound_trunk", "root_on_floor", "rootjoint", "no_neck",
            "one_spine", "many_spine", "mixamo", "rokoko", "unreal", "unity_humanoid", "humanik", "biped", "daz",
            "smpl", "kinect", "anonymous"} <= set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_convention_imports_and_maps(name):
    exp = EXPECTED[name]
    clip = loader.load_clip(FIXTURES / f"{name}.bvh")
    assert (clip.units, clip.up_axis) == ("cm", "y")
    for canon, src in exp["mapping"].items():
        assert clip.mapping[canon] == src, (canon, clip.mapping[canon], src)
    for canon, pos in exp["positions"].items():
        got = clip.positions[:, CANONICAL_INDEX[canon]]
        assert np.abs(got - np.array(pos)).max() < 1e-4, canon
    # The trunk joints the generator does not fix: on the body's midline, in order up the
    # trunk, the collar at the height where the clavicles start (1.40 m).
    y = {n: clip.positions[0, CANONICAL_INDEX[n], 1] for n in CANONICAL_NAMES}
    assert y["pelvis"] < y["spine_lower"] < y["spine_upper"] < y["collar"] < y["neck"] < y["head"]
    assert abs(y["collar"] - 1.40) < 0.03
    for n in ("spine_lower", "spine_upper", "collar", "neck"):
        assert abs(clip.positions[0, CANONICAL_INDEX[n], 0]) < 1e-6
    # A missing neck is placed between collar and head and named for it.
    if name in ("compound_segments", "compound_head_end", "compound_trunk", "no_neck"):
        assert M.is_interpolated_name(clip.mapping["neck"])


def test_compound_names_come_from_the_shape():
    clip = loader.load_clip(FIXTURES / "compound_segments.bvh")
    m = clip.mapping
    assert (m["l_shoulder"], m["l_elbow"], m["l_hand"]) == ("clavicle_upperarm_l", "upperarm_forearm_l", "forearm_hand_l")
    assert (m["r_hip"], m["r_knee"], m["r_foot"]) == ("pelvis_thigh_r", "thigh_shin_r", "shin_foot_r")
    assert m["head"] == "chest_head" and m["neck"].startswith("spine_chest..chest_head@")


def _mirrored_anonymous(tmp_path) -> Path:
    """The anonymous rig turned to face -Z (x and z negated): its left is now on -X."""
    gen = _generator()
    joints, roles = gen.conventions()["anonymous"]
    turned = [(n, p, (-x, y, -z)) for n, p, (x, y, z) in joints]
    path = tmp_path / "turned.bvh"
    gen.write_bvh(path, turned, gen.motion(turned, roles))
    return path, roles


def test_sides_follow_the_toes_not_the_x_sign(tmp_path):
    path, roles = _mirrored_anonymous(tmp_path)
    clip = loader.load_clip(path)
    for canon in ("l_hand", "r_hand", "l_foot", "r_foot", "l_shoulder", "r_knee"):
        assert clip.mapping[canon] == roles[canon], canon


def _skeleton_with_sword():
    """The compound rig with a 1 m chain held in its right hand: no shape settles it."""
    gen = _generator()
    joints, roles = gen.conventions()["compound_segments"]
    hand = next(p for n, p, at in joints if n == "forearm_hand_r")
    x, y, z = next(at for n, p, at in joints if n == "forearm_hand_r")
    joints = list(joints) + [("sword_1", "forearm_hand_r", (x - 5, y, z + 10)), ("sword_2", "sword_1", (x - 5, y, z + 60)),
                             ("sword_3", "sword_2", (x - 5, y, z + 110))]
    assert hand
    return gen, joints, roles


def test_unmappable_shape_fails_with_joints_and_a_template(tmp_path):
    gen, joints, roles = _skeleton_with_sword()
    path = tmp_path / "sword.bvh"
    gen.write_bvh(path, joints, gen.motion(joints, roles))
    with pytest.raises(M.MappingError) as ei:
        loader.load_clip(path)
    e = ei.value
    assert "\n" not in str(e) and "no joint found for" in str(e)
    assert "joints of the file (25):" in e.detail
    # The tree, indented by depth: the sword hangs from the right hand.
    lines = e.detail.splitlines()
    hand = next(line for line in lines if line.strip() == "forearm_hand_r")
    sword = next(line for line in lines if line.strip() == "sword_1")
    assert sword == hand.replace("forearm_hand_r", "  sword_1")
    assert "  pelvis" in lines and "forearm_hand_r" in e.detail and "--mapping M.json" in e.detail
    assert set(e.template) == set(CANONICAL_NAMES) and e.template["l_hand"] == "?"
    # Filled in (the rest left out, found as without it), the template maps the file.
    fill = {"l_hand": "forearm_hand_l", "r_hand": "forearm_hand_r", "l_foot": "shin_foot_l", "r_foot": "shin_foot_r",
            "head": "chest_head"}
    tmpl = {k: fill.get(k, v) for k, v in e.template.items() if fill.get(k, v) != "?"}
    clip = loader.load_clip(path, mapping_override=tmpl)
    assert clip.mapping["r_elbow"] == "upperarm_forearm_r" and clip.mapping["pelvis"] == "pelvis"


def test_a_long_tree_is_abbreviated(mocap):
    path = next(iter(sorted((mocap / "cmu-iclone").glob("*.bvh"))))
    src = loader.read_source(path)
    lines = M.joint_tree(src.skeleton.names, src.skeleton.parents, [M.parse_name(n).skip for n in src.skeleton.names])
    assert len(src.skeleton.names) > 90 and len(lines) <= 41
    assert any("below)" in line for line in lines)


def test_template_with_a_question_mark_is_refused(tmp_path):
    f = tmp_path / "m.json"
    f.write_text(json.dumps({"head": "?", "pelvis": "Hips"}))
    with pytest.raises(M.MappingError, match=r'leaves head as "\?"'):
        M.read_mapping_file(f)


def test_star_shaped_creature_is_still_refused():
    """Five long chains from one joint (a crab's legs) are no humanoid: no legs/trunk split."""
    from sketchanim.core.skeleton import Skeleton

    names, parents, offs = ["body"], [-1], [(0, 50, 0)]
    for k, (dx, dz) in enumerate([(1, 0), (-1, 0), (0, 1), (0, -1), (0.7, 0.7)]):
        prev = 0
        for s in range(3):
            names.append(f"leg{k}_{s}")
            parents.append(prev)
            offs.append((20 * dx, -5, 20 * dz))
            prev = len(names) - 1
    sk = Skeleton(tuple(names), np.array(parents), np.array(offs, float))
    with pytest.raises(M.MappingError, match="no joint found for pelvis"):
        M.map_skeleton(sk, sk.rest_positions()[None])


def test_shared_mapping_applies_only_where_its_joints_exist():
    sm = M.SharedMapping({"head": "chest_head"})
    assert sm.for_names(("pelvis", "CHEST_HEAD")) == {"head": "chest_head"}
    assert sm.for_names(("Hips", "Head")) is None
    src = loader.read_source(FIXTURES / "mixamo.bvh")
    jm = M.map_skeleton(src.skeleton, world_positions(src.motion), override=sm.for_names(src.skeleton.names))
    assert jm.names["head"] == "mixamorig:Head"
