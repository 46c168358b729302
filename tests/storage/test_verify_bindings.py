"""The clips of a signed project are bound to the save, not to the database: attacks that leave
the project and its signed log untouched and edit only the database (or the database and the
source files) must fail verification. Also hostile values a report has to carry."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

import _forensic as F
from sketchanim.cli import main
from sketchanim.storage.audit import save_project_logged
from sketchanim.storage.project import load_project
from sketchanim.storage.verify import IDENTITY_FIELDS, verify_input


@pytest.fixture
def signed(mocap, tmp_path):
    """A signed project over a library imported from copies of its files: ``(project, db, clips, root)``."""
    db, clips, root = F.copied_library(mocap, tmp_path)
    path = F.make_project(tmp_path, db, clips)
    save_project_logged(path, load_project(path))
    assert verify_input(path, db).ok
    return path, db, clips, root


def _sql(db: Path, *statements, params=()):
    con = sqlite3.connect(db)
    for st in statements:
        con.execute(st, params)
    con.commit()
    con.close()


def _forged_copy(bvh: Path, folder: Path) -> Path:
    """The BVH with one motion value changed by 100 (a forged copy in another folder)."""
    lines = bvh.read_text().splitlines(True)
    i = next(k for k, line in enumerate(lines) if line.startswith("Frame Time")) + 60
    v = lines[i].split()
    v[0] = str(float(v[0]) + 100.0)
    lines[i] = " ".join(v) + "\n"
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / bvh.name
    out.write_text("".join(lines))
    return out


def _import_into(db: Path, clip_id: int, file: Path, tmp: Path) -> None:
    """Replace clip ``clip_id``'s arrays, hashes and path in ``db`` with an import of ``file``
    (what an attacker with the database and a copy of this program can do)."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    scratch = tmp / "scratch.sqlite"
    with Database.open(scratch) as s:
        import_paths(s, [file], jobs=1, progress=False)
    con = sqlite3.connect(db)
    con.execute("ATTACH ? AS s", [str(scratch)])
    con.execute("DELETE FROM clip_arrays WHERE clip_id = ?", [clip_id])
    con.execute("INSERT INTO clip_arrays SELECT ?, name, dtype, shape, data FROM s.clip_arrays WHERE clip_id = 1",
                [clip_id])
    con.execute("UPDATE clips SET motion_sha256 = (SELECT motion_sha256 FROM s.clips WHERE id = 1) WHERE id = ?",
                [clip_id])
    src = con.execute("SELECT source_id FROM clips WHERE id = ?", [clip_id]).fetchone()[0]
    con.execute("UPDATE sources SET abs_path = ?, sha256 = (SELECT sha256 FROM s.sources WHERE id = 1) WHERE id = ?",
                [str(file), src])
    con.commit()
    con.close()


def _failed_for(v, clip_id: int, *needles: str) -> None:
    assert not v.ok
    text = " | ".join(v.problems)
    assert f"clip {clip_id}" in text and "is not the clip the project was saved with" in text, text
    for n in needles:
        assert n in text, text


def test_the_save_records_every_block_clip(signed):
    path, db, clips, root = signed
    from sketchanim.storage.audit import audit_path, read_entries

    save = [e for e in read_entries(audit_path(path)) if e["action"] == "project.save"][-1]
    recorded = save["params"]["clips"]
    assert sorted(recorded) == sorted(str(c.id) for c in clips.values())
    for c in clips.values():
        r = recorded[str(c.id)]
        assert set(r) == set(IDENTITY_FIELDS)
        assert (r["source"], r["take"], r["n_frames"], r["fps"]) == (c.source, c.name, c.n_frames, c.fps)


def test_a_database_pointing_a_clip_at_a_forged_copy_fails(signed, tmp_path):
    """The genuine files stay; the database names a forged copy elsewhere, with its sha256,
    arrays and motion hash: every check against the database alone passes."""
    path, db, clips, root = signed
    c = clips["16_15.bvh"]
    forged = _forged_copy(root / "cmu-bvh-variants/imusim/16_15.bvh", tmp_path / "elsewhere")
    _import_into(db, c.id, forged, tmp_path)
    v = verify_input(path, db)
    _failed_for(v, c.id, "sha256 is", "motion_sha256 is")
    key = next(k for k, s in v.sources.items() if s["clip_id"] == c.id)
    s = v.sources[key]
    assert s["file_verified"] and s["motion_verified"] and not s["bound_to_save"] and not s["verified"]
    assert s["abs_path"] == str(forged)  # the report shows the file it hashed
    assert main(["verify", str(path), "--db", str(db)]) == 3


def test_swapped_file_contents_reimported_fail(signed):
    """Two takes' contents swapped in place and the database rebuilt in the same order: the set
    of source hashes (the database's content identity) is unchanged."""
    path, db, clips, root = signed
    a, b = root / "cmu-asfamc/02", root / "cmu-asfamc/07"
    for x, y in (("02_01.amc", "07_05.amc"), ("02.asf", "07.asf")):
        ta, tb = (a / x).read_bytes(), (b / y).read_bytes()
        (a / x).write_bytes(tb)
        (b / y).write_bytes(ta)
    for suffix in ("", "-wal", "-shm"):
        Path(str(db) + suffix).unlink(missing_ok=True)
    db2, clips2 = F.make_library(root, db.parent)
    assert db2 == db and [c.id for c in clips2.values()] == [c.id for c in clips.values()]
    v = verify_input(path, db)
    _failed_for(v, clips["02_01.amc"].id, "n_frames is")
    _failed_for(v, clips["07_05.amc"].id)


def test_a_user_clip_relabelled_as_a_starter_clip_fails(signed, tmp_path):
    from sketchanim.storage.starter import starter_source_sha256

    path, db, clips, root = signed
    c = clips["16_15.bvh"]
    bvh = root / "cmu-bvh-variants/imusim/16_15.bvh"
    forged = _forged_copy(bvh, tmp_path / "forged")
    bvh.write_bytes(forged.read_bytes())
    _import_into(db, c.id, bvh, tmp_path)
    _sql(db, "UPDATE clips SET library = 'starter' WHERE id = ?", params=[c.id])
    _sql(db, "UPDATE sources SET sha256 = ? WHERE id = (SELECT source_id FROM clips WHERE id = ?)",
         params=[starter_source_sha256(c.source), c.id])
    v = verify_input(path, db)
    assert not v.ok
    text = " | ".join(v.problems)
    assert "changed since import" in text and "is not the clip the project was saved with" in text


@pytest.mark.parametrize("sql, field", [
    ("UPDATE clips SET fps = 121 WHERE id = {id}", "fps is 121.0"),
    ("UPDATE clips SET name = '02_99' WHERE id = {id}", "take is '02_99'"),
])
def test_a_clips_row_edited_fails(signed, sql, field):
    """Values outside the arrays' hash: the frame rate times every exported frame, the take is
    printed as fact."""
    path, db, clips, root = signed
    c = clips["02_01.amc"]
    _sql(db, sql.format(id=c.id))
    _failed_for(verify_input(path, db), c.id, field)


def test_a_sequence_file_catches_a_changed_frame_rate_by_reading_the_source(signed, tmp_path):
    path, db, clips, root = signed
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(F.sequence_doc(clips)))
    v = verify_input(seq, db)
    assert v.ok and any("a sequence file is not signed" in w for w in v.warnings)
    _sql(db, "UPDATE clips SET fps = 100 WHERE id = ?", params=[clips["16_15.bvh"].id])
    v = verify_input(seq, db)
    assert not v.ok and any("is recorded at 100.0 fps" in p and "its source file gives" in p for p in v.problems)


def test_a_renamed_project_verifies_with_a_warning(signed, tmp_path):
    path, db, clips, root = signed
    from sketchanim.storage.audit import audit_path

    other = path.with_name("other.sketchanim")
    other.write_bytes(path.read_bytes())
    audit_path(other).write_bytes(audit_path(path).read_bytes())
    v = verify_input(other, db)
    assert v.ok and any("saved as 'case.sketchanim' and is now named 'other.sketchanim'" in w for w in v.warnings)


def test_hostile_values_in_a_failed_log_reach_the_report_as_text(signed, tmp_path, capsys):
    """An appended entry with a lone surrogate, another with a non-finite number, one claiming
    the user's key with a bad signature: the log fails, and the report (JSON and HTML) is still
    written, with the forged entry's signer shown as an invalid signature."""
    from sketchanim.storage.audit import audit_path

    path, db, clips, root = signed
    log = audit_path(path)
    last = json.loads(log.read_text().splitlines()[-1])
    forged = dict(last, n=last["n"] + 1, prev=last["hash"], action="\ud800", params={"x": 1e400})
    forged["sig"] = last["sig"]  # the user's key, a signature of another entry
    log.write_text(log.read_text() + json.dumps(forged) + "\n")
    for out in ("r.json", "r.html"):
        rc = main(["report", str(path), "--db", str(db), "--out", str(tmp_path / out), "--no-render"])
        err = capsys.readouterr().err
        assert rc == 3 and "Traceback" not in err
    doc = json.loads((tmp_path / "r.json").read_text())
    entry = doc["audit"]["entries"][-1]
    assert set(entry["action"]) == {"\ufffd"} and entry["params"] == {"x": "inf"}
    assert entry["signer"].startswith("invalid signature (claims ed25519:")
    assert "invalid signature (claims ed25519:" in (tmp_path / "r.html").read_text()


def test_an_oversized_log_is_refused_without_being_read(signed, monkeypatch):
    from sketchanim.storage import audit

    path, db, clips, root = signed
    monkeypatch.setattr(audit, "MAX_LOG_BYTES", 100)
    v = audit.verify(audit.audit_path(path), project_path=path)
    assert v.status == "failed" and "more than the 100 a log may hold" in v.reason


def test_a_text_column_that_is_not_utf8_is_one_line(signed, capsys):
    path, db, clips, root = signed
    _sql(db, "UPDATE sources SET licence = CAST(X'c328' AS TEXT)")
    for args in (["info", "--db", str(db)], ["verify", str(path), "--db", str(db)]):
        rc = main(args)
        err = capsys.readouterr().err
        assert rc in (1, 3) and "Traceback" not in err
    assert main(["info", "--db", str(db)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(db) in err and "is not UTF-8" in err
