"""The bone-lengths mode a file states: a project's ``settings.bone_lengths`` and a sequence
file's ``bone_lengths`` are checked on reading (one line naming the file and the JSON path),
and :func:`bone_lengths_of` resolves the mode: the flag, else the file's, else the default."""

from __future__ import annotations

import json

import pytest

from sketchanim.storage.project import Project, ProjectError, load_project, save_project, validate_settings
from sketchanim.storage.projectsettings import (BONE_LENGTHS, EXPORT_BONE_LENGTHS, FORENSIC_BONE_LENGTHS,
                                                resolve_bone_lengths)
from sketchanim.storage.sequence import SequenceError, bone_lengths_of, read_sequence, timeline_from_document

BLOCK = {"clip_id": 1, "from_frame": 0, "to_frame": 9, "start": 0.0}
BAD = [("mine", "'mine'"), ("", "''"), ("Own", "'Own'"), (0, "0"), (False, "False"), ({"own": 1}, "{'own': 1}"),
       (["common"], "['common']"), ("own" * 100, "'" + "own" * 13 + "...wnownownown' (a string of 302 characters)")]


def _seq(tmp_path, **extra):
    p = tmp_path / "seq.json"
    p.write_text(json.dumps({"format": "sketchanim.sequence/1", "blocks": [BLOCK], **extra}))
    return p


def test_defaults():
    assert BONE_LENGTHS == ("own", "common")
    assert EXPORT_BONE_LENGTHS == "common" and FORENSIC_BONE_LENGTHS == "own"


@pytest.mark.parametrize("mode", ["own", "common", None])
def test_a_good_mode_is_kept(tmp_path, mode):
    assert validate_settings({"bone_lengths": mode})["bone_lengths"] == mode
    assert read_sequence(_seq(tmp_path, bone_lengths=mode))["bone_lengths"] == mode
    path = save_project(tmp_path / "p.sketchanim", Project(blocks=(BLOCK,), settings={"bone_lengths": mode}))
    assert load_project(path).settings["bone_lengths"] == mode
    default = "own" if mode is None else mode
    assert bone_lengths_of(path, default="own") == bone_lengths_of(_seq(tmp_path, bone_lengths=mode),
                                                                   default="own") == default


@pytest.mark.parametrize("value, shown", BAD)
def test_a_bad_mode_names_the_file_and_the_json_path(tmp_path, value, shown):
    want = f"must be one of 'own', 'common', got {shown}"
    seq = _seq(tmp_path, bone_lengths=value)
    with pytest.raises(SequenceError) as e:
        read_sequence(seq)
    assert (e.value.file, e.value.pointer, e.value.reason) == (str(seq), "$.bone_lengths", want)
    assert str(e.value) == f"{seq}: $.bone_lengths: {want}" and "\n" not in str(e.value)
    with pytest.raises(SequenceError, match=r"^doc\.json: \$\.bone_lengths: must be one of"):
        timeline_from_document({"format": "sketchanim.sequence/1", "blocks": [BLOCK], "bone_lengths": value},
                               db=None, file="doc.json")
    with pytest.raises(SequenceError):
        bone_lengths_of(seq, default="own")
    # a project file edited by hand: refused on reading, nothing of it used
    path = save_project(tmp_path / "p.sketchanim", Project(blocks=(BLOCK,)))
    doc = json.loads(path.read_text())
    doc["settings"]["bone_lengths"] = value
    path.write_text(json.dumps(doc))
    with pytest.raises(ProjectError) as e:
        load_project(path)
    assert str(e.value) == f"{path}: $.settings.bone_lengths: {want}"
    with pytest.raises(SequenceError) as e:
        bone_lengths_of(path, default="common")
    assert e.value.pointer == "$.settings.bone_lengths"


@pytest.mark.parametrize("flag, stated, default, want", [
    ("own", "common", "common", "own"), ("common", "own", "own", "common"),
    (None, "own", "common", "own"), (None, "common", "own", "common"),
    (None, None, "common", "common"), (None, None, "own", "own"),
])
def test_the_flag_else_the_file_else_the_default(tmp_path, flag, stated, default, want):
    assert resolve_bone_lengths(flag, stated, default) == want
    assert bone_lengths_of({} if stated is None else {"bone_lengths": stated}, flag, default=default) == want
    extra = {} if stated is None else {"bone_lengths": stated}
    assert bone_lengths_of(_seq(tmp_path, **extra), flag, default=default) == want
    path = save_project(tmp_path / "p.sketchanim", Project(blocks=(BLOCK,), settings=extra))
    assert bone_lengths_of(path, flag, default=default) == want


def test_a_flag_does_not_read_the_file(tmp_path):
    assert bone_lengths_of(tmp_path / "missing.json", "common", default="own") == "common"
    with pytest.raises(OSError):
        bone_lengths_of(tmp_path / "missing.json", default="own")


@pytest.mark.parametrize("flag, default", [("mine", "own"), (None, "mine"), (None, None)])
def test_a_mode_that_is_none_of_them_is_a_value_error(flag, default):
    with pytest.raises(ValueError):
        bone_lengths_of({}, flag, default=default)
