"""The audit log of a project: every action appended, chained by hash and signed with the user's key.

The log is a JSON-lines file beside the project, ``<name>.sketchanim.audit.jsonl``. Each line is
one entry::

    {"n": 3, "time": "2026-12-13T17:40:02.123456Z", "action": "timeline.trim_start",
     "params": {...}, "prev": "<hash of entry 2>", "key": "<base64 raw Ed25519 public key>",
     "hash": "<sha256>", "sig": "<base64 Ed25519 signature>"}

``hash`` is the sha256 (hex) of the entry's canonical JSON *without* ``hash`` and ``sig`` (keys
sorted, no spaces, UTF-8, see :func:`canonical_json` and :func:`entry_body`), which includes
``prev``, the previous entry's hash (64 zeros for entry 0), and ``key``. ``sig`` is the Ed25519
signature of those same canonical bytes by the key ``key`` names (:mod:`.signing`: the user's
key, made on first use in the data folder). Entries without ``key`` and ``sig`` (a log written
before signing) still parse.

:func:`verify` checks, for the file as it is:

- the chain: numbering, ``prev`` links and hashes (an edited, deleted or moved entry);
- timestamps never go backwards (appends write ``max(now, previous time)``);
- every signed entry carries a valid signature by a *trusted* key (this user's, or one in
  ``<data dir>/keys/trusted/*.pub``); a valid signature by another key fails, naming its
  fingerprint and how to trust it;
- unsigned entries only as a legacy prefix: once an entry is signed, every later one must be
  (the first signed entry's ``prev`` covers the unsigned ones before it, as the anchor saved
  in a project covers the entries before a signed ``project.save``); a log with no signed entry
  is ``"unsigned"``, never ``"verified"``;
- an anchor (:func:`anchor`: entry count, head hash and the head's signer, kept in the project
  file or a printed report): the log still holds that prefix (entries removed from the end, a
  rewritten log);
- with ``project_path``: the last ``project.save`` entry's ``params.sha256`` is the sha256 of
  the project file's bytes now (:func:`save_project_logged` writes it on every save). A save
  entry without ``params.database_sha256`` (a log written before saves recorded the database's
  identity) verifies, with a warning that this save did not record the database identity.

What signing does not stop: whoever holds a trusted key can write anything; and someone who can
write the folder can roll the project *and* its log back together to an earlier save (both are
then as they were, consistently signed).

Appends take an exclusive lock on the file where the platform has one, re-read and check the log
under the lock (so two processes chain correctly), write the records as one line each and
``fsync``; a new log's folder is fsynced too. A record is committed by its final newline: bytes
after the last newline, or a final line that does not parse, are a *torn tail* (an interrupted
append), which :func:`verify` reports as a warning and the next append removes, recording an
``audit.recovered`` entry (``{"discarded_bytes", "sha256"}`` of the removed bytes) first. A write
that fails part way (a full disk) is cut back to the previous length and raises
:class:`AuditError`: the log is as it was. The log is never followed through a symbolic link
(``O_NOFOLLOW``, and the path must resolve inside its own folder); such a log fails
verification and refuses appends.

Public API::

    audit_path(project_path) -> Path
    AuditLog.open(path, *, create=True, strict=True, anchor=None, trusted=None) -> AuditLog
    AuditLog.append(action, params=None) -> dict          # the entry written (signed)
    AuditLog.entries -> tuple[dict], .verification, .head, .path, .appendable
    verify(path, *, anchor=None, project_path=None, trusted=None) -> AuditVerification
        (ok, n_entries, first_bad_index, reason, head, status, signers, problems, warnings,
         torn_tail_bytes, project_ok, path, unsigned_entries; .appendable, .describe())
    save_project_logged(path, project, log=None) -> (Path, entry)   # save + "project.save"
    read_entries(path) -> list[dict]
    anchor(path_or_log) -> {"entries": n, "head": hash[, "key": fingerprint]}
    with_audit_anchor(project, log) -> Project           # settings["audit_anchor"] for the report
    key_fingerprint(*, create=True) -> str | None        # this user's key (from .signing)
    canonical_json(obj) -> str, entry_body(entry) -> dict, entry_hash(entry) -> str
    AuditedHistory(RecordingHistory)                      # logs every timeline edit
    AuditError, AuditTamperedError
    STATUSES = ("verified", "unsigned", "failed", "absent")

This module is the entry point and holds the log's reading, verification entry points, saving
and :class:`AuditLog`; the entries' format, hashes and errors are in ``audit_entries``, the
entry-by-entry checks in ``audit_checks``.
"""

from __future__ import annotations

import base64
import binascii
import datetime as _dt
import errno
import hashlib
import json
import os
import sqlite3
import stat
from dataclasses import replace
from pathlib import Path
from typing import Mapping

from . import signing
from .atomic import fsync_dir
from .audit_checks import _Checker, _load_trusted, _result, _trusted_dict, _verify_data
# The names below are re-exported: ``sketchanim.storage.audit`` is the public entry point of
# the audit log. Reading a log's bytes stays in this module with :data:`MAX_LOG_BYTES` (the tests
# lower the limit here, by name).
from .audit_entries import (  # noqa: F401
    _CLOEXEC,
    _NOFOLLOW,
    AUDIT_SUFFIX,
    GENESIS,
    MAX_ENTRY_BYTES,
    STATUSES,
    AuditError,
    AuditTamperedError,
    AuditVerification,
    _format_time,
    _location_problem,
    _read_fd,
    _split,
    audit_path,
    canonical_json,
    entry_body,
    entry_hash,
)
from .db import DatabaseError
from .project import DatabaseRef, RecordingHistory, save_project
from .signing import SigningError, key_fingerprint  # noqa: F401  (key_fingerprint: public API here too)


__all__ = [
    "AUDIT_SUFFIX",
    "GENESIS",
    "STATUSES",
    "AuditError",
    "AuditTamperedError",
    "AuditVerification",
    "AuditLog",
    "AuditedHistory",
    "anchor",
    "audit_path",
    "canonical_json",
    "entry_body",
    "entry_hash",
    "key_fingerprint",
    "read_entries",
    "save_project_logged",
    "verify",
    "with_audit_anchor",
]

#: Largest log read (bytes): a log of a long investigation is a few MB; past this it is refused
#: rather than read into memory.
MAX_LOG_BYTES = 256 * 1024 * 1024


def _read_log(p: Path) -> tuple[bytes, bool, str | None]:
    """(bytes, exists, problem) of the log at ``p``, opened without following a link."""
    problem = _location_problem(p)
    if problem is not None:
        return b"", os.path.lexists(p), problem
    try:
        fd = os.open(p, os.O_RDONLY | _NOFOLLOW | _CLOEXEC | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        return b"", False, None
    except OSError as exc:
        return b"", True, f"cannot be read ({exc.strerror or exc})"
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            return b"", True, "the audit log is not a regular file; refused"
        if st.st_size > MAX_LOG_BYTES:
            return b"", True, (f"the audit log is {st.st_size:,} bytes, more than the {MAX_LOG_BYTES:,} a log may "
                               "hold; refused")
        return _read_fd(fd), True, None
    except OSError as exc:
        return b"", True, f"cannot be read ({exc.strerror or exc})"
    finally:
        os.close(fd)


def read_entries(path) -> list[dict]:
    """Every entry of the log (unverified; a torn tail is left out; a line that does not parse,
    or a log that is a link, raises AuditError)."""
    p = Path(path)
    data, _, problem = _read_log(p)
    if problem is not None:
        raise AuditError(f"{p}: {problem}")
    entries, _ = _split(data)
    for e in entries:
        if isinstance(e, str):
            raise AuditError(f"{p}: {e}")
    return entries


def verify(path, *, anchor: Mapping | None = None, project_path=None, trusted=None) -> AuditVerification:
    """Check the log at ``path`` (see the module docstring for the rules).

    Parameters
    ----------
    path : path
        The ``.audit.jsonl`` file (a missing file is ``"absent"``).
    anchor : {"entries": int, "head": str, "key": str (optional)}, optional
        What an earlier :func:`anchor` said (the project's ``settings["audit_anchor"]``): the
        log must still hold that many entries, with that hash at ``entries - 1`` (and, with
        ``key``, signed there by the key of that fingerprint).
    project_path : path, optional
        The project file the log belongs to: its bytes now must have the sha256 the last
        ``project.save`` entry records, and the log must be in its folder.
    trusted : iterable of bytes or str, or mapping, optional
        The public keys that may sign (32 raw bytes, or their base64); default
        :func:`~.signing.trusted_keys` (this user's key and ``keys/trusted/*.pub``).

    Returns
    -------
    AuditVerification
        Never raises for a hostile log: what is wrong is in ``problems``.
    """
    p = Path(path)
    data, exists, problem = _read_log(p)
    v, _, _ = _verify_data(p, data, exists, problem, anchor=anchor, project_path=project_path, trusted=trusted)
    return v


def anchor(log) -> dict:
    """``{"entries": n, "head": hash}`` of a log (an :class:`AuditLog` or a path), to keep
    elsewhere; with ``"key"``, the fingerprint of the head entry's signer, when it is signed."""
    if isinstance(log, AuditLog):
        entries = log.entries
    else:
        try:
            entries = read_entries(log)
        except AuditError:
            entries = []
    out: dict = {"entries": len(entries), "head": entries[-1]["hash"] if entries else GENESIS}
    if entries and isinstance(entries[-1].get("key"), str):
        try:
            out["key"] = signing.fingerprint(base64.b64decode(entries[-1]["key"], validate=True))
        except (binascii.Error, ValueError):
            pass
    return out


def with_audit_anchor(project, log):
    """A copy of ``project`` whose ``settings["audit_anchor"]`` is :func:`anchor` of ``log``: save
    it with the project so that verification detects entries removed from the log's end."""
    settings = dict(project.settings)
    settings["audit_anchor"] = anchor(log)
    return replace(project, settings=settings)


def save_project_logged(path, project, log: "AuditLog | None" = None) -> tuple[Path, dict]:
    """Save ``project`` to ``path`` and append ``project.save`` to its audit log.

    The project is written atomically by :func:`~sketchanim.storage.project.save_project` with
    ``settings["audit_anchor"]`` naming the log as it is *before* the save entry (so the signed
    save entry, whose ``params.sha256`` is the sha256 of the bytes written, covers the anchor
    and every entry before it), and with ``database.sha256`` set to the content identity
    (:func:`~sketchanim.storage.project.database_sha256`) of the database it names, read now;
    then ``{"sha256": ..., "path": <file name>, "database_sha256": ..., "clips": {...}}`` is
    appended. ``database_sha256`` is that same identity (None when the project names no
    database or it cannot be read, and then the project's ``database.sha256`` is None too):
    a verification decides by it whether a query that no longer gives its recorded results
    means a forged result or a library that changed, so a rewritten ``database.sha256`` in the
    project, even re-signed, cannot pass the one for the other. ``clips`` is what the
    project's database holds for each clip its blocks use
    (:func:`~sketchanim.storage.verify.project_clip_identities`; left out when that database
    cannot be read), so that a verification can tell the clips from others put in their place.

    Parameters
    ----------
    path : path
        The ``.sketchanim`` file.
    project : Project
    log : AuditLog, optional
        The project's log (default: :meth:`AuditLog.open` of :func:`audit_path` of ``path``).

    Returns
    -------
    (Path, dict)
        The saved path and the ``project.save`` entry.

    Raises
    ------
    AuditTamperedError
        The log does not verify (nothing is written: save with
        :func:`~sketchanim.storage.project.save_project` to keep the work without logging).
    AuditError
        The log is not the project's, or the entry cannot be written (the project is saved).
    ProjectError, OSError
        From ``save_project`` (nothing is written).
    """
    p = Path(path)
    log = log if log is not None else AuditLog.open(audit_path(p))
    if Path(log.path).absolute() != audit_path(p).absolute():
        raise AuditError(f"{log.path}: not the audit log of {p} (expected {audit_path(p)})")
    if not log.appendable or not log.refresh().appendable:
        raise AuditTamperedError(log.path, log.verification)
    # Imported here, not at the top: verify.py imports this module (its audit checks), and the
    # two at module level would be an import cycle.
    from .verify import project_clip_identities

    project, db_sha = _with_database_identity(project)
    clips = project_clip_identities(project)
    saved = save_project(p, with_audit_anchor(project, log))
    try:
        digest = hashlib.sha256(Path(saved).read_bytes()).hexdigest()
    except OSError as exc:
        raise AuditError(f"{saved}: saved, but cannot be read back to log it ({exc.strerror or exc})") from None
    params = {"sha256": digest, "path": Path(saved).name, "database_sha256": db_sha}
    if clips is not None:
        params["clips"] = clips
    entry = log.append("project.save", params)
    return Path(saved), entry


def _with_database_identity(project):
    """``(project, sha256)``: ``project`` whose ``database.sha256`` is the content identity of the
    database it names, read now, and that identity; ``(project, None)`` with ``database.sha256``
    None when it names no database or the database cannot be read (so that the project never
    states an identity its signed save does not)."""
    ref = project.database
    if ref is None:
        return project, None
    sha, clips = None, ref.clips
    if ref.path is not None:
        try:
            now = DatabaseRef.of(ref.path)  # read-only: the database is never written here
            sha, clips = now.sha256, now.clips
        except (DatabaseError, OSError, ValueError, sqlite3.Error):
            pass
    if sha == ref.sha256 and clips == ref.clips:
        return project, sha
    return replace(project, database=replace(ref, sha256=sha, clips=clips)), sha


# -- writing -------------------------------------------------------------------------------------

def _now() -> _dt.datetime:
    return _dt.datetime.now(_dt.timezone.utc)


class _Lock:
    """Exclusive lock on an open file descriptor (fcntl or msvcrt; none elsewhere)."""

    def __init__(self, fd: int):
        self.fd = fd

    def __enter__(self):
            # Imported here: the locking module is platform-specific (fcntl on POSIX, msvcrt on
            # Windows); the ImportError of one picks the other.
        try:
            import fcntl

            fcntl.flock(self.fd, fcntl.LOCK_EX)
            self._unlock = lambda: fcntl.flock(self.fd, fcntl.LOCK_UN)
        except ImportError:  # pragma: no cover - Windows
            try:
                import msvcrt

                os.lseek(self.fd, 0, os.SEEK_SET)
                msvcrt.locking(self.fd, msvcrt.LK_LOCK, 1)
                self._unlock = lambda: (os.lseek(self.fd, 0, os.SEEK_SET), msvcrt.locking(self.fd, msvcrt.LK_UNLCK, 1))
            except (ImportError, OSError):
                self._unlock = lambda: None
        return self

    def __exit__(self, *exc):
        self._unlock()


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        if n <= 0:
            raise OSError(errno.EIO, "short write")
        view = view[n:]


class AuditLog:
    """An open audit log (see the module docstring). Use :meth:`open`."""

    def __init__(self, path: Path, entries: list[dict], verification: AuditVerification, *, trusted=None,
                 anchor: Mapping | None = None):
        self.path = Path(path)
        self._entries = list(entries)
        self.verification = verification
        self._trusted = trusted
        self._anchor = anchor
        self._checked: tuple[_Checker, int, str] | None = None  # checker, bytes checked, their sha256

    @classmethod
    def open(cls, path, *, create: bool = True, strict: bool = True, anchor: Mapping | None = None,
             trusted=None) -> "AuditLog":
        """Open (and verify) the log at ``path``.

        Parameters
        ----------
        path : path
            The ``.audit.jsonl`` file (see :func:`audit_path`).
        create : bool
            A missing file is an empty log (created on the first append); else AuditError.
        strict : bool
            Raise :class:`AuditTamperedError` when the log fails verification (an ``"unsigned"``
            legacy log or an absent one opens: appending signs over it); with False the log
            opens for reading (``verification`` says what is wrong) and refuses appends.
        anchor : mapping, optional
            See :func:`verify`.
        trusted : optional
            See :func:`verify`.
        """
        p = Path(path)
        if not create and not os.path.lexists(p):
            raise AuditError(f"{p}: no audit log")
        log = cls(p, [], AuditVerification(False, 0, None, ""), trusted=trusted, anchor=anchor)
        log.refresh()
        if strict and not log.appendable:
            raise AuditTamperedError(p, log.verification)
        return log

    def refresh(self) -> AuditVerification:
        """Re-read and re-verify the file (with the anchor given to :meth:`open`)."""
        data, exists, problem = _read_log(self.path)
        v, chk, good = _verify_data(self.path, data, exists, problem, anchor=self._anchor, trusted=self._trusted)
        self.verification = v
        self._entries = [e for e in chk.entries]
        self._checked = (chk, good, hashlib.sha256(data[:good]).hexdigest()) if not chk.problems else None
        return v

    @property
    def entries(self) -> tuple[dict, ...]:
        return tuple(self._entries)

    @property
    def head(self) -> str:
        return self._entries[-1]["hash"] if self._entries else GENESIS

    @property
    def appendable(self) -> bool:
        """Whether :meth:`append` may write (see :attr:`AuditVerification.appendable`)."""
        return self.verification.appendable

    def _check_locked(self, data: bytes, own: tuple[str, bytes]):
        """Verify ``data`` (read under the lock), continuing from what was checked before when
        the file still starts with the same bytes."""
        trusted = None if self._trusted is None else _trusted_dict(self._trusted)
        cached = self._checked
        if cached is not None and len(data) >= cached[1] and hashlib.sha256(data[:cached[1]]).hexdigest() == cached[2]:
            chk = cached[0].clone()
            chk.trusted = dict(chk.trusted)
            chk.trusted[own[0]] = own[1]
            return _verify_data(self.path, data, True, None, checker=chk, start=cached[1])
        if trusted is None:
            early: list = []
            trusted = _load_trusted(None, early)
            if early:
                chk = _Checker({})
                chk.problems.extend(early)
                return _verify_data(self.path, data, True, None, checker=chk, start=len(data))
        trusted[own[0]] = own[1]
        return _verify_data(self.path, data, True, None, trusted=trusted)

    def append(self, action: str, params: Mapping | None = None) -> dict:
        """Append one signed entry (``time`` now, UTC, never before the previous entry's) and
        fsync it; returns the entry. A torn tail left by an interrupted append is removed
        first and an ``audit.recovered`` entry written before this one.

        Raises
        ------
        AuditTamperedError
            The log did not verify when opened, or another writer left it broken.
        AuditError
            ``params`` is not JSON, the key cannot be used, the log is a link, or the file
            cannot be written (then it is left as it was).
        """
        if not self.verification.appendable:
            raise AuditTamperedError(self.path, self.verification)
        if not isinstance(action, str) or not action:
            raise AuditError(f"{self.path}: an audit action must be a non-empty string, got {action!r}")
        try:
            params = json.loads(canonical_json(dict(params or {})))
        except (TypeError, ValueError) as exc:
            raise AuditError(f"{self.path}: parameters of {action!r} are not JSON values ({exc})") from None
        try:
            key = signing.load_or_create_key()
        except SigningError as exc:
            raise AuditError(f"{self.path}: cannot sign the entry: {exc}") from None
        raw = signing.public_key_bytes(key)
        own = (signing.fingerprint(raw), raw)
        key_b64 = signing.public_key_text(raw)
        problem = _location_problem(self.path)
        if problem is not None:
            raise AuditError(f"{self.path}: {problem}")
        new = not os.path.lexists(self.path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND | _NOFOLLOW | _CLOEXEC, 0o666)
        except OSError as exc:
            problem = _location_problem(self.path)
            why = problem or f"cannot open for appending ({exc.strerror or exc})"
            raise AuditError(f"{self.path}: {why}") from None
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise AuditError(f"{self.path}: the audit log is not a regular file; refused")
            with _Lock(fd):
                written = self._append_locked(fd, action, params, key, key_b64, own)
        except OSError as exc:
            raise AuditError(f"{self.path}: cannot append ({exc.strerror or exc})") from None
        finally:
            os.close(fd)
        if new:
            fsync_dir(self.path.parent)
        return written

    def _append_locked(self, fd: int, action: str, params: dict, key, key_b64: str, own) -> dict:
        data = _read_fd(fd)
        v, chk, good = self._check_locked(data, own)
        if not v.appendable:
            self.verification = v
            raise AuditTamperedError(self.path, v)
        torn = data[good:]
        t = _now()
        if chk.last_time is not None and t < chk.last_time:
            t = chk.last_time  # a clock set back: keep the log's time order
        records = []
        prev, n = chk.prev, chk.n
        todo = ([("audit.recovered", {"discarded_bytes": len(torn), "sha256": hashlib.sha256(torn).hexdigest()})]
                if torn else []) + [(action, params)]
        for a, prm in todo:
            entry = {"n": n, "time": _format_time(t), "action": a, "params": prm, "prev": prev, "key": key_b64}
            body = canonical_json(entry).encode("utf-8")
            entry["hash"] = hashlib.sha256(body).hexdigest()
            entry["sig"] = signing.sign(key, body)
            records.append(entry)
            prev, n = entry["hash"], n + 1
        buf = b"".join((canonical_json(e) + "\n").encode("utf-8") for e in records)
        try:
            if torn:
                os.ftruncate(fd, good)
            _write_all(fd, buf)
            os.fsync(fd)
        except OSError as exc:
            self._restore(fd, good, torn)
            raise AuditError(f"{self.path}: cannot append {action!r} ({exc.strerror or exc}); nothing of it is "
                             "kept: the log is cut back to its last complete record") from None
        for e in records:
            chk.feed(e)
        self._entries = list(chk.entries)
        self._checked = (chk, good + len(buf), hashlib.sha256(data[:good] + buf).hexdigest())
        self.verification = _result(self.path, chk, True, 0, [], None)
        return records[-1]

    def _restore(self, fd: int, good: int, torn: bytes) -> None:
        """Cut a failed write back to the length before the append; a torn tail that was there
        is written back (it fits: its space was just freed), or else left out (then the file
        ends at its last complete record)."""
        try:
            os.ftruncate(fd, good)
        except OSError:
            return
        if torn:
            try:
                _write_all(fd, torn)
            except OSError:
                try:
                    os.ftruncate(fd, good)
                except OSError:
                    pass
        try:
            os.fsync(fd)
        except OSError:
            pass


class AuditedHistory(RecordingHistory):
    """:class:`~sketchanim.storage.project.RecordingHistory` that also appends every edit to an
    audit log as ``timeline.<op>`` with the edit record's ``params`` (and ``label``).

    An edit that fails is not logged (it changed nothing); the log is written after the edit
    succeeded, before the call returns.
    """

    def __init__(self, log: AuditLog, timeline=None, *, limit: int = 500, on_change=None):
        self.audit = log
        self._n_logged = 0
        super().__init__(timeline, limit=limit, on_change=on_change)
        self._flush()

    def _flush(self) -> None:
        for e in self._log[self._n_logged:]:
            params = dict(e.get("params", {}))
            if "label" in e:
                params["label"] = e["label"]
            self.audit.append(f"timeline.{e['op']}", params)
        self._n_logged = len(self._log)

    def do(self, operation, *args, label=None, **kwargs):
        out = super().do(operation, *args, label=label, **kwargs)
        self._flush()
        return out

    def push(self, timeline, label="edit"):
        out = super().push(timeline, label)
        if not self._quiet:
            self._flush()
        return out

    def undo(self):
        out = super().undo()
        self._flush()
        return out

    def redo(self):
        out = super().redo()
        self._flush()
        return out

    def clear(self, timeline=None):
        super().clear(timeline)
        if hasattr(self, "audit"):
            self._flush()
