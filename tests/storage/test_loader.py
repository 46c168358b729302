"""load_clip on the real motion-capture files: every human maps plausibly, the rest is refused.

Each file is loaded once per session (``_load`` caches it). The Character Creator folder holds
61 takes of one skeleton: every fourth is loaded unless SKETCHANIM_TEST_ALL=1.
"""

from __future__ import annotations

import functools
import os

import numpy as np
import pytest

from sketchanim.core.skeleton import CANONICAL_INDEX as I
from sketchanim.core.skeleton import CANONICAL_NAMES, CANONICAL_PARENTS
from sketchanim.storage.loader import describe, load_clip, parse_frames
from sketchanim.storage.mapping import MappingError, stature
from tests.conftest import mocap_root

ROOT = mocap_root()

REFUSED = {
    "bvh-other/truebones-via-ganimator/Elephant-idle1.bvh": "standing human",
    "bvh-other/truebones-via-ganimator/Crab-dance-long.bvh": "no joint found for pelvis",
    "bvh-other/imusim/walk.bvh": "no joint found for spine_lower",
    "bvh-other/minimal/arm.bvh": "no joint found for pelvis",
    "bvh-other/fairmotion/sinusoidal.bvh": "no joint found for pelvis",
}


def _human_files() -> list[str]:
    if not ROOT.is_dir():
        return []
    files = sorted(str(p.relative_to(ROOT)) for ext in ("*.bvh", "*.amc") for p in ROOT.rglob(ext))
    iclone = [f for f in files if f.startswith("cmu-iclone/")]
    if os.environ.get("SKETCHANIM_TEST_ALL") != "1":
        iclone = iclone[::4]
    return [f for f in files if f not in REFUSED and not f.startswith("cmu-iclone/")] + iclone


@functools.lru_cache(maxsize=None)
def _load(rel: str):
    try:
        return load_clip(ROOT / rel)
    except MappingError as e:
        return e


def _clip(mocap, rel):
    c = _load(rel)
    if isinstance(c, Exception):
        raise c
    return c


def _frac(mask) -> float:
    return float(np.mean(mask))


@pytest.mark.parametrize("rel", _human_files())
def test_human_file_maps_plausibly(mocap, rel):
    c = _clip(mocap, rel)
    p = c.positions
    assert p.shape == (c.n_frames, 18, 3) and np.all(np.isfinite(p))
    assert list(c.mapping) == list(CANONICAL_NAMES)
    assert 1.4 <= stature(p) <= 2.1, rel
    y = p[..., 1]
    feet = 0.5 * (y[:, I["l_foot"]] + y[:, I["r_foot"]])
    assert _frac(y[:, I["head"]] > y[:, I["pelvis"]]) > 0.8
    assert _frac(y[:, I["pelvis"]] > feet) > 0.8
    # Standing on a floor near y = 0 (ankles a few centimetres up) at some point of the take.
    assert -0.1 < np.percentile(np.minimum(y[:, I["l_foot"]], y[:, I["r_foot"]]), 5) < 0.3
    # The character's left is on its left: knees bend forward, so (up x forward) . (left - right) > 0.
    up = np.array([0.0, 1.0, 0.0])
    score, bend = 0.0, 0.0
    for s in "lr":
        hip, knee, foot = p[:, I[f"{s}_hip"]], p[:, I[f"{s}_knee"]], p[:, I[f"{s}_foot"]]
        fwd = knee - 0.5 * (hip + foot)
        side = p[:, I["l_hip"]] - p[:, I["r_hip"]]
        s_k = np.sum(np.cross(up, fwd) * side, axis=-1) / np.maximum(np.linalg.norm(side, axis=-1), 1e-9)
        score += float(np.sum(s_k))
        bend += float(np.mean(np.abs(s_k)))
    if bend > 0.01:  # legs that never bend forward or back (a rest pose) tell nothing
        assert score > 0, f"{rel}: left and right look swapped"
    # The retargeted rotations reproduce the positions (bone lengths of skipped joints vary).
    assert c.motion is not None and c.motion.n_frames == c.n_frames
    from sketchanim.core.retarget import fk_error

    err = fk_error(c.motion, p)
    assert err.mean() < 0.02, f"{rel}: FK error {100 * err.mean():.2f} cm"


@pytest.mark.parametrize("rel", sorted(REFUSED))
def test_non_humans_and_partial_skeletons_are_refused(mocap, rel):
    e = _load(rel)
    assert isinstance(e, MappingError), rel
    msg = str(e)
    assert rel in msg.replace(os.sep, "/") and REFUSED[rel] in msg


def test_elephant_names_map_but_its_pose_is_refused(mocap):
    e = _load("bvh-other/truebones-via-ganimator/Elephant-idle1.bvh")
    assert not e.missing
    assert "torso within 50 degrees of vertical" in str(e) and "hands off the floor" in str(e)


def test_partial_skeleton_lists_the_missing_arms(mocap):
    e = _load("bvh-other/imusim/walk.bvh")
    assert {"l_hand", "r_hand", "head", "collar"} <= set(e.missing)
    assert "pelvis" not in e.missing and "l_foot" not in e.missing


def test_boxing_loads_with_its_row_count_warning(mocap):
    c = _clip(mocap, "bvh-other/assimp/Boxing_Toes.bvh")
    assert c.n_frames == 3070 and c.fps == pytest.approx(100.0)
    assert any("Boxing_Toes.bvh" in w and "3069" in w and "3070" in w for w in c.warnings)


@pytest.mark.parametrize(
    "rel, units, frames, fps",
    [
        ("cmu-asfamc/01/01_01.amc", "cmu", 2751, 120.0),
        ("cmu-bvh-variants/cgspeed-motionbuilder/01_01.bvh", "cmu", 2752, 120.0),
        ("cmu-bvh-variants/imusim/16_15.bvh", "cm", 471, 120.0),
        ("cmu-bvh-variants/cgspeed-3dsmax/scaled_131_01.bvh", "m", 995, 120.005),
        ("bvh-other/pymo/AV_8Walk_Meredith_HVHA_Rep1.bvh", "inch", 1064, 120.005),
        ("cmu-bvh-variants/cgspeed-daz/standard.bvh", "cm", 3, 30.003),
        ("asfamc-other/naturalmotion-endorphin/walking.amc", "m", 1741, 120.0),
        ("cmu-iclone/001_01.bvh", "cm", 1376, 60.0),
    ],
)
def test_detected_units_and_rates(mocap, rel, units, frames, fps):
    c = _clip(mocap, rel)
    assert (c.units, c.n_frames, c.up_axis) == (units, frames, "y")
    assert c.fps == pytest.approx(fps, rel=1e-3)
    assert c.kind == rel.rsplit(".", 1)[1]


def test_iclone_root_offset(mocap):
    c = _clip(mocap, "cmu-iclone/001_01.bvh")
    f0 = c.positions[0]
    # Read as absolute, the root channels (Y about 7 cm with OFFSET 105 cm) would sink the
    # figure a metre into the floor.
    assert any("relative to the root OFFSET" in w for w in c.warnings)
    assert 0.9 < f0[I["pelvis"], 1] < 1.2


def _bones(p):
    b = p - p[:, np.maximum(CANONICAL_PARENTS, 0)]
    return (b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-9))[:, 1:]


def _angles(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(_bones(a) * _bones(b), axis=-1), -1, 1)))


def test_amc_and_imusim_bvh_agree(mocap):
    """16_15: the same take, frame for frame, CMU units vs centimetres: within 1 cm everywhere."""
    a = _clip(mocap, "cmu-asfamc/16/16_15.amc")
    b = _clip(mocap, "cmu-bvh-variants/imusim/16_15.bvh")
    d = np.linalg.norm(a.positions - b.positions, axis=-1)
    assert d.mean() < 0.005 and np.percentile(d, 99) < 0.01


def test_amc_and_cgspeed_bvh_agree(mocap):
    """01_01: BVH frame i+1 is AMC frame i (cgspeed prepends a T-pose).

    Measured: the legs and pelvis agree to 0.0 cm; cgspeed drops the thorax bone
    (2.06 CMU units, 11.7 cm: its Neck and clavicles sit at Spine1 with a zero OFFSET), so
    every joint from the collar up is 11.7 cm off while every bone direction except
    spine_upper -> collar agrees to well under a degree. No global rigid transform separates
    the two: none is removed.
    """
    a = _clip(mocap, "cmu-asfamc/01/01_01.amc")
    b = _clip(mocap, "cmu-bvh-variants/cgspeed-motionbuilder/01_01.bvh")
    pa, pb = a.positions, b.positions[1:]
    lower = [I[n] for n in ("pelvis", "spine_lower", "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot")]
    d = np.linalg.norm(pa[:, lower] - pb[:, lower], axis=-1)
    assert d.mean() < 0.005 and d.max() < 0.01
    ang = _angles(pa, pb)
    keep = [k for k in range(17) if CANONICAL_NAMES[k + 1] not in ("spine_upper", "collar")]
    assert np.mean(ang[:, keep]) < 0.5
    up = np.linalg.norm(pa[:, I["head"]] - pb[:, I["head"]], axis=-1)
    assert 0.10 < np.median(up) < 0.13  # the missing thorax


@pytest.mark.parametrize("take", ["02_01", "05_06"])
def test_amc_and_common_skeleton_retarget_agree_in_directions(mocap, take):
    """A retarget onto subject 01's bone lengths: positions differ, bone directions mostly agree.

    Measured mean angle between corresponding canonical bones over all frames: 3.9 degrees for
    02_01, 5.1 for 05_06 (hands and feet up to ~14 degrees: the retarget re-solved them);
    positions differ by about 9-11 cm, mostly the root path scaled to the other legs. The
    differences are not one global rigid transform, so none is removed.
    """
    a = _clip(mocap, f"cmu-asfamc/{take[:2]}/{take}.amc")
    b = _clip(mocap, f"cmu-bvh-variants/retargeted-common-skeleton/{take}.bvh")
    assert a.n_frames == b.n_frames
    ang = _angles(a.positions, b.positions)
    assert np.mean(ang) < 7.0
    assert np.median(ang) < 6.0


def test_mapping_override_file(mocap, tmp_path):
    import json

    f = tmp_path / "map.json"
    f.write_text(json.dumps({"l_hand": "lhand", "r_hand": "rhand"}))
    c = load_clip(ROOT / "cmu-asfamc/16/16_15.amc", mapping_override=f)
    assert c.mapping["l_hand"] == "lhand" and c.mapping["l_elbow"] == "lwrist"
    f.write_text(json.dumps({"left_hand": "lhand"}))
    with pytest.raises(MappingError, match="left_hand"):
        load_clip(ROOT / "cmu-asfamc/16/16_15.amc", mapping_override=f)


def test_describe_document(mocap):
    rel = "cmu-bvh-variants/cgspeed-daz/standard.bvh"
    doc = describe(ROOT / rel, "1:3", clip=_clip(mocap, rel))
    assert doc["format"] == "sketchanim.inspect/1"
    assert doc["kind"] == "bvh" and doc["frames"] == 3 and doc["units"] == "cm" and doc["up_axis"] == "y"
    assert doc["scale_to_m"] == pytest.approx(0.01)
    assert list(doc["positions"]) == ["1", "2"]
    assert set(doc["positions"]["1"]) == set(CANONICAL_NAMES)
    assert doc["mapping"]["l_elbow"] == "lForeArm"
    assert doc["positions"]["2"]["pelvis"] == pytest.approx(_clip(mocap, rel).positions[2, 0].tolist(), abs=1e-6)


def test_parse_frames():
    assert list(parse_frames(None, 10)) == [0]
    assert list(parse_frames("2:5", 10)) == [2, 3, 4]
    assert list(parse_frames(":2", 10)) == [0, 1]
    assert list(parse_frames("-1", 10)) == [9]
    for bad in ("a:b", "5:2", "20"):
        with pytest.raises(ValueError):
            parse_frames(bad, 10)


def test_z_up_source_is_turned_upright_by_a_rotation(mocap, tmp_path):
    """The Daz take turned Z-up (a proper rotation of its root) loads onto the same positions."""
    from sketchanim.core import quat
    from sketchanim.core.skeleton import Motion
    from sketchanim.storage.bvh import read_bvh, write_bvh

    doc = read_bvh(ROOT / "cmu-bvh-variants/cgspeed-daz/salsa_10.bvh")
    m = doc.motion.slice(0, 200)
    q = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.array(np.pi / 2))  # Y up -> Z up
    rot = m.rotations.copy()
    rot[:, 0] = quat.mul(q, rot[:, 0])
    zup = Motion(m.skeleton, rot, quat.rotate(q, m.root_positions), m.fps)
    path = tmp_path / "salsa_zup.bvh"
    write_bvh(path, doc.skeleton, zup, doc.end_sites, doc.channels)
    c = load_clip(path)
    ref = _clip(mocap, "cmu-bvh-variants/cgspeed-daz/salsa_10.bvh")
    assert c.up_axis == "z" and c.units == "cm"
    assert np.allclose(c.positions, ref.positions[:200], atol=1e-4)
