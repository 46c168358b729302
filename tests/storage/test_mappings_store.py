"""The saved joint mappings (storage.mappings_store) and the Qt-free model of the mapping dialog
(app.models.mapping_model): found again by skeleton, hostile stores refused in one line and
never overwritten, and the model's figure is the one the import then makes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sketchanim.app.models.mapping_model import (
    AUTO,
    BETWEEN,
    INTERPOLATE,
    MappingModel,
    is_mapping_failure,
)
from sketchanim.core.skeleton import CANONICAL_INDEX as CI
from sketchanim.core.skeleton import world_positions
from sketchanim.storage.loader import load_clip, read_source
from sketchanim.storage.mapping import MappingError
from sketchanim.storage.mappings_store import (
    STORE_FORMAT,
    MappingStoreError,
    find_mapping,
    read_store,
    save_mapping,
    skeleton_key,
)


def mitt_joints(neck: bool = True, hand: str = "Mitt") -> list[tuple[str, str | None, tuple]]:
    """``(name, parent, offset cm)`` of a T-posed humanoid, Y up, facing +Z, with a cape of six
    bones hanging from the hips, whose hands are ``Left<hand>``/``Right<hand>``: with "Mitt" no
    name says hand and the cape hides the figure's shape, so the heuristics cannot map it."""
    j = [("Hips", None, (0, 0, 0)), ("Spine", "Hips", (0, 12, 0)), ("Chest", "Spine", (0, 30, 0))]
    j += [("Neck", "Chest", (0, 10, 0)), ("Head", "Neck", (0, 10, 0))] if neck else [("Head", "Chest", (0, 20, 0))]
    for side, sx in (("Left", 1), ("Right", -1)):
        j += [(f"{side}Shoulder", "Chest", (4 * sx, 8, 0)), (f"{side}Arm", f"{side}Shoulder", (12 * sx, 0, 0)),
              (f"{side}ForeArm", f"{side}Arm", (28 * sx, 0, 0)), (f"{side}{hand}", f"{side}ForeArm", (26 * sx, 0, 0)),
              (f"{side}UpLeg", "Hips", (9 * sx, -3, 0)), (f"{side}Leg", f"{side}UpLeg", (0, -44, 0)),
              (f"{side}Foot", f"{side}Leg", (0, -43, 0))]
    j += [("Cape1", "Hips", (0, -5, -10))] + [(f"Cape{k}", f"Cape{k - 1}", (0, -15, -3)) for k in range(2, 7)]
    return j


def mitt_bvh(frames: int = 3, shift: float = 0.0, bow_deg: float = 0.0, **kw) -> str:
    """The BVH of :func:`mitt_joints` (``frames`` frames walking along X from ``shift`` cm),
    bent forward ``bow_deg`` at the spine (90: a torso level with the floor, not a human's)."""
    joints = mitt_joints(**kw)
    kids: dict = {}
    for n, p, _ in joints:
        kids.setdefault(p, []).append(n)
    off = {n: o for n, _, o in joints}
    out: list[str] = []

    def write(n: str, ind: str) -> None:
        root = n == joints[0][0]
        out.append(f"{ind}{'ROOT' if root else 'JOINT'} {n}\n{ind}{{\n{ind}  OFFSET {' '.join(f'{v:g}' for v in off[n])}\n"
                   f"{ind}  CHANNELS {'6 Xposition Yposition Zposition' if root else '3'} Zrotation Xrotation Yrotation\n")
        for c in kids.get(n, []):
            write(c, ind + "  ")
        if n not in kids:
            out.append(f"{ind}  End Site\n{ind}  {{\n{ind}    OFFSET 0 5 0\n{ind}  }}\n")
        out.append(f"{ind}}}\n")

    write(joints[0][0], "")
    # channels: the root's 6, then 3 per joint in file order (Spine first: Z, X, Y)
    rows = [" ".join(f"{v:g}" for v in [f + shift, 95.0, 0.0, 0.0, 0.0, 0.0, 0.0, bow_deg]
                     + [0.0] * (3 * len(joints) - 5)) for f in range(frames)]
    return "HIERARCHY\n" + "".join(out) + f"MOTION\nFrames: {frames}\nFrame Time: 0.033333\n" + "\n".join(rows) + "\n"


HANDS = {"l_hand": "LeftMitt", "r_hand": "RightMitt"}


@pytest.fixture
def mitt(tmp_path):
    p = tmp_path / "mitt.bvh"
    p.write_text(mitt_bvh())
    return p


def model_of(path, **kw) -> MappingModel:
    src = read_source(path)
    return MappingModel(src.skeleton, world_positions(src.motion), source=str(path), **kw)


# -- the model ---------------------------------------------------------------------------------


def test_the_file_does_not_map_and_its_reason_is_recognised(mitt):
    with pytest.raises(MappingError) as e:
        load_clip(mitt)
    assert is_mapping_failure(str(e.value)) and not is_mapping_failure(f"{mitt}: not a BVH or AMC file")


def test_model_choices_resolve_as_the_import_does(mitt):
    m = model_of(mitt)
    r = m.resolve()
    assert not r.ok and "no joint found for" in r.error and "l_hand" in r.error and str(mitt) not in r.error
    assert np.isnan(r.positions).all()  # nothing chosen and nothing resolves
    assert [v for _, v in m.options("neck")][:2] == [AUTO, INTERPOLATE]
    assert INTERPOLATE not in [v for _, v in m.options("l_hand")] and set(BETWEEN) == {
        "spine_lower", "spine_upper", "collar", "neck"}
    m.set("l_hand", "LeftMitt")
    r = m.resolve()
    assert not r.ok and "r_hand" in r.error and "l_hand" not in r.error
    assert np.allclose(r.positions[CI["l_hand"]], [70, 145, 0])  # 4 + 12 + 28 + 26 cm out, at shoulder height
    m.set("r_hand", "RightMitt")
    r = m.resolve()
    assert r.ok and np.isfinite(r.positions).all()
    assert r.shown["l_hand"] == "LeftMitt" and r.shown["l_elbow"] == "LeftForeArm" and r.shown["head"] == "Head"
    assert m.mapping() == HANDS
    clip = load_clip(mitt, mapping_override=m.mapping())  # what the import makes of it: the same figure
    assert clip.units == "cm" and clip.up_axis == "y"
    assert np.allclose(clip.positions[0], r.positions * 0.01, atol=1e-6)


def test_not_present_is_interpolated_where_the_file_has_no_such_joint(tmp_path, mitt):
    m = model_of(mitt, initial=HANDS)
    m.set("neck", INTERPOLATE)  # this file has a Neck: the import would take it, and says so
    r = m.resolve()
    assert not r.ok and r.error.startswith("neck is the file's 'Neck', not a point between collar and head")
    m.set("neck", AUTO)
    assert m.resolve().ok
    no_neck = tmp_path / "no_neck.bvh"
    no_neck.write_text(mitt_bvh(neck=False))
    m = model_of(no_neck, initial={**HANDS, "neck": INTERPOLATE})
    r = m.resolve()
    assert r.ok and r.shown["neck"] == "Chest..Head@0.70" and "neck" not in m.mapping()
    chest, head = (m.positions[0, m.names.index(n)] for n in ("Chest", "Head"))
    assert np.allclose(r.positions[CI["neck"]], 0.3 * chest + 0.7 * head)


def test_model_refuses_what_the_file_does_not_have(mitt):
    m = model_of(mitt)
    for canon, value, msg in (("elbow", "LeftArm", "not a canonical joint"), ("l_hand", "LeftPaw", "not a joint of"),
                              ("l_hand", INTERPOLATE, "cannot be interpolated")):
        with pytest.raises(ValueError, match=msg):
            m.set(canon, value)
    with pytest.raises(ValueError, match="positions must have shape"):
        MappingModel(m.skeleton, np.zeros((1, 3, 3)))


def test_choices_the_import_would_refuse_are_said_not_hidden(mitt):
    m = model_of(mitt, initial={**HANDS, "l_foot": "RightFoot"})
    r = m.resolve()
    assert not r.ok and "both 'RightFoot'" in r.error

def test_a_mapping_whose_figure_the_import_refuses_is_not_accepted(tmp_path):
    bowed = tmp_path / "bowed.bvh"
    bowed.write_text(mitt_bvh(bow_deg=90.0))
    m = model_of(bowed, initial=HANDS)  # maps, but the torso lies level with the floor
    r = m.resolve()
    assert not r.ok and r.error.startswith("it does not look like a standing human figure")
    assert "torso within 50 degrees of vertical" in r.error and np.isfinite(r.positions).all()
    with pytest.raises(MappingError, match="torso within 50 degrees of vertical"):
        load_clip(bowed, mapping_override=m.mapping())


# -- the store ---------------------------------------------------------------------------------

JOINTS = ["Hips", "Spine", "Head", "LeftMitt", "RightMitt"]


def test_saved_mappings_are_found_by_the_joint_name_set(tmp_path):
    store = tmp_path / "mappings.json"
    assert find_mapping(JOINTS, store) is None and read_store(store) == {}
    assert save_mapping(JOINTS, HANDS, source="a.bvh", path=store) == store
    assert find_mapping(list(reversed(JOINTS)) + ["Hips"], store) == HANDS  # a set: order and repeats do not count
    assert find_mapping(JOINTS + ["Tail"], store) is None
    save_mapping(["A", "B"], {"pelvis": "A"}, path=store)
    save_mapping(JOINTS, {"l_hand": "LeftMitt", "r_hand": "RightMitt", "head": "Head"}, path=store)  # replaces
    doc = json.loads(store.read_text())
    assert doc["format"] == STORE_FORMAT and len(doc["mappings"]) == 2
    assert doc["mappings"][skeleton_key(JOINTS)]["mapping"] == {"head": "Head", **HANDS}
    assert find_mapping(["B", "A"], store) == {"pelvis": "A"}


def test_save_refuses_a_mapping_the_skeleton_cannot_have(tmp_path):
    store = tmp_path / "mappings.json"
    for mapping, msg in (({"l_hand": "LeftPaw"}, "'LeftPaw' is not a joint of this skeleton"),
                         ({"hand": "LeftMitt"}, "hand: not a canonical joint"), ({}, "non-empty object")):
        with pytest.raises(MappingStoreError, match=msg):
            save_mapping(JOINTS, mapping, path=store)
    assert not store.exists()


def _entry(joints=JOINTS, mapping=HANDS):
    return {"joints": joints, "mapping": mapping, "source": "a.bvh", "saved": "2026-12-24T14:00:00Z"}


KEY = skeleton_key(JOINTS)
HOSTILE = [
    (b"{not json", "line 1"),
    (b"\xff\xfe{}", "UTF-8"),
    (b"[" * 100000, "deeper"),
    (json.dumps({"format": "other/1", "mappings": {}}).encode(), "$.format: not a mapping store"),
    (json.dumps({"format": STORE_FORMAT, "mappings": []}).encode(), "$.mappings: must be an object"),
    (json.dumps({"format": STORE_FORMAT, "mappings": {"0123": _entry()}}).encode(),
     "$.mappings.0123: the key is not the one of its joints"),
    (json.dumps({"format": STORE_FORMAT, "mappings": {KEY: _entry(mapping={"l_hand": "Paw"})}}).encode(),
     f"$.mappings.{KEY}.mapping.l_hand: 'Paw' is not a joint"),
    (json.dumps({"format": STORE_FORMAT, "mappings": {KEY: _entry(mapping={"l_hand": 3})}}).encode(),
     f"$.mappings.{KEY}.mapping.l_hand: 3 is not a joint"),
    (json.dumps({"format": STORE_FORMAT, "mappings": {KEY: _entry(joints=[1, 2])}}).encode(),
     f"$.mappings.{KEY}.joints: must be a non-empty list"),
    (json.dumps({"format": STORE_FORMAT, "mappings": {KEY: "x"}}).encode(), f"$.mappings.{KEY}: must be an object"),
    (b'{"format": "sketchanim.mappings/1", "mappings": {}, "x": NaN}', "NaN"),
]


@pytest.mark.parametrize("raw,msg", HOSTILE, ids=range(len(HOSTILE)))
def test_a_hostile_store_is_one_line_and_never_overwritten(tmp_path, raw, msg):
    store = tmp_path / "mappings.json"
    store.write_bytes(raw)
    for call in (lambda: find_mapping(JOINTS, store), lambda: save_mapping(JOINTS, HANDS, path=store)):
        with pytest.raises(MappingStoreError) as e:
            call()
        text = str(e.value)
        assert text.startswith(str(store)) and msg in text and "\n" not in text and "Traceback" not in text
    assert store.read_bytes() == raw  # nothing stored is lost
