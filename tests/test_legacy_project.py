"""A single-character project saved by a sketchanim without characters still opens, saves and
exports byte for byte as that version did.

``tests/data/legacy/`` was written by ``tests/make_legacy_project.py`` run with the version
before several characters (commit a254954): the project file it saved and the sha256 of the
files its ``sketchanim export`` wrote from it (BVH in both bone-length modes and another unit /
rotation order, and glTF binary). The database is rebuilt here from the same shared files in the
same order, so the project's clip ids name the same clips.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from make_legacy_project import EXPORTS, build_database

from sketchanim.cli import main

LEGACY = Path(__file__).parent / "data" / "legacy"


@pytest.fixture(scope="module")
def legacy_db(mocap, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("legacydb") / "lib.sqlite"
    build_database(mocap, path)
    return path


def test_the_old_project_opens_as_one_character_and_saves_unchanged(tmp_path):
    from sketchanim.storage.cast import characters_of, with_characters
    from sketchanim.storage.project import load_project, save_project

    src = LEGACY / "one_character.sketchanim"
    project = load_project(src)
    chars = characters_of(project)
    assert [c.name for c in chars] == ["A"]
    assert len(chars[0].project.blocks) == 3
    again = save_project(tmp_path / "again.sketchanim", with_characters(project, chars))
    assert again.read_bytes() == src.read_bytes()


@pytest.mark.parametrize("name", [n for n, _ in EXPORTS])
def test_the_old_project_exports_byte_identical(legacy_db, tmp_path, capsys, name):
    expected = json.loads((LEGACY / "expected.json").read_text())[name]
    out = tmp_path / name
    assert main(["export", str(LEGACY / "one_character.sketchanim"), "--db", str(legacy_db), "--out", str(out),
                 *expected["args"]]) == 0
    capsys.readouterr()
    assert hashlib.sha256(out.read_bytes()).hexdigest() == expected["sha256"]
