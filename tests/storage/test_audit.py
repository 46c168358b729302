"""The audit log: hash chain, tamper detection (edit, delete, reorder, truncate), fsync'd appends,
the timeline history that logs every edit, and the database identity a signed save records."""

from __future__ import annotations

import hashlib
import json
import os

import pytest

from sketchanim.core.timeline import Block
from sketchanim.storage import audit
from sketchanim.storage.audit import (GENESIS, AuditedHistory, AuditLog, AuditTamperedError, anchor, audit_path,
                                      canonical_json, entry_hash, save_project_logged, verify)
from sketchanim.storage.db import Database
from sketchanim.storage.project import DatabaseRef, Project, database_sha256, load_project, save_project
from sketchanim.storage.starter import starter_clip


def _log(tmp_path, n=5):
    p = audit_path(tmp_path / "case.sketchanim")
    log = AuditLog.open(p)
    for k in range(n):
        log.append("timeline.move", {"args": [k, 1.5 * k], "kwargs": {}, "note": "ü"})
    return p, log


def _lines(p):
    return p.read_text(encoding="utf-8").splitlines()


def _write(p, lines):
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")


def test_path_and_chain(tmp_path):
    p, log = _log(tmp_path)
    assert p.name == "case.sketchanim.audit.jsonl"
    entries = [json.loads(x) for x in _lines(p)]
    assert [e["n"] for e in entries] == list(range(5))
    assert entries[0]["prev"] == GENESIS
    for a, b in zip(entries, entries[1:]):
        assert b["prev"] == a["hash"]
    for e in entries:
        # The hash is sha256 over the canonical JSON of the entry (with prev and key, without
        # hash and sig); sig is the Ed25519 signature of those same bytes by the key named.
        import base64
        import hashlib

        from sketchanim.storage import signing

        body = {k: v for k, v in e.items() if k not in ("hash", "sig")}
        data = canonical_json(body).encode()
        assert e["hash"] == hashlib.sha256(data).hexdigest() == entry_hash(e)
        assert signing.verify_signature(base64.b64decode(e["key"]), data, e["sig"])
        assert e["time"].endswith("Z") and e["action"] == "timeline.move"
    v = verify(p)
    assert v.ok and v.status == "verified" and v.n_entries == 5 and v.first_bad_index is None
    assert v.head == entries[-1]["hash"] and v.signers == (audit.key_fingerprint(),) and v.problems == ()
    assert v.describe().startswith("verified: 5 entries") and audit.key_fingerprint() in v.describe()
    assert anchor(p) == {"entries": 5, "head": entries[-1]["hash"], "key": audit.key_fingerprint()} == anchor(log)
    # Reopening continues the chain.
    again = AuditLog.open(p)
    e = again.append("report", {"out": "r.html"})
    assert e["n"] == 5 and e["prev"] == entries[-1]["hash"] and verify(p).ok


def test_edited_parameters_are_detected(tmp_path):
    p, _ = _log(tmp_path)
    lines = _lines(p)
    e = json.loads(lines[2])
    e["params"]["args"][1] = 99.0
    lines[2] = canonical_json(e)
    _write(p, lines)
    v = verify(p)
    assert not v.ok and v.status == "failed" and v.first_bad_index == 2 and "edited" in v.reason
    assert v.problems[0].startswith(f"{p}: entry 2: ") and "verified" not in v.describe()
    with pytest.raises(AuditTamperedError, match="entry 2"):
        AuditLog.open(p)
    # Opened for reading only, it refuses appends.
    ro = AuditLog.open(p, strict=False)
    assert not ro.verification.ok and len(ro.entries) == 5
    with pytest.raises(AuditTamperedError):
        ro.append("timeline.move", {})


def test_edit_with_recomputed_hash_breaks_the_next_link(tmp_path):
    p, _ = _log(tmp_path)
    lines = _lines(p)
    e = json.loads(lines[1])
    e["action"] = "timeline.remove"
    e["hash"] = entry_hash(e)
    lines[1] = canonical_json(e)
    _write(p, lines)
    v = verify(p)
    # the signature catches the edited entry itself; the next link breaks too
    assert not v.ok and v.first_bad_index == 1 and "signature" in v.reason
    assert "entry 2: its 'prev'" in v.problems[1]


def test_deleted_and_reordered_entries_are_detected(tmp_path):
    p, _ = _log(tmp_path)
    lines = _lines(p)
    _write(p, lines[:2] + lines[3:])
    v = verify(p)
    assert not v.ok and v.first_bad_index == 2
    _write(p, [lines[0], lines[2], lines[1]] + lines[3:])
    v = verify(p)
    assert not v.ok and v.first_bad_index == 1
    _write(p, lines[1:])
    assert verify(p).first_bad_index == 0
    _write(p, lines[:3] + ["not json"] + lines[4:])
    v = verify(p)
    assert not v.ok and v.first_bad_index == 3 and "not a JSON entry" in v.reason
    # the same bad line last is a torn final record (an interrupted append), not tampering
    _write(p, lines[:4] + ["not json"])
    v = verify(p)
    assert v.ok and v.n_entries == 4 and v.torn_tail_bytes == len("not json\n") and "torn" in v.warnings[0]


def test_truncation_is_detected_against_an_anchor(tmp_path):
    p, log = _log(tmp_path)
    a = anchor(log)
    lines = _lines(p)
    _write(p, lines[:-1])
    assert verify(p).ok  # a chain alone cannot know it lost its tail
    v = verify(p, anchor=a)
    assert not v.ok and v.first_bad_index == 4 and "removed from the end" in v.reason
    # A log rewritten from scratch with fresh hashes is caught by the anchor's head.
    p.unlink()
    fresh = AuditLog.open(p)
    for k in range(5):
        fresh.append("timeline.move", {"forged": k})
    v = verify(p, anchor=a)
    assert not v.ok and "rewritten" in v.reason


def test_appends_are_fsynced(tmp_path, monkeypatch):
    calls = []
    real = os.fsync
    monkeypatch.setattr(audit.os, "fsync", lambda fd: (calls.append(fd), real(fd)))
    p = audit_path(tmp_path / "x.sketchanim")
    log = AuditLog.open(p)
    log.append("a", {})
    n_first = len(calls)
    log.append("b", {})
    assert n_first >= 2  # the line, then the new file's folder (the new key's too: made on first use)
    assert len(calls) == n_first + 1


def test_two_writers_chain_on_the_file(tmp_path):
    p = audit_path(tmp_path / "x.sketchanim")
    a, b = AuditLog.open(p), AuditLog.open(p)
    a.append("one", {})
    b.append("two", {})  # b read an empty log, but chains on what is in the file
    a.append("three", {})
    v = verify(p)
    assert v.ok and v.n_entries == 3
    assert [e["action"] for e in audit.read_entries(p)] == ["one", "two", "three"]


def test_bad_params_are_refused(tmp_path):
    log = AuditLog.open(tmp_path / "x.audit.jsonl")
    with pytest.raises(audit.AuditError, match="not JSON"):
        log.append("x", {"v": float("nan")})
    with pytest.raises(audit.AuditError, match="non-empty"):
        log.append("", {})
    assert not (tmp_path / "x.audit.jsonl").exists()
    with pytest.raises(audit.AuditError, match="no audit log"):
        AuditLog.open(tmp_path / "none.jsonl", create=False)


def test_audited_history_logs_every_edit(tmp_path):
    p = audit_path(tmp_path / "x.sketchanim")
    h = AuditedHistory(AuditLog.open(p))
    blk = Block(0, 99, 0.0, 120.0, clip_id=3, source="a.bvh")
    h.do("add", blk)
    h.do("move", 0, 1.25)
    h.undo()
    h.redo()
    with pytest.raises(Exception):
        h.do("move", 7, 1.0)  # fails: not logged
    entries = audit.read_entries(p)
    assert [e["action"] for e in entries] == ["timeline.add", "timeline.move", "timeline.undo", "timeline.redo"]
    assert entries[1]["params"]["args"] == [0, 1.25]
    assert entries[0]["params"]["args"][0]["sketchanim.block"]["clip_id"] == 3
    assert verify(p).ok
    # The audit log's params are the project's edit log: replaying them gives the same timeline.
    from sketchanim.storage.project import RecordingHistory

    replay = RecordingHistory.replay([{"op": e["action"].split(".", 1)[1], "params": e["params"]} for e in entries])
    assert replay.current.blocks[0].start == h.current.blocks[0].start == 1.25


def _library(tmp_path):
    """A small database with one clip: the kick take of the starter library."""
    path = tmp_path / "lib.sqlite"
    with Database.open(path) as db:
        cid = db.add_clip(starter_clip("kick"), sha256="d" * 64, path="starter:kick", name="kick",
                          library="starter", licence="test")
    return path, cid


def test_a_save_records_the_databases_identity_and_writes_it_into_the_project(tmp_path):
    """The project states a rewritten ``database.sha256``; the signed save records (and the file
    holds) the content identity of the database it names, read at the save."""
    db, cid = _library(tmp_path)
    blk = {"clip_id": cid, "from_frame": 0, "to_frame": 20, "start": 0.0, "fps": 30.0}
    proj = tmp_path / "case.sketchanim"
    _, entry = save_project_logged(proj, Project(blocks=(blk,), database=DatabaseRef(db, "0" * 64, 99)))
    want = database_sha256(db)
    assert entry["params"]["database_sha256"] == want != "0" * 64
    assert load_project(proj).database.sha256 == want and load_project(proj).database.clips == 1
    v = verify(audit_path(proj), anchor=json.loads(proj.read_text())["settings"]["audit_anchor"], project_path=proj)
    assert v.ok and v.last_save["database_sha256"] == want, v.problems
    assert not any("did not record the database identity" in w for w in v.warnings)
    # a database that cannot be read: None recorded, and the project states none either
    gone = Project(blocks=(blk,), database=DatabaseRef(tmp_path / "gone.sqlite", "0" * 64, 99))
    _, entry = save_project_logged(proj, gone)
    assert entry["params"]["database_sha256"] is None and load_project(proj).database.sha256 is None
    assert not (tmp_path / "gone.sqlite").exists()  # read-only: nothing created


def test_an_old_format_save_entry_verifies_with_a_warning(tmp_path):
    """A save entry written before saves recorded the database identity still verifies; the
    verification says this save did not record it."""
    proj = tmp_path / "case.sketchanim"
    log = AuditLog.open(audit_path(proj))
    saved = save_project(proj, audit.with_audit_anchor(Project(blocks=()), log))
    log.append("project.save", {"sha256": hashlib.sha256(saved.read_bytes()).hexdigest(), "path": saved.name})
    v = verify(audit_path(proj), anchor=json.loads(proj.read_text())["settings"]["audit_anchor"], project_path=proj)
    assert v.ok and v.status == "verified" and v.project_ok, v.problems
    assert [w for w in v.warnings if "entry 0: this save did not record the database identity" in w], v.warnings
