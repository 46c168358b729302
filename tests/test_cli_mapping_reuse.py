"""``sketchanim import`` reuses the joint mapping saved for a skeleton (storage.mappings_store):
a file the heuristics cannot map fails until its skeleton's mapping is saved, then imports with
it and says so; a damaged store is one note and nothing in it is lost; ``--mapping`` given and
applying wins; ``sketchanim verify`` of a sequence using such a clip holds."""

from __future__ import annotations

import importlib.util
import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from sketchanim.cli import main
from sketchanim.storage.loader import read_source
from sketchanim.storage.mappings_store import find_mapping, save_mapping, store_path


def _store_tests():
    """tests/storage/test_mappings_store.py, whose synthetic unmappable skeleton these use."""
    spec = importlib.util.spec_from_file_location("_mappings_store_tests",
                                                  Path(__file__).resolve().parent / "storage" / "test_mappings_store.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_S = _store_tests()
HANDS, mitt_bvh = _S.HANDS, _S.mitt_bvh

SAVED_LINE = "mapped with the mapping saved for this skeleton ({store})"


@pytest.fixture
def data(tmp_path, monkeypatch) -> Path:
    """A data folder of this test's own: a saved mapping must not reach other tests."""
    folder = tmp_path / "data"
    folder.mkdir()
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(folder))
    return folder


@pytest.fixture
def mitt(tmp_path) -> Path:
    p = tmp_path / "mitt.bvh"
    p.write_text(mitt_bvh(frames=30))
    return p


def _import(capsys, *args) -> tuple[int, str, str]:
    rc = main(["import", *map(str, args), "--jobs", "1", "--no-progress"])
    out, err = capsys.readouterr()
    return rc, out, err


def _mapping_of(db: Path) -> dict:
    with sqlite3.connect(db) as con:
        (raw,) = con.execute("SELECT mapping FROM sources").fetchone()
    return json.loads(raw)


def test_unmappable_fails_until_its_mapping_is_saved_then_imports_with_it(data, mitt, tmp_path, capsys):
    db = tmp_path / "lib.sqlite"
    rc, out, err = _import(capsys, mitt, "--db", db)
    assert rc == 1 and "0 imported" in out and "1 failed" in out and "cannot map" in out
    store = save_mapping(read_source(mitt).skeleton.names, HANDS, source=str(mitt))
    assert store == data / "mappings.json" == store_path()
    rc, out, err = _import(capsys, mitt, "--db", db)
    assert rc == 0, out + err
    line = next(ln for ln in out.splitlines() if str(mitt) in ln)
    assert line.endswith(f"{mitt}: " + SAVED_LINE.format(store=store))
    assert line.split()[0] == "30" and "1 imported" in out and "0 failed" in out
    assert "Traceback" not in out + err
    mapping = _mapping_of(db)
    assert mapping["l_hand"] == "LeftMitt" and mapping["r_hand"] == "RightMitt" and mapping["head"] == "Head"
    # A second file of the same skeleton (other content) maps with it too, in a worker process.
    other = tmp_path / "other.bvh"
    other.write_text(mitt_bvh(frames=12, shift=40.0))
    rc = main(["import", str(other), "--db", str(db), "--jobs", "2", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0 and f"{other}: " + SAVED_LINE.format(store=store) in out


def test_a_file_of_another_skeleton_is_not_touched_by_the_store(data, tmp_path, capsys):
    mitt_neck = tmp_path / "mitt.bvh"
    mitt_neck.write_text(mitt_bvh(frames=10))
    save_mapping(read_source(mitt_neck).skeleton.names, HANDS)
    no_neck = tmp_path / "no_neck.bvh"
    no_neck.write_text(mitt_bvh(frames=10, neck=False))  # one joint fewer: another skeleton
    rc, out, _ = _import(capsys, no_neck, "--db", tmp_path / "lib.sqlite")
    assert rc == 1 and "cannot map" in out and "mapped with the mapping saved" not in out


@pytest.mark.parametrize("damage", ["not json {", '{"format": "sketchanim.mappings/1", "mappings": []}'])
def test_a_damaged_store_is_one_note_and_is_left_as_it_is(data, mitt, tmp_path, capsys, damage):
    store = data / "mappings.json"
    store.write_text(damage)
    rc, out, err = _import(capsys, mitt, "--db", tmp_path / "lib.sqlite")
    assert rc == 1 and "cannot map" in out and "Traceback" not in out + err
    notes = [ln for ln in out.splitlines() if ln.startswith("note: ")]
    assert len(notes) == 1 and str(store) in notes[0] and "(the saved mappings are not used)" in notes[0]
    if damage.startswith("{"):
        assert "$.mappings" in notes[0]
    assert store.read_text() == damage  # nothing stored is lost
    # --mapping still imports through it.
    m = tmp_path / "M.json"
    m.write_text(json.dumps(HANDS))
    rc, out, _ = _import(capsys, mitt, "--db", tmp_path / "lib.sqlite", "--mapping", m)
    assert rc == 0 and "mapped with the mapping saved" not in out and store.read_text() == damage


def test_explicit_mapping_wins_over_the_saved_one(data, mitt, tmp_path, capsys):
    names = read_source(mitt).skeleton.names
    save_mapping(names, {**HANDS, "head": "Neck"})  # a saved mapping that differs: head on the neck
    m = tmp_path / "M.json"
    m.write_text(json.dumps(HANDS))
    db = tmp_path / "lib.sqlite"
    rc, out, err = _import(capsys, mitt, "--db", db, "--mapping", m)
    assert rc == 0, out + err
    assert "mapped with the mapping saved" not in out
    assert _mapping_of(db)["head"] == "Head" and find_mapping(names)["head"] == "Neck"


def test_a_mapping_given_that_does_not_apply_leaves_the_saved_one(data, mitt, tmp_path, capsys):
    save_mapping(read_source(mitt).skeleton.names, HANDS)
    m = tmp_path / "M.json"
    m.write_text(json.dumps({"l_hand": "NoSuchJoint"}))
    db = tmp_path / "lib.sqlite"
    rc, out, _ = _import(capsys, mitt, "--db", db, "--mapping", m)
    assert rc == 0 and SAVED_LINE.format(store=store_path()) in out


def test_verify_of_a_sequence_with_such_a_clip_exits_0(data, mitt, tmp_path, capsys):
    save_mapping(read_source(mitt).skeleton.names, HANDS)
    db = tmp_path / "lib.sqlite"
    assert _import(capsys, mitt, "--db", db)[0] == 0
    with sqlite3.connect(db) as con:
        (clip_id,) = con.execute("SELECT id FROM clips").fetchone()
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps({"format": "sketchanim.sequence/1", "blocks": [
        {"clip_id": clip_id, "from_frame": 2, "to_frame": 25, "start": 0.0}]}))
    # A subprocess, as the user runs it, with the same data folder.
    env = {**os.environ, "SKETCHANIM_DATA_DIR": str(data)}
    r = subprocess.run([sys.executable, "-m", "sketchanim", "verify", str(seq), "--db", str(db)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "verified" in r.stdout and "1 verified" in r.stdout and "Traceback" not in r.stdout + r.stderr
    # It holds without the store too: verify re-reads with the import's recorded mapping.
    (data / "mappings.json").unlink()
    r = subprocess.run([sys.executable, "-m", "sketchanim", "verify", str(seq), "--db", str(db)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
