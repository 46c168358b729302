"""Checking an audit log's entries one at a time (hash chain, times, signatures), its anchor and
its project, into an :class:`~sketchanim.storage.audit_entries.AuditVerification`."""

from __future__ import annotations

import base64
import binascii
import datetime as _dt
import hashlib
from pathlib import Path
from typing import Mapping

from . import signing
from .audit_entries import (
    _REQUIRED,
    _SIGNATURE,
    GENESIS,
    AuditVerification,
    _format_time,
    _parse_time,
    _split,
    canonical_json,
    entry_body,
)
from .signing import SigningError

def _trusted_dict(trusted) -> dict[str, bytes]:
    """fingerprint -> raw key of ``trusted`` (raw 32-byte keys, their base64, or such a mapping)."""
    out: dict[str, bytes] = {}
    values = trusted.values() if isinstance(trusted, Mapping) else trusted
    for k in values:
        raw = base64.b64decode(k, validate=True) if isinstance(k, str) else bytes(k)
        out[signing.fingerprint(raw)] = raw
    return out


def _trust_hint(key_b64: str) -> str:
    return (f"to trust it, save its public key {key_b64} as a .pub file in {signing.trusted_dir()}")


class _Checker:
    """Checks entries one at a time (so an append continues from what was already checked)."""

    def __init__(self, trusted: dict[str, bytes]):
        self.trusted = trusted
        self.n = 0
        self.prev = GENESIS
        self.last_time: _dt.datetime | None = None
        self.first_signed: int | None = None
        self.unsigned = 0
        self.signers: list[str] = []
        self.problems: list[tuple[int | None, str]] = []
        self.broken = False
        self.last_save: tuple[int, dict] | None = None
        self.entries: list[dict] = []  # that parsed as objects
        self.hashes: list[str | None] = []  # per position: the entry's stored hash
        self.keys: list[str | None] = []  # per position: fingerprint of a valid signature

    def clone(self) -> "_Checker":
        c = _Checker(self.trusted)
        c.__dict__.update({k: (list(v) if isinstance(v, list) else v) for k, v in self.__dict__.items()})
        return c

    def bad(self, i: int | None, reason: str, *, fatal: bool = False) -> None:
        self.problems.append((i, reason))
        if fatal:
            self.broken = True

    def feed(self, e) -> None:
        i = self.n
        self.n += 1
        if isinstance(e, dict):
            self.entries.append(e)
        self.hashes.append(e.get("hash") if isinstance(e, dict) else None)
        self.keys.append(None)
        if self.broken:
            return
        if isinstance(e, str):
            return self.bad(i, e, fatal=True)
        missing = [k for k in _REQUIRED if k not in e]
        if missing:
            return self.bad(i, f"entry lacks {', '.join(missing)}", fatal=True)
        extra = [k for k in e if k not in _REQUIRED and k not in _SIGNATURE]
        if extra:
            return self.bad(i, f"entry has unexpected fields {', '.join(sorted(extra))}", fatal=True)
        if e["n"] != i or isinstance(e["n"], bool):
            return self.bad(i, f"entry numbered {e['n']!r} at position {i} (entries deleted or reordered)", fatal=True)
        if e["prev"] != self.prev:
            return self.bad(i, "its 'prev' is not the hash of the entry before it (an entry was changed, deleted "
                               "or moved)", fatal=True)
        try:
            body = canonical_json(entry_body(e)).encode("utf-8")
        except (TypeError, ValueError) as exc:
            return self.bad(i, f"cannot be hashed ({exc})", fatal=True)
        h = hashlib.sha256(body).hexdigest()
        if e["hash"] != h:
            return self.bad(i, f"its content does not match its hash (stored {str(e['hash'])[:16]}…, computed "
                               f"{h[:16]}…): the entry was edited", fatal=True)
        self.prev = h
        if not isinstance(e["action"], str) or not e["action"]:
            self.bad(i, f"its action {e['action']!r} is not a non-empty string")
        if not isinstance(e["params"], dict):
            self.bad(i, f"its params are not a JSON object ({type(e['params']).__name__})")
        t = _parse_time(e["time"])
        if t is None:
            self.bad(i, f"its time {e['time']!r} is not an ISO 8601 UTC time (…Z)")
        elif self.last_time is not None and t < self.last_time:
            self.bad(i, f"its time {e['time']} is earlier than the entry before it ({_format_time(self.last_time)}): "
                        "timestamps went backwards")
        if t is not None:
            self.last_time = t if self.last_time is None else max(t, self.last_time)
        self._check_signature(i, e, body)
        if e["action"] == "project.save":
            self.last_save = (i, e)

    def _check_signature(self, i: int, e: dict, body: bytes) -> None:
        has = [k for k in _SIGNATURE if k in e]
        if not has:
            self.unsigned += 1
            if self.first_signed is not None:
                self.bad(i, f"the entry is not signed, but follows signed entry {self.first_signed} (an entry "
                            "added without the key)")
            return
        if len(has) == 1:
            return self.bad(i, f"the entry has a {has[0]!r} but no {'sig' if has[0] == 'key' else 'key'!r}")
        if self.first_signed is None:
            self.first_signed = i
        try:
            raw = base64.b64decode(e["key"], validate=True) if isinstance(e["key"], str) else b""
        except (binascii.Error, ValueError):
            raw = b""
        if len(raw) != 32:
            return self.bad(i, "its 'key' is not the base64 of a 32-byte Ed25519 public key")
        fp = signing.fingerprint(raw)
        if not signing.verify_signature(raw, body, e["sig"]):
            return self.bad(i, f"its signature is not a valid signature of its content by the key it names ({fp}): "
                               "the entry was forged or edited")
        self.keys[-1] = fp
        if fp not in self.signers:
            self.signers.append(fp)
        if fp not in self.trusted:
            self.bad(i, f"signed by {fp}, a key that is not trusted ({_trust_hint(e['key'])})")


def _check_anchor(chk: _Checker, anchor) -> None:
    if not isinstance(anchor, Mapping):
        return chk.bad(None, f"the anchor is not a JSON object ({type(anchor).__name__})")
    n, head, key = anchor.get("entries", 0), anchor.get("head"), anchor.get("key")
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        return chk.bad(None, f"the anchor's 'entries' is not a count ({n!r})")
    if head is not None and not isinstance(head, str):
        return chk.bad(None, f"the anchor's 'head' is not a hash ({head!r})")
    if chk.n < n:
        return chk.bad(chk.n, f"the log holds {chk.n} entries but {n} were recorded (entries removed from the end)")
    if n > 0 and head is not None and chk.hashes[n - 1] != head:
        return chk.bad(n - 1, "the entry the anchor names has another hash (the log was rewritten)")
    if n > 0 and key is not None and chk.keys[n - 1] != key:
        who = chk.keys[n - 1] or "no valid signature"
        return chk.bad(n - 1, f"the anchor names {key!r} as the signer of this entry, but it carries {who} "
                              "(the log was re-signed)")


def _check_project(chk: _Checker, log_path: Path, project_path: Path, warnings: list) -> bool | None:
    try:
        if project_path.resolve().parent != log_path.resolve().parent:
            chk.bad(None, f"the log is not in the folder of {project_path}")
            return False
        data = project_path.read_bytes()
    except (OSError, RuntimeError) as exc:
        chk.bad(None, f"the project {project_path} cannot be read ({getattr(exc, 'strerror', None) or exc})")
        return False
    now = hashlib.sha256(data).hexdigest()
    save = chk.last_save
    recorded = save[1]["params"].get("sha256") if save is not None and isinstance(save[1]["params"], dict) else None
    if not isinstance(recorded, str):
        if chk.first_signed is None:
            warnings.append(f"no project.save entry records the content of {project_path.name} (a log written "
                            "before saves were recorded): the project cannot be tied to the log")
            return None
        chk.bad(save[0] if save is not None else None,
                f"no project.save entry records the content of {project_path.name} (sha256 {now[:16]}…): it was "
                "saved without its audit log, or the log's last entries were removed")
        return False
    if recorded != now:
        chk.bad(save[0], f"the last project.save records sha256 {recorded[:16]}…, but {project_path.name} has "
                         f"sha256 {now[:16]}… now: the project was changed after its last recorded save")
        return False
    name = save[1]["params"].get("path")
    if isinstance(name, str) and name != project_path.name:
        warnings.append(f"{log_path}: entry {save[0]}: the project was saved as {name!r} and is now named "
                        f"{project_path.name!r} (renamed or copied outside this program)")
    if "database_sha256" not in save[1]["params"]:
        # A save written before saves recorded it: the project's own database.sha256, which
        # whoever can re-sign can rewrite, decides whether its queries are expected to reproduce.
        warnings.append(f"{log_path}: entry {save[0]}: this save did not record the database identity (a log "
                        "written before saves recorded it): whether the project's queries must give their recorded "
                        "results is decided by the project's own database.sha256, which the signature does not "
                        "tie to the database")
    return True


def _result(p: Path, chk: _Checker, exists: bool, torn: int, warnings: list, project_ok) -> AuditVerification:
    problems = tuple(f"{p}: entry {i}: {r}" if i is not None else f"{p}: {r}" for i, r in chk.problems)
    if torn:
        warnings.insert(0, f"{p}: a torn final record of {torn} bytes (an interrupted append) is ignored; the next "
                           "append removes it and records an audit.recovered entry")
    if chk.problems:
        status = "failed"
    elif not exists or chk.n == 0:
        status = "absent"
    elif chk.first_signed is None:
        status = "unsigned"
    else:
        status = "verified"
        if chk.first_signed > 0:
            warnings.append(f"{p}: entries 0 to {chk.first_signed - 1} are not signed (written before signing); "
                            f"signed entry {chk.first_signed} chains over them")
    first = next(((i, r) for i, r in chk.problems if i is not None), None) if chk.problems else None
    if chk.problems and first is None:
        first = chk.problems[0]
    return AuditVerification(
        ok=status == "verified", n_entries=chk.n, first_bad_index=None if first is None else first[0],
        reason="" if first is None else first[1], head=chk.prev, status=status, signers=tuple(chk.signers),
        problems=problems, warnings=tuple(warnings), torn_tail_bytes=torn, project_ok=project_ok, path=str(p),
        unsigned_entries=chk.unsigned,
        last_save=dict(chk.last_save[1]["params"]) if chk.last_save and isinstance(chk.last_save[1]["params"], dict)
        else None)


def _load_trusted(trusted, chk_problems: list) -> dict[str, bytes]:
    if trusted is not None:
        try:
            return _trusted_dict(trusted)
        except (binascii.Error, ValueError, TypeError) as exc:
            chk_problems.append((None, f"a trusted key is not a raw or base64 Ed25519 public key ({exc})"))
            return {}
    try:
        return signing.trusted_keys()
    except SigningError as exc:
        chk_problems.append((None, f"the trusted keys cannot be used: {exc}"))
        return {}


def _verify_data(p: Path, data: bytes, exists: bool, problem: str | None, *, anchor=None, project_path=None,
                 trusted=None, checker: _Checker | None = None, start: int = 0):
    """(AuditVerification, checker, verified length) of the log bytes ``data``; ``checker`` /
    ``start``: continue from a checker that has checked ``data[:start]``."""
    if checker is None:
        early: list = []
        chk = _Checker(_load_trusted(trusted, early))
        chk.problems.extend(early)
        start = 0
    else:
        chk = checker.clone()
    warnings: list[str] = []
    if problem is not None:
        chk.bad(None, problem, fatal=True)
        return _result(p, chk, exists, 0, warnings, None), chk, 0
    entries, torn = _split(data[start:], chk.n)
    for e in entries:
        chk.feed(e)
    good = len(data) - torn
    if anchor is not None:
        _check_anchor(chk, anchor)
    project_ok = None
    if project_path is not None:
        project_ok = _check_project(chk, p, Path(project_path), warnings)
    return _result(p, chk, exists, torn, warnings, project_ok), chk, good
