"""BVH reader and writer on hand-written fixtures with analytic expected values.

The fixtures live in tests/data/synthetic/bvh_*.bvh. Most are variants of ``bvh_chain.bvh``:

    Hips  OFFSET (1, 2, 3), channels X/Y/Zposition Z X Y rotation
    Chest OFFSET (0, 10, 0), Z X Y rotation
    Head  OFFSET (0, 5, 0),  Z X Y rotation, End Site (0, 2, 0)
    frame 0: root at (10, 20, 30), no rotation
    frame 1: root at (10, 20, 30), root Zrotation 90, Chest Xrotation 90

so the world positions are, by hand (Rz90 turns +Y to -X, Rx90 turns +Y to +Z):
frame 0: Hips (10, 20, 30), Chest (10, 30, 30), Head (10, 35, 30);
frame 1: Hips (10, 20, 30), Chest (0, 20, 30), Head (0, 20, 35).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.skeleton import Motion, Skeleton, canonical_skeleton, world_positions
from sketchanim.storage import bvh
from sketchanim.storage.bvh import (
    BvhDocument,
    BvhError,
    channel_values,
    default_channels,
    format_bvh,
    parse_bvh,
    read_bvh,
    write_bvh,
    write_document,
)

SYNTHETIC = Path(__file__).resolve().parents[1] / "data" / "synthetic"

@pytest.fixture(autouse=True, params=["kernel", "numpy"])
def scanner(request, monkeypatch):
    """Run every test with the compiled MOTION scanner and with the numpy-only path."""
    if request.param == "numpy":
        monkeypatch.setattr(bvh, "_kernel_enabled", lambda: False)
    elif not bvh._kernel_enabled():
        pytest.skip("numba JIT disabled: the compiled scanner is not used")
    return request.param


CHAIN_POSITIONS = np.array(
    [
        [[10, 20, 30], [10, 30, 30], [10, 35, 30]],
        [[10, 20, 30], [0, 20, 30], [0, 20, 35]],
    ],
    dtype=float,
)


def fixture(name: str):
    return SYNTHETIC / name


def check_chain(doc: BvhDocument, names=("Hips", "Chest", "Head")):
    assert doc.skeleton.names == names
    assert doc.skeleton.parents.tolist() == [-1, 0, 1]
    np.testing.assert_allclose(doc.skeleton.offsets, [[1, 2, 3], [0, 10, 0], [0, 5, 0]])
    assert doc.skeleton.orders == ("ZXY", "ZXY", "ZXY")
    assert doc.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    assert doc.channels[1] == doc.channels[2] == ("Zrotation", "Xrotation", "Yrotation")
    assert list(doc.end_sites) == [2]
    np.testing.assert_allclose(doc.end_sites[2], [0, 2, 0])
    assert doc.n_frames == 2
    assert doc.values.shape == (2, 12)
    assert doc.motion.translations is None
    np.testing.assert_allclose(world_positions(doc.motion), CHAIN_POSITIONS, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# Quirks that must be accepted


@pytest.mark.parametrize(
    "name",
    ["bvh_chain.bvh", "bvh_crlf.bvh", "bvh_mixed_endings.bvh", "bvh_tabs.bvh", "bvh_long_floats.bvh"],
)
def test_layout_quirks_read_the_same_chain(name):
    raw = fixture(name).read_bytes()
    if name == "bvh_crlf.bvh":
        assert raw.count(b"\r\n") == raw.count(b"\n") > 20
    if name == "bvh_mixed_endings.bvh":
        assert b"\r\n" in raw and b"\r\t" in raw and b"\n\t" in raw  # CRLF, lone CR and lone LF
    if name == "bvh_tabs.bvh":
        assert b"Frames:\t2" in raw and b"\t10 \t20" in raw
    doc = read_bvh(fixture(name))
    check_chain(doc)
    assert doc.frame_time == 0.04
    assert doc.motion.fps == pytest.approx(25.0)
    assert doc.warnings == ()
    assert doc.source == str(fixture(name))


def test_long_floats_keep_full_precision():
    doc = read_bvh(fixture("bvh_long_floats.bvh"))
    np.testing.assert_array_equal(doc.values[1], [10, 20, 30, 90, 0, 0, 0, 90, 0, 0, 0, 0])


def test_names_with_spaces_and_colons():
    doc = read_bvh(fixture("bvh_names.bvh"))
    check_chain(doc, ("mixamorig:Hips", "Upper Chest 01", "mixamorig:Head Top"))
    assert doc.skeleton.index("Upper Chest 01") == 1


def test_frame_time_without_leading_zero():
    doc = read_bvh(fixture("bvh_frame_time_dot.bvh"))
    assert doc.frame_time == 0.0083333
    assert doc.motion.fps == pytest.approx(1 / 0.0083333)
    check_chain(doc)


def test_no_trailing_newline():
    assert not fixture("bvh_no_trailing_newline.bvh").read_bytes().endswith(b"\n")
    check_chain(read_bvh(fixture("bvh_no_trailing_newline.bvh")))


def test_more_rows_than_declared_keeps_all_and_warns():
    doc = read_bvh(fixture("bvh_frames_more.bvh"))
    check_chain(doc)
    (w,) = doc.warnings
    assert str(fixture("bvh_frames_more.bvh")) in w
    assert "declares 1 frames but holds 2 rows" in w


def test_fewer_rows_than_declared_warns():
    doc = read_bvh(fixture("bvh_frames_fewer.bvh"))
    check_chain(doc)
    (w,) = doc.warnings
    assert str(fixture("bvh_frames_fewer.bvh")) in w
    assert "declares 5 frames but holds 2 rows" in w


def test_one_frame():
    doc = read_bvh(fixture("bvh_one_frame.bvh"))
    assert doc.n_frames == 1 and doc.warnings == ()
    np.testing.assert_allclose(world_positions(doc.motion)[0], CHAIN_POSITIONS[0])


def test_zero_length_bone():
    doc = read_bvh(fixture("bvh_zero_length_bone.bvh"))
    np.testing.assert_array_equal(doc.skeleton.offsets[1], [0, 0, 0])
    p = world_positions(doc.motion)
    # Chest sits on Hips; Head is 5 above Chest, turned by Rz90 * Rx90 in frame 1: +Y -> +Z.
    np.testing.assert_allclose(p[:, 1], p[:, 0])
    np.testing.assert_allclose(p[0, 2], [10, 25, 30], atol=1e-9)
    np.testing.assert_allclose(p[1, 2], [10, 20, 35], atol=1e-9)


def test_position_channels_on_child_and_root_offset():
    doc = read_bvh(fixture("bvh_child_positions.bvh"))
    m = doc.motion
    # Root: OFFSET (5, 5, 5) is replaced by the channel values (bvhio / Blender convention).
    np.testing.assert_allclose(m.root_positions, [[1, 2, 3], [1, 2, 3]])
    assert m.translations is not None and m.translations.shape == (2, 3, 3)
    np.testing.assert_allclose(m.translations[:, 0], m.root_positions)
    np.testing.assert_allclose(m.translations[:, 1], [[4, 0, 0], [4, 0, 0]])  # all three channels
    np.testing.assert_allclose(m.translations[:, 2], [[0, 7, 0], [0, 7, 0]])  # Yposition only
    assert doc.skeleton.orders == ("ZYX", "ZXY", "ZXY")  # Hand: Zrotation only, X and Y appended
    p = world_positions(m)
    np.testing.assert_allclose(p[:, 1], [[5, 2, 3], [5, 2, 3]], atol=1e-9)
    np.testing.assert_allclose(p[:, 2], [[5, 9, 3], [5, 9, 3]], atol=1e-9)
    # Hand's own Zrotation 90 in frame 1 turns its End Site child direction, not its position.
    np.testing.assert_allclose(quat.rotate(m.rotations[1, 2], [0, 1, 0]), [-1, 0, 0], atol=1e-12)


def test_zero_channel_joints_and_per_joint_orders():
    doc = read_bvh(fixture("bvh_zero_channels.bvh"))
    assert doc.skeleton.names == ("Hips", "A", "B", "C", "D")
    assert doc.channels[3] == () and doc.channels[4] == ()  # "CHANNELS 0" and no CHANNELS line
    assert doc.skeleton.orders[1:3] == ("XYZ", "YXZ")
    assert doc.values.shape == (1, 12)
    np.testing.assert_allclose(doc.motion.rotations[0, 3], [1, 0, 0, 0])
    p = world_positions(doc.motion)[0]
    # A = Rx90 @ Ry90 and B = Ry90 @ Rx90, composed as their channels are listed.
    np.testing.assert_allclose(p[0], [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(p[1], [0, 10, 0], atol=1e-9)
    # B's offset +5Y under A: Ry90 keeps +Y, Rx90 turns it to +Z.
    np.testing.assert_allclose(p[2], [0, 10, 5], atol=1e-9)
    # C's offset +Y under A B: Rx90 -> +Z, Ry90 -> +X, then Ry90 -> -Z, Rx90 -> +Y. (The other
    # composition order, Ry90 @ Rx90 for A, would put C at +X instead.)
    np.testing.assert_allclose(p[3], [0, 11, 5], atol=1e-9)
    # D's offset +2Z under A B (C has no channels): Rx90 -> -Y, Ry90 keeps it, Ry90 keeps it, Rx90 -> -Z.
    np.testing.assert_allclose(p[4], [0, 11, 3], atol=1e-9)
    assert list(doc.end_sites) == [4]


def test_rotations_are_unit_quaternions_of_the_channels():
    doc = read_bvh(fixture("bvh_chain.bvh"))
    np.testing.assert_allclose(np.linalg.norm(doc.motion.rotations, axis=-1), 1.0)
    expected = quat.from_euler(np.array([[90.0, 0, 0], [0, 90, 0]]), "ZXY")
    got = doc.motion.rotations[1, :2]
    assert np.all(quat.angle_between(got, expected) < 1e-12)


def test_parse_bvh_string_source_and_bom():
    text = fixture("bvh_chain.bvh").read_text()
    doc = parse_bvh("\ufeff" + text, source="memory.bvh")
    check_chain(doc)
    assert doc.source == "memory.bvh"
    with pytest.raises(BvhError, match=r"^<string>, line 25"):
        parse_bvh(text.replace("0 90 0 0 0 0\n", "0 90 0 0 0 x\n"))


def test_latin1_names_are_read_with_a_warning(tmp_path):
    p = tmp_path / "latin1.bvh"
    p.write_bytes(fixture("bvh_chain.bvh").read_bytes().replace(b"Chest", b"Ch\xe9st"))
    doc = read_bvh(p)
    assert doc.skeleton.names[1] == "Ch\u00e9st"
    assert any("Latin-1" in w and str(p) in w for w in doc.warnings)


def test_duplicate_names_are_renamed_with_a_warning():
    text = fixture("bvh_chain.bvh").read_text().replace("JOINT Head", "JOINT Chest")
    doc = parse_bvh(text, "dup.bvh")
    assert doc.skeleton.names == ("Hips", "Chest", "Chest.001")
    assert any("dup.bvh, line 10" in w and "duplicate" in w for w in doc.warnings)


def test_brace_on_the_joint_line_and_lower_case_channels():
    text = (
        "HIERARCHY\nROOT Hips {\n OFFSET 0 0 0\n CHANNELS 6 xposition yposition zposition zrotation xrotation yrotation\n"
        " JOINT Leg {\n  OFFSET 0 -1 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n }\n}\n"
        "MOTION\nFrames: 1\nFrame Time: 0.5\n1 2 3 0 0 0 0 0 0\n"
    )
    doc = parse_bvh(text)
    assert doc.skeleton.names == ("Hips", "Leg")
    assert doc.channels[0][0] == "Xposition"
    np.testing.assert_allclose(world_positions(doc.motion)[0], [[1, 2, 3], [1, 1, 3]])
    assert doc.motion.fps == 2.0


# ---------------------------------------------------------------------------------------------
# Errors name the file and the line


@pytest.mark.parametrize(
    "name, line, words",
    [
        ("bvh_err_missing_brace.bvh", 20, ["missing '}'", "'Hips'", "opened at line 2"]),
        ("bvh_err_unknown_channel.bvh", 9, ["unknown channel 'Xscale'", "'Chest'"]),
        ("bvh_err_non_numeric.bvh", 25, ["frame 1", "'abc'", "Chest.Xrotation", "not a number"]),
        ("bvh_err_row_length.bvh", 25, ["frame 1 has 11 values, expected 12"]),
        ("bvh_err_nan.bvh", 25, ["frame 1", "nan", "Chest.Xrotation", "not finite"]),
        ("bvh_err_inf.bvh", 24, ["frame 0", "-inf", "Hips.Yrotation", "not finite"]),
    ],
)
def test_errors_name_file_and_line(name, line, words):
    path = fixture(name)
    with pytest.raises(BvhError) as info:
        read_bvh(path)
    e = info.value
    assert isinstance(e, ValueError)
    assert e.source == str(path) and e.line == line
    msg = str(e)
    assert msg.startswith(f"{path}, line {line}: ")
    for w in words:
        assert w in msg, msg


CHAIN_TEXT = None


def chain_text() -> str:
    global CHAIN_TEXT
    if CHAIN_TEXT is None:
        CHAIN_TEXT = fixture("bvh_chain.bvh").read_text()
    return CHAIN_TEXT


@pytest.mark.parametrize(
    "old, new, line, words",
    [
        ("HIERARCHY", "HIERARCHX", 1, ["expected HIERARCHY"]),
        ("OFFSET 0.0 10.0 0.0", "OFFSET 0.0 ten 0.0", 8, ["'ten' is not a number"]),
        ("OFFSET 0.0 10.0 0.0", "OFFSET 0.0 nan 0.0", 8, ["not a finite number"]),
        ("CHANNELS 3 Zrotation Xrotation Yrotation\n\t\tJOINT", "CHANNELS 4 Zrotation Xrotation Yrotation\n\t\tJOINT", 9,
         ["declares 4 channels but lists 3"]),
        ("CHANNELS 3 Zrotation Xrotation Yrotation\n\t\tJOINT", "CHANNELS 2 Zrotation Xrotation Yrotation\n\t\tJOINT", 9,
         ["declares 2 channels but lists more"]),
        ("CHANNELS 3 Zrotation Xrotation Yrotation\n\t\tJOINT", "CHANNELS 3 Zrotation Xrotation Zrotation\n\t\tJOINT", 9,
         ["Zrotation listed twice"]),
        ("CHANNELS 3 Zrotation Xrotation Yrotation\n\t\tJOINT", "CHANNELS x Zrotation Xrotation Yrotation\n\t\tJOINT", 9,
         ["channel count 'x'"]),
        ("\t\tJOINT Head", "\t\tBONE Head", 10, ["unexpected 'BONE'"]),
        ("Frames: 2", "Frames: two", 22, ["frame count 'two'"]),
        ("Frames: 2", "Count: 2", 22, ["expected 'Frames: N'"]),
        ("Frame Time: 0.04", "Frame Time: 0", 23, ["frame time must be a positive number"]),
        ("Frame Time: 0.04", "Frame Time: fast", 23, ["frame time 'fast'"]),
        ("Frame Time: 0.04\n", "", 23, ["expected 'Frame Time: T'"]),
        ("MOTION", "MOTIONS", 21, ["unexpected 'MOTIONS'"]),
        ("}\nMOTION", "}\n}\nMOTION", 21, ["unmatched '}'"]),
        ("\t\t\tEnd Site\n\t\t\t{", "\t\t\tEnd Site\n\t\t\t(", 15, ["missing '{' after End Site"]),
        ("10 20 30 90 0 0 0 90 0 0 0 0", "10 20 30 90 0 0 0 90 0 0 0 0 1", 25, ["frame 1 has 13 values"]),
        ("10 20 30 90 0 0 0 90 0 0 0 0", "10 20 30 90 0 0 0 1.0.0 0 0 0 0", 25, ["'1.0.0'"]),
        ("10 20 30 90 0 0 0 90 0 0 0 0", "10 20 30 90 0 0 0 0x10 0 0 0 0", 25, ["'0x10'"]),
    ],
)
def test_header_and_motion_errors(old, new, line, words):
    text = chain_text()
    assert old in text
    with pytest.raises(BvhError) as info:
        parse_bvh(text.replace(old, new, 1), "bad.bvh")
    assert info.value.line == line, str(info.value)
    assert str(info.value).startswith(f"bad.bvh, line {line}: ")
    for w in words:
        assert w in str(info.value), str(info.value)


def test_file_level_errors():
    with pytest.raises(BvhError, match=r"^e\.bvh, line 1: empty file"):
        parse_bvh("", "e.bvh")
    with pytest.raises(BvhError, match="no MOTION section"):
        parse_bvh(chain_text().split("MOTION")[0], "e.bvh")
    with pytest.raises(BvhError, match="file ends where"):
        parse_bvh("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0", "e.bvh")
    with pytest.raises(FileNotFoundError):
        read_bvh(SYNTHETIC / "does_not_exist.bvh")


# ---------------------------------------------------------------------------------------------
# Writing


def test_write_document_round_trip_is_exact(tmp_path):
    for name in ["bvh_chain.bvh", "bvh_child_positions.bvh", "bvh_zero_channels.bvh", "bvh_names.bvh"]:
        doc = read_bvh(fixture(name))
        out = tmp_path / name
        write_document(out, doc)
        back = read_bvh(out)
        assert back.skeleton.names == doc.skeleton.names
        assert back.channels == doc.channels
        assert back.skeleton.orders == doc.skeleton.orders
        np.testing.assert_array_equal(back.skeleton.offsets, doc.skeleton.offsets)
        assert back.end_sites.keys() == doc.end_sites.keys()
        for k in doc.end_sites:
            np.testing.assert_array_equal(back.end_sites[k], doc.end_sites[k])
        assert back.frame_time == doc.frame_time
        # Hand-written integer angles survive exactly.
        np.testing.assert_allclose(back.values, doc.values, atol=1e-12)
        np.testing.assert_allclose(world_positions(back.motion), world_positions(doc.motion), atol=1e-9)
        # Writing our own file again gives the same bytes.
        out2 = tmp_path / ("again_" + name)
        write_document(out2, back)
        assert out2.read_bytes() == out.read_bytes()


def test_write_bvh_default_channels_and_format(tmp_path):
    doc = read_bvh(fixture("bvh_chain.bvh"))
    out = tmp_path / "w.bvh"
    write_bvh(out, doc.skeleton, doc.motion, doc.end_sites)
    text = out.read_text()
    assert "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n" in text
    assert "\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n" in text
    assert "\t\t\tEnd Site\n\t\t\t{\n\t\t\t\tOFFSET 0.000000 2.000000 0.000000\n\t\t\t}\n" in text
    assert "Frames: 2\nFrame Time: 0.04\n" in text
    assert text.endswith("10.000000 20.000000 30.000000 90.000000 0.000000 0.000000 "
                         "0.000000 90.000000 0.000000 0.000000 0.000000 0.000000\n")
    assert "-0.000000" not in text


def test_write_bvh_with_translations_adds_position_channels(tmp_path):
    doc = read_bvh(fixture("bvh_child_positions.bvh"))
    chans = default_channels(doc.skeleton, with_translations=True)
    assert chans[1] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    out = tmp_path / "t.bvh"
    write_bvh(out, doc.skeleton, doc.motion, doc.end_sites)
    back = read_bvh(out)
    assert back.channels == chans
    np.testing.assert_allclose(back.motion.translations, doc.motion.translations, atol=1e-12)
    np.testing.assert_allclose(world_positions(back.motion), world_positions(doc.motion), atol=1e-9)


def test_write_random_motion_every_order(tmp_path):
    rng = np.random.default_rng(7)
    orders = ("ZYX", "ZXY", "XYZ", "YXZ", "XZY", "YZX")
    j = len(orders)
    sk = Skeleton([f"j{i}" for i in range(j)], [-1] + list(range(j - 1)), rng.normal(size=(j, 3)), orders)
    rot = quat.normalize(rng.normal(size=(50, j, 4)))
    m = Motion(sk, rot, rng.normal(size=(50, 3)) * 100, 120.0)
    out = tmp_path / "r.bvh"
    write_bvh(out, sk, m, precision=6)
    back = read_bvh(out)
    assert back.skeleton.orders == orders
    assert back.frame_time == pytest.approx(1 / 120.0, rel=1e-9)
    ang = np.degrees(quat.angle_between(back.motion.rotations, rot))
    assert ang.max() < 1e-4
    np.testing.assert_allclose(back.motion.root_positions, m.root_positions, atol=6e-7)
    # The Euler angles written are the ones channel_values gives, to the printed precision.
    np.testing.assert_allclose(back.values, channel_values(m), atol=6e-7)


def test_write_canonical_skeleton(tmp_path):
    sk = canonical_skeleton()
    m = Motion(sk, quat.identity((3, sk.n_joints)), np.tile(sk.offsets[0], (3, 1)), 30.0)
    out = tmp_path / "canon.bvh"
    write_bvh(out, sk, m)
    back = read_bvh(out)
    assert back.skeleton.names == sk.names
    np.testing.assert_array_equal(back.skeleton.parents, sk.parents)
    np.testing.assert_allclose(world_positions(back.motion)[0], sk.rest_positions(), atol=1e-6)


def test_write_refuses_what_channels_cannot_hold(tmp_path):
    doc = read_bvh(fixture("bvh_chain.bvh"))
    chans = list(doc.channels)
    chans[1] = ("Zrotation",)  # Chest turns about X in frame 1
    with pytest.raises(ValueError, match=r"'Chest' rotates about X"):
        write_bvh(tmp_path / "x.bvh", doc.skeleton, doc.motion, channels=chans)
    chans = list(doc.channels)
    chans[0] = ("Zrotation", "Xrotation", "Yrotation")  # root moves away from its OFFSET
    with pytest.raises(ValueError, match=r"'Hips' moves along X"):
        write_bvh(tmp_path / "x.bvh", doc.skeleton, doc.motion, channels=chans)
    with pytest.raises(ValueError, match="unknown channel"):
        write_bvh(tmp_path / "x.bvh", doc.skeleton, doc.motion, channels=[("Xscale",), (), ()])
    sk = Skeleton(["a {", "b"], [-1, 0], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="cannot be written"):
        format_bvh(sk, Motion(sk, quat.identity((1, 2)), np.zeros((1, 3)), 30))
    # Nothing was left behind by the failed writes.
    assert list(tmp_path.iterdir()) == []


def test_write_is_atomic(tmp_path, monkeypatch):
    doc = read_bvh(fixture("bvh_chain.bvh"))
    out = tmp_path / "a.bvh"
    out.write_text("old contents")
    os.chmod(out, 0o640)
    write_document(out, doc)
    assert read_bvh(out).n_frames == 2
    assert (out.stat().st_mode & 0o777) == 0o640  # permissions of the file it replaced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bvh"]

    # A failure while writing leaves the old file untouched and no temporary file.
    before = out.read_bytes()

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        write_document(out, doc)
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bvh"]


# ---------------------------------------------------------------------------------------------
# The compiled scanner


def _number_tokens() -> list[str]:
    rng = np.random.default_rng(1)
    vals = np.concatenate([rng.normal(size=700) * 10.0 ** rng.integers(-30, 30, 700), rng.uniform(-180, 180, 700)])
    forms = ["%r", "%.6f", "%.3e", "%.17g", "%g", "%.10f", "%.20f"]
    toks = [(forms[k % 7] % v) if forms[k % 7] != "%r" else repr(v) for k, v in enumerate(vals.tolist())]
    return toks + [
        ".5", "-.25", "5.", "+3", "-0", "0.000", "1e5", "1E-5", "00012.5000", "1e400", "1e-400", "nan", "-inf",
        "123456789012345678901234567890", "0.1234567890123456789012", "9007199254740993", "1e22", "1e23",
        "123456789012345e-22", "-0.0e10",
    ]


def test_scanner_values_are_bit_identical_to_float(scanner, monkeypatch):
    toks = _number_tokens()
    n_ch = 10
    toks = toks[: len(toks) // n_ch * n_ch]
    rows = [" ".join(toks[i : i + n_ch]) for i in range(0, len(toks), n_ch)]
    ref = np.array([float(t) for t in toks]).reshape(-1, n_ch)
    ok = np.isfinite(ref).all(axis=1)  # non-finite rows are refused, tested elsewhere
    rows = [r for r, k in zip(rows, ok) if k]
    ref = ref[ok]
    text = (
        "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation\n"
        "JOINT b\n{\nOFFSET 0 1 0\nCHANNELS 4 Xposition Xrotation Yrotation Zrotation\n}\n}\n"
        f"MOTION\nFrames: {len(rows)}\nFrame Time: 0.01\n" + "\n".join(rows) + "\n"
    )
    for capacity in (4096, 3):  # 3: too many slow tokens, the block goes to numpy instead
        monkeypatch.setattr(bvh, "_SLOW_CAPACITY", capacity)
        got = parse_bvh(text).values
        assert np.array_equal(got, ref)
        assert np.array_equal(np.signbit(got), np.signbit(ref))
