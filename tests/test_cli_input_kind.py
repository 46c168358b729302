"""``export``, ``report`` and ``verify`` given a motion file, an image, a database or an empty
file say what they expected and what the file looks like (exit 1, one line, no traceback),
before any database is opened; a JSON file still goes to the JSON reader."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys

import pytest
from sketchanim.storage.inputkind import EXPECTED, check_project_or_sequence, sniff_kind
from sketchanim.storage.sequence import SequenceError, load_timeline, read_sequence

from sketchanim.cli import main

BVH = "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0 0 0 0\n"
ASF = "# AST/ASF file generated\n:version 1.10\n:name VICON\n:units\n  mass 1.0\n:root\n  order TX TY TZ RX RY RZ\n:bonedata\n"
AMC = "#!OML:ASF 02.asf\n:FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\n"


def _sqlite(path):
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()


HOSTILE = {
    "walk.bvh": (lambda p: p.write_text(BVH), "a BVH motion file"),
    "walk.txt": (lambda p: p.write_text("\ufeff\n\n  " + BVH), "a BVH motion file"),  # BOM, blank lines, no suffix hint
    "02.asf": (lambda p: p.write_text(ASF), "an ASF skeleton file"),
    "02_01.amc": (lambda p: p.write_text(AMC), "an AMC motion file"),
    "library.sqlite": (_sqlite, "an SQLite database"),
    "shot.png": (lambda p: p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64)), "a PNG image"),
    "shot.jpg": (lambda p: p.write_bytes(b"\xff\xd8\xff\xe0" + bytes(64)), "a JPEG image"),
    "empty.json": (lambda p: p.write_bytes(b""), "an empty file"),
    "blank.json": (lambda p: p.write_text(" \n\t\r\n"), "an empty file"),
    "notes.json": (lambda p: p.write_text("hello, this is not json\n"), "text that is not JSON"),
    "page.json": (lambda p: p.write_text("<html><body>hi</body></html>"), "an HTML or XML file"),
    "blob.json": (lambda p: p.write_bytes(b"abc\x00\x01\x02" * 10), "a binary file"),
    "walk.sketchanim": (lambda p: p.write_text(BVH), "a BVH motion file"),  # a project by name only
    "scene.glb": (lambda p: p.write_bytes(b"glTF\x02\x00\x00\x00" + bytes(16)), "a glTF binary (.glb) file"),
}


@pytest.fixture
def env(tmp_path, monkeypatch):
    """No user database anywhere: a check that came after opening the database would report a
    missing database instead."""
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("SKETCHANIM_DB", str(tmp_path / "data" / "library.sqlite"))
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _make(tmp_path, name):
    write, kind = HOSTILE[name]
    p = tmp_path / name
    write(p)
    return p, kind


def _argv(cmd, path, tmp_path):
    return {"export": ["export", str(path), "--out", str(tmp_path / "o.bvh")],
            "report": ["report", str(path), "--out", str(tmp_path / "o.html"), "--no-render"],
            "verify": ["verify", str(path)]}[cmd]


@pytest.mark.parametrize("name", sorted(HOSTILE))
@pytest.mark.parametrize("cmd", ["export", "report", "verify"])
def test_a_file_of_another_kind_says_what_was_expected(cmd, name, env, capsys):
    path, kind = _make(env, name)
    before = path.read_bytes()
    assert main(_argv(cmd, path, env)) == 1
    out, err = capsys.readouterr()
    assert out == ""
    assert err == f"sketchanim {cmd}: {path}: {EXPECTED}, not {kind}\n"
    assert "not valid JSON" not in err
    assert path.read_bytes() == before  # nothing stored is lost
    assert not (env / "o.bvh").exists() and not (env / "o.html").exists()
    assert not (env / "data").exists()  # no database was opened or made


def test_the_exact_message_for_a_bvh(env, capsys):
    path, _ = _make(env, "walk.bvh")
    assert main(["export", str(path), "--out", "x.bvh"]) == 1
    assert capsys.readouterr().err == (
        f"sketchanim export: {path}: expected a project (.sketchanim) or a sequence file "
        "(sketchanim.sequence/1 JSON), not a BVH motion file\n")


def test_subprocess_exit_1_one_line_no_traceback(tmp_path):
    path, _ = _make(tmp_path, "walk.bvh")
    env = {**os.environ, "SKETCHANIM_DATA_DIR": str(tmp_path / "data"),
           "SKETCHANIM_DB": str(tmp_path / "data" / "library.sqlite")}
    r = subprocess.run([sys.executable, "-m", "sketchanim", "export", "walk.bvh", "--out", "x.bvh"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120, env=env)
    assert r.returncode == 1
    assert r.stderr == f"sketchanim export: walk.bvh: {EXPECTED}, not a BVH motion file\n"
    assert "Traceback" not in r.stderr and r.stdout == ""


@pytest.mark.parametrize("text", ['{"format": "sketchanim.sequence/1", "blocks": []}', "[1, 2]", '  {"broken": ',
                                  "\ufeff{}"])
def test_json_is_not_judged_here(text, tmp_path):
    p = tmp_path / "s.json"
    p.write_text(text, encoding="utf-8")
    assert sniff_kind(p) is None
    check_project_or_sequence(p)  # no error: the JSON reader and the validator judge it


def test_a_missing_file_or_a_folder_is_left_to_the_caller(tmp_path):
    assert sniff_kind(tmp_path / "nope.json") is None
    assert sniff_kind(tmp_path) is None


def test_a_broken_json_still_names_its_line(env, capsys):
    p = env / "s.json"
    p.write_text('{"format": "sketchanim.sequence/1",\n "blocks": [}\n')
    assert main(["export", str(p), "--out", "o.bvh"]) == 1
    err = capsys.readouterr().err
    assert "expected a project" not in err
    assert err.startswith("sketchanim export: ") and err.count("\n") == 1


@pytest.mark.parametrize("name", ["walk.bvh", "library.sqlite", "walk.sketchanim", "empty.json"])
def test_the_storage_readers_say_the_same(name, tmp_path):
    path, kind = _make(tmp_path, name)
    for read in (read_sequence, lambda p: load_timeline(p, None)):
        with pytest.raises(SequenceError) as exc:
            read(path)
        assert str(exc.value) == f"{path}: {EXPECTED}, not {kind}"
        assert exc.value.pointer is None


def test_a_real_motion_file(mocap, env, capsys):
    bvh = next(iter(sorted(mocap.rglob("*.bvh"))))
    amc = next(iter(sorted(mocap.rglob("*.amc"))))
    for f, kind in ((bvh, "a BVH motion file"), (amc, "an AMC motion file")):
        assert main(["report", str(f), "--out", "r.json"]) == 1
        assert capsys.readouterr().err == f"sketchanim report: {f}: {EXPECTED}, not {kind}\n"
    asf = next(iter(sorted(mocap.rglob("*.asf"))))
    assert sniff_kind(asf) == "an ASF skeleton file"


def test_files_past_the_readers_limits_get_the_readers_size_message():
    # sniffing stays out of the readers' way where their own limit message is more telling
    from sketchanim.storage.inputkind import GENERIC_LIMIT_BYTES
    from sketchanim.storage.projectfiles import MAX_PROJECT_BYTES
    from sketchanim.storage.sequence import MAX_SEQUENCE_BYTES

    assert GENERIC_LIMIT_BYTES == min(MAX_SEQUENCE_BYTES, MAX_PROJECT_BYTES)
