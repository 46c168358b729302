"""Acclaim ASF/AMC reader: analytic fixtures, errors, pairing, and real CMU takes against BVH
conversions of the same takes (the ground truth that proves the conventions).

BVH files are read with bvhio (a test-only dependency), not with our own BVH reader, so the two
readers are checked independently.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.skeleton import world_positions
from sketchanim.storage import asfamc
from sketchanim.storage.asfamc import AsfAmcError, find_asf_for, load_amc, read_amc, read_asf

SYNTHETIC = Path(__file__).resolve().parents[1] / "data" / "synthetic"
CMU_TO_CM = 2.54 / 0.45  # CMU ASF units are inches * 0.45


# ------------------------------------------------------------------------------------------
# helpers


def bvh_positions(path: Path, frames) -> dict[str, np.ndarray]:
    """World positions ``{joint: [len(frames), 3]}`` of a BVH's joints at 0-based ``frames`` (bvhio)."""
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(path))
    joints = [j for j, _, _ in root.layout()]
    out = {j.Name: np.empty((len(frames), 3)) for j in joints}
    for i, f in enumerate(frames):
        root.loadPose(int(f))
        for j in joints:
            out[j.Name][i] = np.array(j.PositionWorld)
    out["__frames__"] = np.array([len(root.Keyframes)])
    return out


def angles_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angles ``[...]`` in degrees between vectors ``u, v [..., 3]``."""
    c = np.sum(u * v, -1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# ------------------------------------------------------------------------------------------
# synthetic fixtures with analytic answers


@pytest.fixture(scope="module")
def chain():
    return load_amc(SYNTHETIC / "tiny_chain.amc")


def test_chain_skeleton_layout(chain):
    sk = chain.skeleton
    # root, one joint per bone at the bone's start, one end site per leaf bone
    assert sk.names == ("root", "upper", "lower", "hipjoint", "lower_end", "hipjoint_end")
    assert sk.parents.tolist() == [-1, 0, 1, 0, 2, 3]
    # a joint's offset is its parent bone's length * direction; bones off the root start there
    np.testing.assert_allclose(sk.offsets, [[0, 0, 0], [0, 0, 0], [2, 0, 0], [0, 0, 0], [0, 1, 0], [0, -0.5, 0]])
    assert chain.bone_names == ("upper", "lower", "hipjoint")
    assert chain.bone_joint.tolist() == [1, 2, 3]
    assert chain.bone_end_joint.tolist() == [2, 4, 5]
    assert chain.length_unit == 0.45
    assert chain.asf.units == {"mass": 1.0, "length": 0.45, "angle": "deg"}
    assert chain.asf.dofs == (("rx",), ("rz",), ())
    assert chain.frame_ids.tolist() == [1, 2, 3]
    assert chain.fps == 120.0
    assert chain.warnings == ()


def test_chain_rest_pose(chain):
    pos = chain.world_positions()
    np.testing.assert_allclose(pos[0], chain.skeleton.rest_positions(), atol=1e-12)
    np.testing.assert_allclose(chain.bone_end_positions()[0], [[2, 0, 0], [2, 1, 0], [0, -0.5, 0]], atol=1e-12)


def test_chain_axis_frame_and_90_degree_dofs(chain):
    # upper: axis Rz(90) and dof rx=90 -> C Rx C^-1 turns about world +Y: +X -> -Z.
    # lower: rz=90 turns +Y -> -X in upper's frame, then upper's Ry(90): -X -> +Z.
    starts = chain.bone_start_positions()
    ends = chain.bone_end_positions()
    np.testing.assert_allclose(starts[1], [[0, 0, 0], [0, 0, -2], [0, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(ends[1], [[0, 0, -2], [0, 0, -1], [0, -0.5, 0]], atol=1e-12)
    # the bone's local rotation is exactly a quarter turn about world Y
    q = chain.motion.rotations[1, 1]
    np.testing.assert_allclose(quat.angle_between(q, quat.from_axis_angle([0, 1, 0], np.pi / 2)), 0, atol=1e-9)


def test_chain_root_translation_and_rotation(chain):
    # frame 3: frame 2's pose, root at (1, 2, 3) turned 90 degrees about Z (x -> y, y -> -x)
    ends = chain.bone_end_positions()[2]
    np.testing.assert_allclose(ends, [[1, 2, 1], [1, 2, 2], [1.5, 2, 3]], atol=1e-12)
    np.testing.assert_allclose(chain.motion.root_positions[2], [1, 2, 3])


def test_raw_values_kept(chain):
    assert set(chain.values) == {"root", "upper", "lower"}  # hipjoint has no dof, never in the AMC
    np.testing.assert_array_equal(chain.values["upper"][:, 0], [0, 90, 90])
    assert chain.values["root"].shape == (3, 6)


def test_fps_override():
    asf = read_asf(SYNTHETIC / "tiny_chain.asf")
    d = read_amc(SYNTHETIC / "tiny_chain.amc", asf, fps=30.0)
    assert d.fps == 30.0 and d.motion.frame_time == pytest.approx(1 / 30)
    np.testing.assert_allclose(d.world_positions(), load_amc(SYNTHETIC / "tiny_chain.amc").world_positions())
    with pytest.raises(AsfAmcError, match="fps"):
        read_amc(SYNTHETIC / "tiny_chain.amc", asf, fps=0.0)


def test_dof_orders_translations_and_length():
    d = load_amc(SYNTHETIC / "tiny_dofs.amc")
    assert d.asf.root_order == ("rz", "tx", "tz")
    assert d.asf.dofs == (("rz", "rx"), ("l",), ("tx", "ty", "tz"))
    assert d.skeleton.names == ("root", "a", "b", "c", "b_end", "c_end")
    assert d.motion.translations is not None
    pos = d.world_positions()
    # frame 1: root at (10, 5 from ASF position, 20), everything at rest
    np.testing.assert_allclose(pos[0], [[10, 5, 20], [10, 5, 20], [11, 5, 20], [10, 5, 20], [12, 5, 20], [10, 4, 20]], atol=1e-12)
    # frame 2 (bones listed in another order): root Rz(90); a: "rz rx" = 90 90, rz first:
    # +X -> +Y -> +Z; b: length 1 + 0.5; c: local tx=1 is world +Y, turned by the root to -X.
    np.testing.assert_allclose(pos[1], [[10, 5, 20], [10, 5, 20], [10, 5, 21], [9, 5, 20], [10, 5, 22.5], [10, 5, 20]], atol=1e-12)
    # the same through bone starts/ends
    np.testing.assert_allclose(d.bone_end_positions()[1], [[10, 5, 21], [10, 5, 22.5], [10, 5, 20]], atol=1e-12)


def test_radians(tmp_path):
    asf_text = (SYNTHETIC / "tiny_chain.asf").read_text().replace("angle deg", "angle rad").replace("axis 0 0 90", "axis 0 0 1.5707963267948966")
    amc_text = (SYNTHETIC / "tiny_chain.amc").read_text().replace(":DEGREES", "").replace(" 90", " 1.5707963267948966")
    asf = read_asf(write(tmp_path, "r.asf", asf_text))
    np.testing.assert_allclose(asf.axis_angles[0], [0, 0, 90])  # stored in degrees
    d = read_amc(write(tmp_path, "r.amc", amc_text), asf)
    np.testing.assert_allclose(d.world_positions(), load_amc(SYNTHETIC / "tiny_chain.amc").world_positions(), atol=1e-9)


def test_crlf_and_comments_read_the_same(tmp_path):
    asf_text = (SYNTHETIC / "tiny_chain.asf").read_text()
    amc_text = (SYNTHETIC / "tiny_chain.amc").read_text().replace("upper 90\n", "upper 90   # a comment\n", 1)
    a = write(tmp_path, "c.asf", "")
    a.write_bytes(asf_text.replace("\n", "\r\n").encode())
    m = write(tmp_path, "c.amc", "")
    m.write_bytes(amc_text.replace("\n", "\r\n").encode())
    d = load_amc(m)
    np.testing.assert_array_equal(d.world_positions(), load_amc(SYNTHETIC / "tiny_chain.amc").world_positions())


def test_irregular_amc_holds_missing_bones(tmp_path):
    asf = read_asf(SYNTHETIC / "tiny_chain.asf")
    m = write(tmp_path, "gap.amc", ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\nupper 90\nlower 0\n2\nlower 90\nroot 0 0 0 0 0 0\n")
    d = read_amc(m, asf)
    np.testing.assert_array_equal(d.values["upper"][:, 0], [90, 90])  # held from frame 1
    np.testing.assert_array_equal(d.values["lower"][:, 0], [0, 90])
    assert any("upper" in w and "gap.amc" in w for w in d.warnings)


def test_non_consecutive_frames_warn(tmp_path):
    asf = read_asf(SYNTHETIC / "tiny_chain.asf")
    m = write(tmp_path, "skip.amc", ":DEGREES\n1\nroot 0 0 0 0 0 0\nupper 0\nlower 0\n3\nroot 0 0 0 0 0 0\nupper 0\nlower 0\n")
    d = read_amc(m, asf)
    assert d.frame_ids.tolist() == [1, 3]
    assert any("not consecutive" in w for w in d.warnings)


def test_fast_and_line_parsers_agree(mocap):
    # the vectorised path reads regular files; the line parser is the fallback that names errors
    asf = read_asf(mocap / "cmu-asfamc/02/02.asf")
    path = mocap / "cmu-asfamc/02/02_01.amc"
    lines = asfamc._read_lines(path)
    start, _ = asfamc._amc_header(path, lines)
    counts = asfamc._bone_counts(asf)
    fast = asfamc._parse_regular(lines, start, counts)
    assert fast is not None
    slow = asfamc._parse_lines(path, lines, start, counts, asf.source, [])
    np.testing.assert_array_equal(fast[0], slow[0])
    assert set(fast[1]) == set(slow[1])
    for k in fast[1]:
        np.testing.assert_array_equal(fast[1][k], slow[1][k])


# ------------------------------------------------------------------------------------------
# errors


def test_error_unknown_bone_names_file_and_line(tmp_path):
    asf = read_asf(SYNTHETIC / "tiny_chain.asf")
    m = write(tmp_path, "bad.amc", ":DEGREES\n1\nroot 0 0 0 0 0 0\nupper 0\nelbow 3\n")
    with pytest.raises(AsfAmcError) as e:
        read_amc(m, asf)
    assert "bad.amc, line 5" in str(e.value) and "elbow" in str(e.value)
    assert e.value.line == 5 and isinstance(e.value, ValueError)


def test_error_wrong_count(tmp_path):
    asf = read_asf(SYNTHETIC / "tiny_chain.asf")
    m = write(tmp_path, "count.amc", ":DEGREES\n1\nroot 0 0 0 0 0 0\nupper 0 1\n")
    with pytest.raises(AsfAmcError, match=r"count\.amc, line 4: bone 'upper' needs 1 values, got 2"):
        read_amc(m, asf)


def test_error_non_numeric(tmp_path):
    asf = read_asf(SYNTHETIC / "tiny_chain.asf")
    m = write(tmp_path, "nan.amc", ":DEGREES\n1\nroot 0 0 0 0 0 0\nupper 0\nlower abc\n")
    with pytest.raises(AsfAmcError, match=r"nan\.amc, line 5: .*'abc'"):
        read_amc(m, asf)
    a = write(tmp_path, "nan.asf", (SYNTHETIC / "tiny_chain.asf").read_text().replace("length 2", "length two"))
    with pytest.raises(AsfAmcError, match=r"nan\.asf, line \d+: bone upper length"):
        read_asf(a)


def test_error_no_frames(tmp_path):
    asf = read_asf(SYNTHETIC / "tiny_chain.asf")
    with pytest.raises(AsfAmcError, match="no frames"):
        read_amc(write(tmp_path, "empty.amc", ":FULLY-SPECIFIED\n:DEGREES\n"), asf)
    with pytest.raises(AsfAmcError, match=r"line 2: expected a frame number"):
        read_amc(write(tmp_path, "junk.amc", ":DEGREES\nroot 0 0 0 0 0 0\n"), asf)


def test_error_missing_hierarchy(tmp_path):
    text = (SYNTHETIC / "tiny_chain.asf").read_text().split(":hierarchy")[0]
    with pytest.raises(AsfAmcError, match=r"nohier\.asf: no :hierarchy section"):
        read_asf(write(tmp_path, "nohier.asf", text))


def test_error_hierarchy_unknown_bone_and_orphans(tmp_path):
    text = (SYNTHETIC / "tiny_chain.asf").read_text()
    with pytest.raises(AsfAmcError, match=r"line \d+: :hierarchy names unknown bone 'forearm'"):
        read_asf(write(tmp_path, "h1.asf", text.replace("upper lower", "upper forearm")))
    with pytest.raises(AsfAmcError, match="bones missing from :hierarchy: lower"):
        read_asf(write(tmp_path, "h2.asf", text.replace("    upper lower\n", "")))
    with pytest.raises(AsfAmcError, match="unknown dof 'rw'"):
        read_asf(write(tmp_path, "h3.asf", text.replace("dof rz", "dof rw")))


def test_error_missing_file(tmp_path):
    with pytest.raises(AsfAmcError, match="cannot read file"):
        read_asf(tmp_path / "nowhere.asf")


# ------------------------------------------------------------------------------------------
# pairing


def test_find_asf_rules(tmp_path):
    for n in ("02.asf", "walk.asf", "charleston.asf", "take.asf"):
        write(tmp_path, n, "")
    assert find_asf_for(tmp_path / "take.amc").name == "take.asf"  # same stem
    assert find_asf_for(tmp_path / "02_01.amc").name == "02.asf"  # subject prefix
    assert find_asf_for(tmp_path / "walk_01.amc").name == "walk.asf"
    assert find_asf_for(tmp_path / "charleston2.amc").name == "charleston.asf"  # trailing digits
    with pytest.raises(AsfAmcError, match=r"05_01\.amc: cannot tell which skeleton.*02\.asf"):
        find_asf_for(tmp_path / "05_01.amc")
    only = tmp_path / "only"
    only.mkdir()
    write(only, "Skeleton.ASF", "")
    assert find_asf_for(only / "walking.amc").name == "Skeleton.ASF"  # the only one


def _manifest(mocap: Path) -> list[dict]:
    with open(mocap / "MANIFEST.tsv", newline="") as f:
        return [r for r in csv.DictReader(f, delimiter="\t") if r["format"] == "AMC"]


def test_every_amc_reads_with_its_pair(mocap):
    rows = _manifest(mocap)
    assert len(rows) >= 40
    for r in rows:
        amc = mocap / r["staged"]
        expected_asf = r["structure"].split(";")[0].removeprefix("skeleton=")
        asf = find_asf_for(amc)
        assert asf == mocap / expected_asf, r["staged"]
        d = read_amc(amc, read_asf(asf))
        f = int(r["frames"])
        assert d.n_frames == f, r["staged"]
        assert d.frame_ids[0] == 1 and d.frame_ids[-1] == f
        assert d.warnings == (), r["staged"]
        pos = world_positions(d.motion.slice(0, min(f, 200)))
        assert np.all(np.isfinite(pos))
        # the body's vertical extent in file units over the declared length unit: CMU ~ 60 inches
        height = np.median(pos[..., 1].max(1) - pos[..., 1].min(1))
        if "cmu-asfamc" in r["staged"]:
            assert d.length_unit == 0.45
            assert 1.3 < height * 0.0254 / 0.45 < 2.0, r["staged"]


def test_naturalmotion_endorphin(mocap):
    d = load_amc(mocap / "asfamc-other/naturalmotion-endorphin/walking.amc")
    assert d.asf.n_bones == 33
    assert d.length_unit == 0.01
    assert d.asf.root_order == ("tx", "ty", "tz", "rx", "ry", "rz")
    assert d.n_frames == 1741
    # dummy bones (no dof) never appear in the AMC; every other bone does
    assert set(d.values) == {"root"} | {n for n, dof in zip(d.asf.names, d.asf.dofs) if dof}
    assert "LowerSpineJoint_dum" in d.asf.names and d.asf.dofs[d.asf.index("LowerSpineJoint_dum")] == ()
    pos = d.world_positions()[::50]
    height = np.median(pos[..., 1].max(1) - pos[..., 1].min(1))
    assert 1.5 < height < 2.0  # this exporter's values are already metres


def test_crlf_variant_reads_identically(mocap):
    lf = load_amc(mocap / "cmu-asfamc/02/02_01.amc")
    crlf = load_amc(mocap / "cmu-asfamc/02/crlf-variant/walk_01.amc")
    assert crlf.asf.source.endswith("walk.asf")
    assert lf.skeleton.names == crlf.skeleton.names
    np.testing.assert_array_equal(lf.skeleton.offsets, crlf.skeleton.offsets)
    np.testing.assert_array_equal(lf.world_positions(), crlf.world_positions())


# ------------------------------------------------------------------------------------------
# ground truth: the same takes converted to BVH by others


@pytest.fixture(scope="module")
def take_01_01(mocap):
    return load_amc(mocap / "cmu-asfamc/01/01_01.amc")


def test_cmu_01_01_matches_cgspeed_bvh(mocap, take_01_01):
    """cgspeed's MotionBuilder BVH keeps CMU units and axes (its offsets are length * direction),
    prepends one T-pose frame, and drops the thorax's length (its Neck and shoulders sit at the
    thorax's start) and the wrist's. So legs and spine match directly and the upper body matches
    after moving it by the thorax bone's world vector."""
    d = take_01_01
    assert d.n_frames == 2751
    frames = np.arange(0, d.n_frames, 10)
    bvh = bvh_positions(mocap / "cmu-bvh-variants/cgspeed-motionbuilder/01_01.bvh", frames + 1)
    assert bvh["__frames__"][0] == 2752
    pos = d.world_positions()[frames]
    j = d.skeleton.index
    direct = {"root": "Hips", "lfemur": "LeftUpLeg", "ltibia": "LeftLeg", "lfoot": "LeftFoot", "ltoes": "LeftToeBase",
              "rfemur": "RightUpLeg", "rtibia": "RightLeg", "rfoot": "RightFoot", "rtoes": "RightToeBase",
              "upperback": "Spine", "thorax": "Spine1"}
    thorax = pos[:, j("lowerneck")] - pos[:, j("thorax")]
    shifted = {"upperneck": "Neck1", "head": "Head", "lhumerus": "LeftArm", "lradius": "LeftForeArm",
               "lwrist": "LeftHand", "rhumerus": "RightArm", "rradius": "RightForeArm", "rwrist": "RightHand"}
    cm = 1.0 / CMU_TO_CM  # one centimetre in file units
    for a, b in direct.items():
        err = np.linalg.norm(pos[:, j(a)] - bvh[b], axis=-1).max()
        assert err < 0.01 * cm, (a, b, err / cm)  # a tenth of a millimetre
    for a, b in shifted.items():
        err = np.linalg.norm(pos[:, j(a)] - thorax - bvh[b], axis=-1).max()
        assert err < 0.01 * cm, (a, b, err / cm)
    # the bone ends: the toe end sites
    ends = d.bone_end_positions(d.world_positions()[frames])
    assert np.linalg.norm(ends[:, d.asf.index("lfemur")] - bvh["LeftLeg"], axis=-1).max() < 0.01 * cm


def test_cmu_16_15_matches_imusim_bvh(mocap):
    """IMUSim ships a MotionBuilder 7.5 conversion of 16_15 in centimetres with CMU bone names,
    frame for frame (471). MotionBuilder keyed it every 4th frame (0, 4, 8, ...) and
    interpolated the frames between: those keyed frames match to a few micrometres, the
    interpolated ones to about half a millimetre (median)."""
    d = load_amc(mocap / "cmu-asfamc/16/16_15.amc")
    assert d.n_frames == 471
    frames = np.arange(8, d.n_frames - 8)
    bvh = bvh_positions(mocap / "cmu-bvh-variants/imusim/16_15.bvh", frames)
    assert bvh["__frames__"][0] == 471
    pos = d.world_positions() * CMU_TO_CM
    names = ["root"] + [n for n in d.asf.names if n in bvh]
    assert len(names) == 29  # root + every bone but the two hip joints (no dof)
    j = [d.skeleton.index(n) for n in names]
    ref = np.stack([bvh[n] for n in names], axis=1)

    def err(shift):
        return np.linalg.norm(pos[frames + shift][:, j] - ref, axis=-1)  # cm, [frames, joints]

    e = err(0)
    keyed = frames % 4 == 0
    assert e[keyed].max() < 0.01  # a tenth of a millimetre
    assert np.median(e[~keyed]) < 0.1 and np.percentile(e[~keyed], 95) < 1.0
    # frame for frame: a shift by one keyed frame is far off
    assert np.median(err(4)[keyed]) > 0.5 and np.median(err(-4)[keyed]) > 0.5


@pytest.mark.parametrize("take", ["02_01", "05_06"])
def test_retargeted_common_skeleton_bone_directions(mocap, take):
    """A retarget onto subject 01's proportions: positions differ, bone directions agree within
    a few degrees (a wrong rotation convention gives 20-80 degrees here)."""
    subject = take.split("_")[0]
    d = load_amc(mocap / f"cmu-asfamc/{subject}/{take}.amc")
    frames = np.arange(0, d.n_frames, 5)
    bvh = bvh_positions(mocap / f"cmu-bvh-variants/retargeted-common-skeleton/{take}.bvh", frames)
    assert bvh["__frames__"][0] == d.n_frames
    pos = d.world_positions()[frames]
    j = d.skeleton.index
    bones = [("lfemur", "ltibia", "LeftUpLeg", "LeftLeg"), ("ltibia", "lfoot", "LeftLeg", "LeftFoot"),
             ("rfemur", "rtibia", "RightUpLeg", "RightLeg"), ("rtibia", "rfoot", "RightLeg", "RightFoot"),
             ("lhumerus", "lradius", "LeftArm", "LeftForeArm"), ("lradius", "lwrist", "LeftForeArm", "LeftHand"),
             ("rhumerus", "rradius", "RightArm", "RightForeArm"), ("rradius", "rwrist", "RightForeArm", "RightHand"),
             ("root", "upperback", "Hips", "Spine"), ("upperback", "thorax", "Spine", "Spine1")]
    all_angles = []
    for a0, a1, b0, b1 in bones:
        ang = angles_deg(pos[:, j(a1)] - pos[:, j(a0)], bvh[b1] - bvh[b0])
        assert np.median(ang) < 6.0, (a0, np.median(ang))
        all_angles.append(ang)
    assert np.percentile(np.concatenate(all_angles), 90) < 12.0


def test_read_amc_takes_an_asf_path():
    d = read_amc(SYNTHETIC / "tiny_chain.amc", SYNTHETIC / "tiny_chain.asf", fps=60)
    assert d.fps == 60 and d.asf.name == "tiny_chain"
    np.testing.assert_allclose(d.world_positions(), load_amc(SYNTHETIC / "tiny_chain.amc").world_positions())


def test_error_malformed_bonedata(tmp_path):
    text = (SYNTHETIC / "tiny_chain.asf").read_text()
    head, rest = text.split(":bonedata")
    with pytest.raises(AsfAmcError, match="no bones in :bonedata"):
        read_asf(write(tmp_path, "nobones.asf", head + ":bonedata\n:hierarchy\n  begin\n  end\n"))
    unclosed = text.replace("    limits (-180.0 180.0)\n  end\n  begin\n     id 2", "    limits (-180.0 180.0)\n  begin\n     id 2", 1)
    with pytest.raises(AsfAmcError, match=r"unclosed\.asf, line \d+: 'begin' inside an open bone block"):
        read_asf(write(tmp_path, "unclosed.asf", unclosed))
