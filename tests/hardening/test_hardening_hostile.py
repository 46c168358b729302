"""Specific hostile inputs: huge counts, NaN/inf, deep and huge hierarchies, cycles, garbage,
wrong encodings, empty files, folders. Each is refused with the reader's typed error (a
ValueError naming the file and line) or read within a memory bound; none crashes."""

from __future__ import annotations

import random
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from _oracles import bounded  # noqa: E402  (tests/hardening on sys.path)
from sketchanim.storage.asfamc import MAX_BONES, AsfAmcError, read_amc, read_asf
from sketchanim.storage.bvh import MAX_JOINTS, BvhError, parse_bvh, read_bvh

ROT = "CHANNELS 3 Zrotation Xrotation Yrotation"


def bvh_text(body_joints: str, n_channels: int, frames_line: str, rows: str) -> str:
    return (
        "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        + body_joints
        + "}\nMOTION\n"
        + frames_line
        + "\nFrame Time: 0.033333\n"
        + rows
    )


def nested(n: int) -> str:
    """``n`` JOINTs each inside the previous one, an End Site at the bottom."""
    opens = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\n{ROT}\n" for i in range(n))
    return opens + "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * n


def write(tmp_path: Path, name: str, data) -> Path:
    p = tmp_path / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return p


# ------------------------------------------------------------------------------ BVH


def test_huge_frame_count_over_a_tiny_body_allocates_nothing_big(tmp_path):
    p = write(tmp_path, "huge.bvh", bvh_text("", 6, "Frames: 999999999999", "0 0 0 0 0 0\n"))
    doc = bounded(lambda: read_bvh(p), 1000)  # AssertionError past 64 MB
    assert doc.n_frames == 1
    assert any("declares 999999999999 frames but holds 1 rows" in w and "huge.bvh" in w for w in doc.warnings)


def test_huge_frame_count_without_channels_keeps_the_lines_present(tmp_path):
    text = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\nMOTION\nFrames: 999999999999\nFrame Time: 0.01\n\n\n"
    p = write(tmp_path, "nochan.bvh", text)
    doc = bounded(lambda: read_bvh(p), len(text))
    assert doc.n_frames <= 3 and doc.values.shape[1] == 0
    assert any("999999999999" in w for w in doc.warnings)


@pytest.mark.parametrize("frames", ["Frames: 99999999999999999999999999999999999999", "Frames: -5", "Frames: 1e9", "Frames: nan"])
def test_unusable_frame_counts_are_bvh_errors(tmp_path, frames):
    p = write(tmp_path, "frames.bvh", bvh_text("", 6, frames, "0 0 0 0 0 0\n"))
    if frames.endswith("99999"):  # a whole number: read, with the disagreement as a warning
        assert read_bvh(p).n_frames == 1
        return
    with pytest.raises(BvhError, match=r"frames\.bvh, line 8: .*frame count"):
        read_bvh(p)


@pytest.mark.parametrize(
    "value, where",
    [("nan", "line 10"), ("-inf", "line 10"), ("1e400", "line 10"), ("Infinity", "line 10")],
)
def test_non_finite_motion_values_name_the_line(tmp_path, value, where):
    p = write(tmp_path, "nan.bvh", bvh_text("", 6, "Frames: 1", f"0 0 0 {value} 0 0\n"))
    with pytest.raises(BvhError, match=rf"nan\.bvh, {where}: frame 0: .*Hips\.Zrotation is not"):
        read_bvh(p)


@pytest.mark.parametrize("offset", ["nan 0 0", "0 inf 0", "0 0 1e999"])
def test_non_finite_offsets_name_the_line(tmp_path, offset):
    p = write(tmp_path, "off.bvh", bvh_text("", 6, "Frames: 1", "0 0 0 0 0 0\n").replace("OFFSET 0 0 0", f"OFFSET {offset}"))
    with pytest.raises(BvhError, match=r"off\.bvh, line 4: OFFSET of 'Hips'.*not a finite number"):
        read_bvh(p)


@pytest.mark.parametrize("frame_time", ["0", "-0.01", "nan", "inf", "1e-320"])
def test_unusable_frame_times_are_bvh_errors(tmp_path, frame_time):
    p = write(tmp_path, "ft.bvh", bvh_text("", 6, "Frames: 1", "0 0 0 0 0 0\n").replace("0.033333", frame_time))
    with pytest.raises(BvhError, match=r"ft\.bvh, line 9: frame time must be a positive number"):
        read_bvh(p)


def test_deep_hierarchy_below_the_limit_is_read_iteratively():
    n = 3000  # far deeper than Python's recursion limit
    text = bvh_text(nested(n), 6 + 3 * n, "Frames: 1", " ".join(["0"] * (6 + 3 * n)) + "\n")
    doc = parse_bvh(text, "deep.bvh")
    assert doc.skeleton.n_joints == n + 1
    np.testing.assert_array_equal(doc.skeleton.parents[1:], np.arange(n))


def test_1e5_nested_joints_are_refused_without_recursion():
    n = 100_000
    text = bvh_text(nested(n), 6 + 3 * n, "Frames: 1", "0\n")
    with pytest.raises(BvhError, match=rf"deep\.bvh, line \d+: more than {MAX_JOINTS} joints"):
        bounded(lambda: parse_bvh(text, "deep.bvh"), len(text))


def test_1e6_joints_are_refused_within_a_memory_bound():
    n = 1_000_000
    text = bvh_text("".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\n}}\n" for i in range(n)), 6, "Frames: 1", "0 0 0 0 0 0\n")
    with pytest.raises(BvhError, match=rf"wide\.bvh, line \d+: more than {MAX_JOINTS} joints"):
        # Refused before tokenising: far less than the 2.5 GB a full parse took.
        bounded(lambda: parse_bvh(text, "wide.bvh"), 0)


def test_joint_limit_holds_for_lone_cr_line_endings():
    n = MAX_JOINTS + 1
    text = bvh_text("".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\n}}\n" for i in range(n)), 6, "Frames: 1", "0 0 0 0 0 0\n")
    with pytest.raises(BvhError, match=f"more than {MAX_JOINTS} joints"):
        parse_bvh(text.replace("\n", "\r"), "cr.bvh")


@pytest.mark.parametrize("seed", range(5))
def test_binary_garbage_is_refused(tmp_path, seed):
    data = random.Random(seed).randbytes(20_000)
    p = write(tmp_path, f"garbage{seed}.bvh", data)
    with pytest.raises(BvhError, match=rf"garbage{seed}\.bvh, line \d+"):
        read_bvh(p)


def test_garbage_after_a_valid_header(tmp_path):
    head = bvh_text("", 6, "Frames: 2", "0 0 0 0 0 0\n")
    p = write(tmp_path, "tail.bvh", head.encode() + random.Random(1).randbytes(3000))
    with pytest.raises(BvhError, match=r"tail\.bvh, line \d+: frame \d"):
        read_bvh(p)


def test_wrong_encodings(tmp_path):
    text = bvh_text("JOINT Kn\u00e9e\n{\nOFFSET 0 1 0\n" + ROT + "\n}\n", 9, "Frames: 1", " ".join(["0"] * 9) + "\n")
    latin = read_bvh(write(tmp_path, "latin1.bvh", text.encode("latin-1")))
    assert latin.skeleton.names[1] == "Kn\u00e9e" and any("Latin-1" in w for w in latin.warnings)
    assert read_bvh(write(tmp_path, "bom8.bvh", b"\xef\xbb\xbf" + text.encode())).skeleton.names[1] == "Kn\u00e9e"
    utf16 = read_bvh(write(tmp_path, "utf16.bvh", text.encode("utf-16")))
    assert utf16.skeleton.names[1] == "Kn\u00e9e" and any("UTF-16" in w for w in utf16.warnings)
    with pytest.raises(BvhError, match=r"odd\.bvh, line 1: not a BVH file"):  # BOM, then not UTF-16
        read_bvh(write(tmp_path, "odd.bvh", b"\xff\xfe" + text.encode()))


def test_empty_and_blank_files(tmp_path):
    for name, data in [("empty.bvh", b""), ("blank.bvh", b"\n\r\n \t \n"), ("nul.bvh", b"\0" * 64)]:
        with pytest.raises(BvhError, match=re.escape(name) + r", line \d+"):
            read_bvh(write(tmp_path, name, data))


def test_a_folder_instead_of_a_file(tmp_path):
    folder = tmp_path / "folder.bvh"
    folder.mkdir()
    with pytest.raises(OSError, match="folder.bvh"):  # documented: OSError names the path
        read_bvh(folder)
    with pytest.raises(AsfAmcError, match=r"folder\.asf: cannot read file"):
        (tmp_path / "folder.asf").mkdir()
        read_asf(tmp_path / "folder.asf")


def test_cli_refuses_hostile_files_without_a_traceback(tmp_path):
    (tmp_path / "dir.bvh").mkdir()
    files = {
        "garbage.bvh": random.Random(7).randbytes(5000),
        "utf16.bvh": "HIERARCHY\nROOT a\n".encode("utf-16"),
        "empty.bvh": b"",
        "nan.bvh": bvh_text("", 6, "Frames: 1", "nan 0 0 0 0 0\n").encode(),
    }
    for name, data in files.items():
        write(tmp_path, name, data)
    for name in list(files) + ["dir.bvh"]:
        proc = subprocess.run(
            [sys.executable, "-m", "sketchanim", "inspect", str(tmp_path / name)], capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 1, (name, proc.stderr)
        assert "Traceback" not in proc.stderr and name in proc.stderr, proc.stderr


# ------------------------------------------------------------------------------ ASF / AMC

ASF_HEAD = (
    ":version 1.10\n:name hostile\n:units\n  mass 1.0\n  length 1\n  angle deg\n:root\n  order TX TY TZ RX RY RZ\n"
    "  axis XYZ\n  position 0 0 0\n  orientation 0 0 0\n:bonedata\n"
)


def asf_text(names, hierarchy: list[str], direction: str = "0 1 0", length: str = "1") -> str:
    bones = "".join(
        f"  begin\n    id {k + 1}\n    name {n}\n    direction {direction}\n    length {length}\n    axis 0 0 0 XYZ\n"
        "    dof rx ry rz\n  end\n"
        for k, n in enumerate(names)
    )
    return ASF_HEAD + bones + ":hierarchy\n  begin\n" + "".join(f"    {h}\n" for h in hierarchy) + "  end\n"


@pytest.mark.parametrize(
    "hierarchy, cycle",
    [
        (["root a", "a b", "b c", "c b"], None),  # c already has b as parent: second parent
        (["b c", "c b", "root a"], "b, c"),
        (["a a"], "a"),
        (["root x", "a b", "b c", "c a"], "a, b, c"),
    ],
)
def test_cyclic_hierarchies_are_refused(tmp_path, hierarchy, cycle):
    names = sorted({t for h in hierarchy for t in h.split()} - {"root"})
    p = write(tmp_path, "cycle.asf", asf_text(names, hierarchy))
    with pytest.raises(AsfAmcError, match=r"cycle\.asf") as info:
        read_asf(p)
    if cycle is not None:
        assert f":hierarchy has a cycle through {cycle}" in str(info.value)
    else:
        assert "second parent" in str(info.value)


def test_deep_asf_listed_leaf_first_is_sorted_in_linear_time(tmp_path):
    n = 5000  # took 10 s with a sweep per level; a hostile 10^5 would not finish
    names = [f"b{i}" for i in range(n)]
    p = write(tmp_path, "deep.asf", asf_text(names[::-1], ["root b0"] + [f"b{i} b{i + 1}" for i in range(n - 1)]))
    asf = read_asf(p)
    assert asf.names == tuple(names)
    np.testing.assert_array_equal(asf.parents, np.arange(-1, n - 1))


def test_too_many_bones_are_refused(tmp_path):
    n = MAX_BONES + 1
    names = [f"b{i}" for i in range(n)]
    p = write(tmp_path, "many.asf", asf_text(names, ["root " + " ".join(names)]))
    with pytest.raises(AsfAmcError, match=rf"many\.asf, line \d+: more than {MAX_BONES} bones"):
        read_asf(p)


@pytest.mark.parametrize("field, value", [("direction", "nan 1 0"), ("direction", "0 inf 0"), ("length", "1e400")])
def test_non_finite_asf_numbers_name_the_line(tmp_path, field, value):
    kw = {field: value}
    p = write(tmp_path, "nan.asf", asf_text(["a"], ["root a"], **kw))
    with pytest.raises(AsfAmcError, match=rf"nan\.asf, line \d+: bone a {field}: not a finite number"):
        read_asf(p)


@pytest.mark.parametrize("value", ["nan", "inf", "-1e400"])
def test_non_finite_amc_values_name_the_line(tmp_path, value):
    asf = read_asf(write(tmp_path, "s.asf", asf_text(["a", "b"], ["root a", "a b"])))
    frames = "".join(f"{k}\nroot 0 0 0 0 0 0\na 1 2 3\nb 4 5 6\n" for k in range(1, 5))
    frames = frames.replace("b 4 5 6\n", f"b 4 {value} 6\n", 3)  # frames 1-3 regular, bad value in 3
    p = write(tmp_path, "m.amc", ":FULLY-SPECIFIED\n:DEGREES\n" + frames)
    with pytest.raises(AsfAmcError, match=rf"m\.amc, line 6: bone 'b': not a finite number: '{value}'"):
        read_amc(p, asf)


def test_amc_garbage_and_empty(tmp_path):
    asf = read_asf(write(tmp_path, "s.asf", asf_text(["a"], ["root a"])))
    for name, data in [("g.amc", random.Random(3).randbytes(4000)), ("e.amc", b""), ("h.amc", b":DEGREES\n")]:
        with pytest.raises(AsfAmcError, match=name.replace(".", r"\.")):
            read_amc(write(tmp_path, name, data), asf)


def test_offsets_near_float_max_are_a_mapping_error_naming_the_file(mocap, tmp_path):
    """Found by bench/fuzz_long.py: the figure's height overflowed to inf in the loader."""
    from _mutate import cut_bvh
    from sketchanim.storage.loader import MappingError, load_clip

    data = cut_bvh(mocap / "cmu-bvh-variants/cgspeed-3dsmax/131_01.bvh")
    i = data.index(b"OFFSET", data.index(b"JOINT LeftHip"))
    k = data.index(b"\r", i)
    p = write(tmp_path, "huge_offset.bvh", data[:i] + b"OFFSET 1e308 -1e308 1e308" + data[k:])
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(MappingError, match=r"huge_offset\.bvh: .*height inf"):
        load_clip(p)
