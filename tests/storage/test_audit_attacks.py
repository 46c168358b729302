"""The audit log attacked as an outsider would: each forgery crafted on the files, then the real
:func:`verify` (with the project's own anchor and the project file) must fail, naming the entry.

The victim's project is saved twice through :func:`save_project_logged` (a block, then the block
moved), with timeline entries between; the attacker can write every file in the project folder
but does not hold the victim's key.
"""

from __future__ import annotations

import base64
import datetime as dt
import errno
import hashlib
import json
import os

import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from sketchanim.storage import audit, signing
from sketchanim.storage.audit import (GENESIS, AuditError, AuditLog, AuditTamperedError, audit_path,
                                      canonical_json, entry_hash, read_entries, save_project_logged, verify)
from sketchanim.storage.project import Project, load_project


@pytest.fixture(autouse=True)
def data_dir(tmp_path, monkeypatch):
    d = tmp_path / "data"
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(d))
    return d


@pytest.fixture
def case(tmp_path):
    """The victim's project and its log: 2 edits, a save, 2 edits, a save, an export."""
    proj = tmp_path / "case" / "case.sketchanim"
    proj.parent.mkdir()
    log = AuditLog.open(audit_path(proj))
    blk = {"clip_id": 3, "from_frame": 0, "to_frame": 99, "start": 0.0, "fps": 120.0}
    log.append("timeline.add", {"args": [1], "kwargs": {}})
    log.append("timeline.move", {"args": [0, 1.0], "kwargs": {}})
    save_project_logged(proj, Project(blocks=(blk,)), log)
    log.append("timeline.move", {"args": [0, 2.5], "kwargs": {}})
    log.append("scene.place", {"block": 0})
    save_project_logged(proj, Project(blocks=({**blk, "start": 2.5},)), log)
    log.append("export", {"path": "out.bvh"})
    v = check(proj)
    assert v.ok and v.status == "verified" and v.project_ok and v.n_entries == 7, v.problems
    return proj


def check(proj):
    """What the report runs: the log against the anchor in the project file, and its content."""
    anchor = json.loads(proj.read_text())["settings"].get("audit_anchor")
    return verify(audit_path(proj), anchor=anchor, project_path=proj)


def lines(proj) -> list[str]:
    return audit_path(proj).read_text(encoding="utf-8").splitlines()


def write(proj, rows) -> None:
    audit_path(proj).write_text("".join(r + "\n" for r in rows), encoding="utf-8")


def later(t: str, seconds: float = 1.0) -> str:
    d = dt.datetime.fromisoformat(t[:-1] + "+00:00") + dt.timedelta(seconds=seconds)
    return d.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def forge(n, prev, action, params, time, key: Ed25519PrivateKey | None = None, claim: bytes | None = None) -> dict:
    """An entry with a correct hash; signed by ``key`` when given (``claim``: the public key it
    names instead of ``key``'s own)."""
    e = {"n": n, "time": time, "action": action, "params": params, "prev": prev}
    if key is not None:
        e["key"] = base64.b64encode(claim or signing.public_key_bytes(key)).decode()
    body = canonical_json(e).encode()
    e["hash"] = hashlib.sha256(body).hexdigest()
    if key is not None:
        e["sig"] = signing.sign(key, body)
    assert e["hash"] == entry_hash(e)
    return e


def assert_failed(v, entry: int | None, *words):
    assert v.status == "failed" and not v.ok and "verified" not in v.describe()
    assert v.problems and all("\n" not in p for p in v.problems)
    hit = [p for p in v.problems if (entry is None or f": entry {entry}: " in p) and all(w in p for w in words)]
    assert hit, v.problems
    assert str(v.path) in hit[0]


def test_appended_entry_with_a_correct_hash_but_no_signature(case):
    rows = lines(case)
    last = json.loads(rows[-1])
    rows.append(canonical_json(forge(7, last["hash"], "export", {"path": "innocent.bvh"}, later(last["time"]))))
    write(case, rows)
    assert_failed(check(case), 7, "not signed", "follows signed entry 0")
    assert_failed(verify(audit_path(case)), 7, "not signed")  # without the anchor or project too
    with pytest.raises(AuditTamperedError, match="entry 7"):
        AuditLog.open(audit_path(case))


def test_appended_entry_signed_by_the_attackers_key(case):
    evil = Ed25519PrivateKey.generate()
    rows = lines(case)
    last = json.loads(rows[-1])
    rows.append(canonical_json(forge(7, last["hash"], "export", {"path": "x.bvh"}, later(last["time"]), evil)))
    write(case, rows)
    fp = signing.fingerprint(signing.public_key_bytes(evil))
    v = check(case)
    assert_failed(v, 7, fp, "not trusted", "to trust it", str(signing.trusted_dir()))
    assert fp in v.signers  # who signed is reported, trusted or not
    # the attacker's signature, claiming the victim's key: not a valid signature
    rows[-1] = canonical_json(forge(7, last["hash"], "export", {"path": "x.bvh"}, later(last["time"]), evil,
                                    claim=signing.public_key_bytes(signing.load_key())))
    write(case, rows)
    assert_failed(check(case), 7, "not a valid signature", "forged or edited")


def _resign(proj, key, edit) -> None:
    """Rewrite the whole chain with ``edit`` applied to the entries, re-hashed and re-signed with
    ``key``; the project file edited the same way (its anchor and the save entry's sha256
    updated to match), as an attacker who holds ``key`` would."""
    old = [json.loads(r) for r in lines(proj)]
    doc = json.loads(proj.read_text())
    doc["sequence"]["blocks"][0]["start"] = 9.0  # the forged content
    last_save = max(i for i, e in enumerate(old) if e["action"] == "project.save")
    out, prev = [], GENESIS
    for i, e in enumerate(old):
        params = edit(i, e)
        if i == last_save:
            doc["settings"]["audit_anchor"] = {"entries": i, "head": prev,
                                               "key": signing.fingerprint(signing.public_key_bytes(key))}
            text = json.dumps(doc, indent=2)
            proj.write_text(text)
            params = {**params, "sha256": hashlib.sha256(text.encode()).hexdigest()}
        f = forge(i, prev, e["action"], params, e["time"], key)
        out.append(canonical_json(f))
        prev = f["hash"]
    write(proj, out)


def test_rehashed_resigned_chain_with_updated_anchor_fails_without_the_key(case, data_dir):
    evil = Ed25519PrivateKey.generate()
    _resign(case, evil, lambda i, e: {**e["params"], "args": [0, 9.0]} if e["action"] == "timeline.move" else
            e["params"])
    fp = signing.fingerprint(signing.public_key_bytes(evil))
    v = check(case)
    assert_failed(v, 0, fp, "not trusted")
    assert v.signers == (fp,) and len(v.problems) == 7  # every entry is named
    assert load_project(case).blocks[0]["start"] == 9.0  # the forged project itself loads
    # The rule, not the chain, stops it: the same files verify once that key is trusted.
    signing.trusted_dir().mkdir(parents=True, mode=0o700)
    (signing.trusted_dir() / "mallory.pub").write_text(signing.public_key_text(evil) + "\n")
    v = check(case)
    assert v.ok and v.status == "verified" and v.signers == (fp,) and v.project_ok


def test_rewritten_unsigned_chain_is_never_verified(case):
    # an attacker without any key drops the signatures and re-hashes the whole chain
    old = [json.loads(r) for r in lines(case)]
    out, prev = [], GENESIS
    for i, e in enumerate(old):
        f = forge(i, prev, e["action"], e["params"], e["time"])
        out.append(canonical_json(f))
        prev = f["hash"]
    write(case, out)
    doc = json.loads(case.read_text())
    doc["settings"]["audit_anchor"] = {"entries": len(out), "head": prev}
    case.write_text(json.dumps(doc))
    v = verify(audit_path(case), anchor=doc["settings"]["audit_anchor"])
    assert v.status == "unsigned" and not v.ok and "verified" not in v.describe()


def test_truncation_without_an_anchor_is_caught_by_the_save_rule(case):
    rows = lines(case)
    write(case, rows[:5])  # the second save and what followed it removed
    v = verify(audit_path(case), project_path=case)
    assert_failed(v, 2, "changed after its last recorded save")
    assert v.project_ok is False
    write(case, rows[:2])  # no save left at all
    v = verify(audit_path(case), project_path=case)
    assert_failed(v, None, "no project.save entry records the content of case.sketchanim")
    # and with the project's anchor, the cut is named as such
    assert_failed(check(case), 2, "removed from the end")


def test_deleted_entry_in_the_middle(case):
    rows = lines(case)
    write(case, rows[:3] + rows[4:])
    assert_failed(check(case), 3, "numbered 4 at position 3")


def test_timestamp_going_backwards(case):
    # even an entry signed by the user's own key (a clock set back, a replayed entry)
    rows = lines(case)
    last = json.loads(rows[-1])
    rows.append(canonical_json(forge(7, last["hash"], "export", {}, later(last["time"], -3600), signing.load_key())))
    write(case, rows)
    assert_failed(check(case), 7, "timestamps went backwards")


def test_appends_keep_time_order_when_the_clock_is_behind(case):
    rows = lines(case)
    last = json.loads(rows[-1])
    future = later(last["time"], 86400)
    rows.append(canonical_json(forge(7, last["hash"], "export", {}, future, signing.load_key())))
    write(case, rows)
    e = AuditLog.open(audit_path(case)).append("report", {})
    assert e["time"] == future and check(case).ok


def test_project_edited_after_its_last_save(case):
    doc = json.loads(case.read_text())
    doc["sequence"]["blocks"][0]["start"] = 7.25  # the block moved by hand
    case.write_text(json.dumps(doc, indent=2))
    v = check(case)
    assert_failed(v, 5, "the project was changed after its last recorded save", "case.sketchanim")
    assert v.project_ok is False
    # the log alone is intact: without the project it still verifies
    assert verify(audit_path(case)).ok


def test_legacy_unsigned_log_is_unsigned_then_covered_by_signed_entries(tmp_path):
    proj = tmp_path / "old.sketchanim"
    rows, prev = [], GENESIS
    for i, action in enumerate(["timeline.add", "project.save", "export"]):
        params = {"path": str(proj)} if action == "project.save" else {}
        f = forge(i, prev, action, params, f"2026-01-0{i + 1}T10:00:00.000000Z")
        rows.append(canonical_json(f))
        prev = f["hash"]
    write(proj, rows)
    from sketchanim.storage.project import save_project

    save_project(proj, Project(settings={"audit_anchor": {"entries": 3, "head": prev}}))
    v = check(proj)
    assert v.status == "unsigned" and not v.ok and v.project_ok is None and v.signers == ()
    assert "verified" not in v.describe() and v.describe().startswith("UNSIGNED: 3 entries")
    # the user saves it with this program: the signed save covers the legacy prefix
    saved, entry = save_project_logged(proj, load_project(proj))
    assert entry["n"] == 3 and entry["prev"] == prev and entry["sig"]
    v = check(proj)
    assert v.ok and v.status == "verified" and v.unsigned_entries == 3 and v.project_ok
    assert any("entries 0 to 2 are not signed" in w for w in v.warnings)
    assert json.loads(proj.read_text())["settings"]["audit_anchor"] == {"entries": 3, "head": prev}


def test_torn_append_is_a_warning_and_the_next_append_recovers_it(case):
    p = audit_path(case)
    before = p.read_bytes()
    last = json.loads(lines(case)[-1])
    whole = canonical_json(forge(7, last["hash"], "report", {}, later(last["time"]), signing.load_key())).encode()
    torn = whole[: len(whole) // 2]
    p.write_bytes(before + torn)  # the process died half way through the write
    v = check(case)
    assert v.ok and v.status == "verified" and v.n_entries == 7 and v.torn_tail_bytes == len(torn)
    assert v.warnings[0] == (f"{p}: a torn final record of {len(torn)} bytes (an interrupted append) is ignored; "
                             "the next append removes it and records an audit.recovered entry")
    assert "torn final record" in v.describe() and read_entries(p)[-1]["action"] == "export"
    e = AuditLog.open(p).append("report", {"out": "r.html"})
    entries = read_entries(p)
    assert [x["action"] for x in entries[-2:]] == ["audit.recovered", "report"] and e == entries[-1]
    assert entries[-2]["params"] == {"discarded_bytes": len(torn), "sha256": hashlib.sha256(torn).hexdigest()}
    assert p.read_bytes().startswith(before)
    v = check(case)
    assert v.ok and v.torn_tail_bytes == 0 and v.warnings == ()


def _disk_full(monkeypatch):
    real = os.write

    def half_then_enospc(fd, data):
        real(fd, bytes(data[: max(1, len(data) // 2)]))
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(audit.os, "write", half_then_enospc)


@pytest.mark.parametrize("torn", [b"", b'{"n":7,"ti'])
def test_disk_full_append_leaves_the_file_as_before(case, monkeypatch, torn):
    p = audit_path(case)
    p.write_bytes(p.read_bytes() + torn)
    before = p.read_bytes()
    log = AuditLog.open(p)
    with monkeypatch.context() as m:
        _disk_full(m)
        with pytest.raises(AuditError) as err:
            log.append("export", {"path": "big.bvh"})
    assert str(p) in str(err.value) and "No space left on device" in str(err.value)
    assert "nothing of it is kept" in str(err.value) and "\n" not in str(err.value)
    if not torn:
        assert p.read_bytes() == before
    else:  # the torn bytes cannot be written back either on a disk that stays full
        assert p.read_bytes() == before[: len(before) - len(torn)]
    v = check(case)
    assert v.ok and v.n_entries == 7
    log.append("export", {"path": "small.bvh"})  # space again: the same log goes on
    assert check(case).ok


def test_symlinked_log_pointing_outside_the_project_folder(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    victim = outside / "notes.txt"
    victim.write_text("precious\n")
    proj = tmp_path / "case" / "case.sketchanim"
    proj.parent.mkdir()
    os.symlink(victim, audit_path(proj))
    with pytest.raises(AuditTamperedError) as err:
        AuditLog.open(audit_path(proj))
    msg = str(err.value)
    assert "symbolic link" in msg and str(victim) in msg and "outside the project folder" in msg and "\n" not in msg
    ro = AuditLog.open(audit_path(proj), strict=False)
    with pytest.raises(AuditError):
        ro.append("export", {})
    with pytest.raises(AuditTamperedError):
        save_project_logged(proj, Project())
    assert not proj.exists()  # refused before the project is written
    assert victim.read_text() == "precious\n"
    v = verify(audit_path(proj), project_path=proj)
    assert_failed(v, None, "symbolic link", "refused")


def test_log_swapped_for_a_link_after_opening(case, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    log = AuditLog.open(audit_path(case))
    audit_path(case).unlink()
    os.symlink(victim, audit_path(case))
    with pytest.raises(AuditError, match="symbolic link"):
        log.append("export", {})
    assert victim.read_text() == "precious\n"


@pytest.mark.parametrize("field,value,words", [
    ("sig", 10**12, "not a valid signature"),  # never bytes(10**12)
    ("sig", ["x"], "not a valid signature"),
    ("key", {"k": 1}, "not the base64 of a 32-byte"),
    ("key", "AAAA", "not the base64 of a 32-byte"),
    ("time", 5, "not an ISO 8601 UTC time"),
    ("time", "yesterday", "not an ISO 8601 UTC time"),
    ("action", 7, "not a non-empty string"),
    ("params", [1, 2], "params are not a JSON object"),
    ("n", True, "numbered True"),
])
def test_hostile_field_values_fail_cleanly(case, field, value, words):
    rows = lines(case)
    last = json.loads(rows[-1])
    e = forge(7, last["hash"], "export", {}, later(last["time"]), signing.load_key())
    e[field] = value
    if field != "sig":
        e["hash"] = entry_hash(e)  # a correct hash: the check behind it must catch the value
    rows.append(canonical_json(e))
    write(case, rows)
    assert_failed(check(case), 7, words)
