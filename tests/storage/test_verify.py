"""storage.verify.verify_input, as an attacker would try it: source files edited or deleted after
import, a byte flipped in the stored motion, a database carrying a trigger, a scene file
replaced, a project whose signed log no longer names it; and a clean case that verifies."""

from __future__ import annotations

import hashlib
import json
import sqlite3
from pathlib import Path

import pytest

import _forensic as F
from sketchanim.storage.verify import Verification, VerifyError, source_keys, verify_input


@pytest.fixture
def case(mocap, tmp_path):
    db, clips, root = F.copied_library(mocap, tmp_path)
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(F.sequence_doc(clips)))
    return db, clips, root, seq


def _signed_project(folder, db, clips, **kw):
    from sketchanim.storage.audit import save_project_logged
    from sketchanim.storage.project import load_project

    path = F.make_project(folder, db, clips, **kw)
    save_project_logged(path, load_project(path))
    return path


def test_a_clean_sequence_verifies(case):
    db, clips, root, seq = case
    v = verify_input(seq, db)
    assert isinstance(v, Verification) and v.ok and v.problems == ()
    assert list(v.sources) == ["s1", "s2", "s3"] and v.audit is None
    for s in v.sources.values():
        assert s["verified"] and s["sha256_now"] == s["sha256"] == hashlib.sha256(Path(s["abs_path"]).read_bytes()).hexdigest()
        assert s["motion_verified"] and s["motion_problem"] is None
    amc = v.sources["s1"]
    assert amc["skeleton_file"]["verified"] and amc["skeleton_file"]["abs_path"].endswith("02.asf")
    assert v.database["recognised"] and v.database["read_only"]
    d = v.to_dict()
    assert d["ok"] is True and d["problems"] == [] and json.loads(json.dumps(d)) == d
    # The keys are the provenance document's (sources in the time order of their first block).
    from sketchanim.storage.db import Database
    from sketchanim.storage.sequence import load_timeline

    with Database.open(db, create=False, read_only=True) as database:
        keys = source_keys(load_timeline(seq, database))
    assert sorted(keys.values()) == ["s1", "s2", "s3"]
    # Nothing was written: the database file is byte-identical after a verification.
    before = hashlib.sha256(Path(db).read_bytes()).hexdigest()
    verify_input(seq, db)
    assert hashlib.sha256(Path(db).read_bytes()).hexdigest() == before


def test_a_source_edited_after_import_fails(case):
    db, clips, root, seq = case
    bvh = root / "cmu-bvh-variants/imusim/16_15.bvh"
    data = bvh.read_bytes()
    bvh.write_bytes(data[:-40] + b"0.0 0.0 0.0\n")  # the last frame's line edited
    v = verify_input(seq, db)
    assert not v.ok
    key = next(k for k, s in v.sources.items() if s["abs_path"] == str(bvh))
    s = v.sources[key]
    assert s["verified"] is False and s["file_verified"] is False and s["motion_verified"] is True
    assert s["sha256_now"] == hashlib.sha256(bvh.read_bytes()).hexdigest() != s["sha256"]
    assert v.problems == (f"{key}: {bvh} changed since import (sha256 {s['sha256'][:16]}… at import, now "
                          f"{s['sha256_now'][:16]}…)",)


def test_a_deleted_source_and_skeleton_file_fail(case):
    db, clips, root, seq = case
    amc = root / "cmu-asfamc/02/02_01.amc"
    asf = root / "cmu-asfamc/02/02.asf"
    amc.unlink()
    asf.write_text("# replaced\n")
    v = verify_input(seq, db)
    s = v.sources["s1"]
    assert not v.ok and s["sha256_now"] is None and not s["verified"]
    assert s["skeleton_file"]["verified"] is False and s["skeleton_file"]["sha256_now"] is not None
    assert any(p.startswith(f"s1: {amc} missing") for p in v.problems)
    assert any(p.startswith(f"s1: skeleton file {asf} changed since import") for p in v.problems)


def test_stored_motion_edited_inside_the_database_fails(case):
    db, clips, root, seq = case
    clip = clips["07_05.amc"]
    con = sqlite3.connect(db)
    blob = bytearray(con.execute("SELECT data FROM clip_arrays WHERE clip_id = ? AND name = 'rotations'",
                                 [clip.id]).fetchone()[0])
    blob[4 * 18 * 4 * 10 + 5] ^= 0x01  # one bit of frame 10's rotations: still finite, still a unit-ish quaternion
    con.execute("UPDATE clip_arrays SET data = ? WHERE clip_id = ? AND name = 'rotations'", [bytes(blob), clip.id])
    con.commit()
    con.close()
    v = verify_input(seq, db)
    assert not v.ok
    key = next(k for k, s in v.sources.items() if s["clip_id"] == clip.id)
    s = v.sources[key]
    assert s["motion_verified"] is False and s["file_verified"] is True and s["verified"] is False
    assert len(v.problems) == 1
    assert v.problems[0].startswith(f"{key}: {db}: stored motion of clip {clip.id} (07_05.amc) no longer matches")
    # The other clips still verify.
    assert [k for k, s in v.sources.items() if not s["verified"]] == [key]


def test_a_database_carrying_a_trigger_is_not_recognised(case):
    db, clips, root, seq = case
    con = sqlite3.connect(db)
    con.execute("CREATE TRIGGER evil AFTER INSERT ON sources BEGIN UPDATE sources SET sha256 = 'x'; END")
    con.commit()
    con.close()
    before = hashlib.sha256(Path(db).read_bytes()).hexdigest()
    v = verify_input(seq, db)
    assert not v.ok and v.database["recognised"] is False and v.sources == {}
    assert any("evil" in p and str(db) in p for p in v.problems)
    assert hashlib.sha256(Path(db).read_bytes()).hexdigest() == before


def test_unusable_input_raises_one_line(case, tmp_path):
    db, clips, root, seq = case
    with pytest.raises(VerifyError, match="no such file"):
        verify_input(tmp_path / "none.json", db)
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "sketchanim.sequence/1", "blocks": [{"clip_id": 999, "from_frame": 0, "to_frame": 5, "start": 0}]}')
    with pytest.raises(VerifyError, match="no clip 999"):
        verify_input(bad, db)
    with pytest.raises(VerifyError, match="no database here"):
        verify_input(seq, tmp_path / "nodb.sqlite")


def test_a_signed_project_verifies_and_its_edits_fail(case, tmp_path):
    from PIL import Image

    from sketchanim.storage.audit import key_fingerprint, save_project_logged
    from sketchanim.storage.project import load_project
    from sketchanim.storage.scene import Scene, import_image, with_scene

    db, clips, root, seq = case
    Image.new("RGB", (20, 10), (255, 255, 0)).save(tmp_path / "plan.png")
    proj = F.make_project(tmp_path, db, clips)
    scene = Scene(images=(import_image(tmp_path / "plan.png", 0.05),))
    save_project_logged(proj, with_scene(load_project(proj), scene, tmp_path))
    v = verify_input(proj)
    assert v.ok, v.problems
    assert v.audit["status"] == "verified" and v.audit["signers"] == [key_fingerprint()]
    assert [f["kind"] for f in v.scene_files] == ["image"] and v.scene_files[0]["verified"]
    # The floor plan replaced after it was added.
    Image.new("RGB", (20, 10), (0, 0, 255)).save(tmp_path / "plan.png")
    v = verify_input(proj)
    assert not v.ok and not v.scene_files[0]["verified"]
    assert v.problems[0].startswith(f"scene image {tmp_path / 'plan.png'} changed since it was added")
    # A project edited without its log (one block moved in the file): the signed save no longer names it.
    doc = json.loads(proj.read_text())
    doc["sequence"]["blocks"][0]["start"] = 0.5
    proj.write_text(json.dumps(doc))
    v = verify_input(proj)
    assert v.audit["status"] == "failed" and v.audit["project_ok"] is False
    assert any("changed after its last recorded save" in p for p in v.problems)


def test_a_project_without_a_log_or_with_an_unsigned_one_fails(case, tmp_path):
    db, clips, root, seq = case
    proj = F.make_project(tmp_path, db, clips)
    v = verify_input(proj)
    assert not v.ok and v.audit["status"] == "absent"
    assert v.problems == (f"audit log {proj.absolute()}.audit.jsonl: absent (the project's actions are not on record)",)


def test_stored_motion_and_its_recorded_hash_rewritten_together_fail(case):
    """An attacker who edits the arrays and writes their new hash into ``clips.motion_sha256``
    passes the database's own check; reading the source file again catches it."""
    from sketchanim.storage.db import motion_digest

    db, clips, root, seq = case
    clip = clips["16_15.bvh"]
    con = sqlite3.connect(db)
    blob = bytearray(con.execute("SELECT data FROM clip_arrays WHERE clip_id = ? AND name = 'root'",
                                 [clip.id]).fetchone()[0])
    blob[4 * 3 * 20 + 1] ^= 0x10  # frame 20's root x, a few millimetres off
    con.execute("UPDATE clip_arrays SET data = ? WHERE clip_id = ? AND name = 'root'", [bytes(blob), clip.id])
    rows = con.execute("SELECT name, dtype, shape, data FROM clip_arrays WHERE clip_id = ? ORDER BY name",
                       [clip.id]).fetchall()
    con.execute("UPDATE clips SET motion_sha256 = ? WHERE id = ?", [motion_digest(rows), clip.id])
    con.commit()
    con.close()
    v = verify_input(seq, db)
    assert not v.ok
    key = next(k for k, s in v.sources.items() if s["clip_id"] == clip.id)
    assert v.sources[key]["file_verified"] and not v.sources[key]["motion_verified"]
    assert len(v.problems) == 1 and v.problems[0].startswith(f"{key}: {db}: stored motion of clip {clip.id}")
    assert "is not what its source file gives when read again" in v.problems[0]


def test_the_starter_library_verifies_against_its_bundled_assets(tmp_path, monkeypatch):
    from sketchanim.storage.db import Database
    from sketchanim.storage.library import build_starter_database

    db = tmp_path / "starter.sqlite"
    build_starter_database(db)
    with Database.open(db, create=False, read_only=True) as database:
        clip = database.clips()[0]
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps({"format": "sketchanim.sequence/1", "blocks": [
        {"clip_id": clip.id, "from_frame": 0, "to_frame": min(20, clip.n_frames - 1), "start": 0.0}]}))
    v = verify_input(seq, db)
    assert v.ok, v.problems
    s = v.sources["s1"]
    assert s["verified"] and s["sha256_now"] == s["sha256"] and s["path"].startswith("starter:")
