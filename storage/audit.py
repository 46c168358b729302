"""The audit log of a project: every action, appended, each entry chained to the previous by hash.

The log is a JSON-lines file beside the project, ``<name>.sketchanim.audit.jsonl``. Each line is
one entry::

    {"n": 3, "time": "2026-12-13T17:40:02.123456Z", "action": "timeline.trim_start",
     "params": {...}, "prev": "<hash of entry 2>", "hash": "<sha256>"}

``hash`` is the sha256 (hex) of the entry's canonical JSON *without* ``hash`` (keys sorted, no
spaces, UTF-8, see :func:`canonical_json`), which includes ``prev``, the previous entry's hash
(64 zeros for entry 0). Editing any entry's fields changes its hash (and breaks the next
entry's ``prev``); deleting or reordering entries breaks ``n`` and the chain. Deleting the *last*
entries, or rewriting the whole file with fresh hashes, leaves a valid chain: against that, keep
an anchor (:func:`anchor`: the entry count and head hash) somewhere else (the project file,
the printed report) and pass it to :func:`verify`.

Appends take an exclusive lock on the file where the platform has one, re-read the head under
the lock (so two processes chain correctly), write one line and ``fsync`` it; a new log's folder
is fsynced too.

Public API::

    audit_path(project_path) -> Path
    AuditLog.open(path, *, create=True, strict=True) -> AuditLog
    AuditLog.append(action, params=None) -> dict          # the entry written
    AuditLog.entries -> tuple[dict], .verification, .head, .path
    verify(path, *, anchor=None) -> AuditVerification(ok, n_entries, first_bad_index, reason)
    read_entries(path) -> list[dict]
    anchor(path_or_log) -> {"entries": n, "head": hash}
    with_audit_anchor(project, log) -> Project           # settings["audit_anchor"] for the report
    canonical_json(obj) -> str, entry_hash(entry) -> str
    AuditedHistory(RecordingHistory)                      # logs every timeline edit
    AuditError, AuditTamperedError
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .jsonvalues import json_default
from .project import RecordingHistory

__all__ = [
    "AUDIT_SUFFIX",
    "GENESIS",
    "AuditError",
    "AuditTamperedError",
    "AuditVerification",
    "AuditLog",
    "AuditedHistory",
    "anchor",
    "audit_path",
    "canonical_json",
    "entry_hash",
    "read_entries",
    "verify",
    "with_audit_anchor",
]

AUDIT_SUFFIX = ".audit.jsonl"
GENESIS = "0" * 64
_FIELDS = ("n", "time", "action", "params", "prev", "hash")


class AuditError(Exception):
    """The audit log cannot be read or written (names the file)."""


class AuditTamperedError(AuditError):
    """The log does not verify; ``verification`` says where and why."""

    def __init__(self, path, verification: "AuditVerification"):
        self.path, self.verification = Path(path), verification
        super().__init__(f"{path}: audit log does not verify at entry {verification.first_bad_index}: "
                         f"{verification.reason}")


@dataclass(frozen=True)
class AuditVerification:
    """Result of :func:`verify`.

    Attributes
    ----------
    ok : bool
    n_entries : int
        Lines read (entries that parsed as JSON objects, valid or not).
    first_bad_index : int or None
        0-based index of the first entry that fails (``n_entries`` when the file is shorter
        than the anchor says); None when ``ok``.
    reason : str
        Why it fails; ``""`` when ``ok``.
    head : str
        Hash of the last entry (:data:`GENESIS` for an empty log).
    """

    ok: bool
    n_entries: int
    first_bad_index: int | None
    reason: str
    head: str = GENESIS

    def describe(self) -> str:
        if self.ok:
            return f"verified: {self.n_entries} entries, chain intact, head {self.head[:16]}…"
        return f"FAILED at entry {self.first_bad_index}: {self.reason}"


def canonical_json(obj: Any) -> str:
    """Keys sorted, no whitespace, non-ASCII kept, NaN refused: the text that is hashed."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False,
                      default=json_default)


def entry_hash(entry: Mapping) -> str:
    """sha256 (hex) of the canonical JSON of ``entry`` without its ``hash`` field."""
    body = {k: v for k, v in entry.items() if k != "hash"}
    return hashlib.sha256(canonical_json(body).encode("utf-8")).hexdigest()


def audit_path(project_path) -> Path:
    """``<name>.sketchanim.audit.jsonl`` beside the project file."""
    p = Path(project_path)
    return p.with_name(p.name + AUDIT_SUFFIX)


def _parse(path: Path) -> tuple[list, list[str]]:
    """Entries (dict, or an error string for a bad line) and the raw lines."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return [], []
    except OSError as exc:
        raise AuditError(f"{path}: cannot read ({exc.strerror or exc})") from None
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    out: list = []
    for k, raw in enumerate(lines):
        try:
            e = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            out.append(f"line {k + 1} is not a JSON entry ({exc})")
            continue
        out.append(e if isinstance(e, dict) else f"line {k + 1} is not a JSON object")
    return out, [r.decode("utf-8", "replace") for r in lines]


def read_entries(path) -> list[dict]:
    """Every entry of the log (unverified; a line that does not parse raises AuditError)."""
    entries, _ = _parse(Path(path))
    for e in entries:
        if isinstance(e, str):
            raise AuditError(f"{path}: {e}")
    return entries


def verify(path, *, anchor: Mapping | None = None) -> AuditVerification:
    """Check the hash chain of the log at ``path``.

    Parameters
    ----------
    path : path
        The ``.audit.jsonl`` file (a missing file is an empty log).
    anchor : {"entries": int, "head": str}, optional
        What an earlier :func:`anchor` said: the log must still hold that many entries with
        that hash at ``entries - 1`` (detects a truncated or rewritten log).

    Returns
    -------
    AuditVerification
    """
    p = Path(path)
    entries, _ = _parse(p)
    prev = GENESIS
    for i, e in enumerate(entries):
        def bad(reason: str) -> AuditVerification:
            return AuditVerification(False, len(entries), i, reason, prev)

        if isinstance(e, str):
            return bad(e)
        missing = [k for k in _FIELDS if k not in e]
        if missing:
            return bad(f"entry lacks {', '.join(missing)}")
        extra = [k for k in e if k not in _FIELDS]
        if extra:
            return bad(f"entry has unexpected fields {', '.join(sorted(extra))}")
        if e["n"] != i:
            return bad(f"entry numbered {e['n']!r} at position {i} (entries deleted or reordered)")
        if e["prev"] != prev:
            return bad("its 'prev' is not the hash of the entry before it (an entry was changed, deleted or moved)")
        try:
            h = entry_hash(e)
        except (TypeError, ValueError) as exc:
            return bad(f"cannot be hashed ({exc})")
        if e["hash"] != h:
            return bad(f"its content does not match its hash (stored {str(e['hash'])[:16]}…, computed {h[:16]}…): "
                       "the entry was edited")
        prev = h
    if anchor is not None:
        n = int(anchor.get("entries", 0))
        head = anchor.get("head")
        if len(entries) < n:
            return AuditVerification(False, len(entries), len(entries),
                                     f"the log holds {len(entries)} entries but {n} were recorded (entries removed "
                                     "from the end)", prev)
        if n > 0 and head is not None and entries[n - 1].get("hash") != head:
            return AuditVerification(False, len(entries), n - 1,
                                     "the entry the anchor names has another hash (the log was rewritten)", prev)
    return AuditVerification(True, len(entries), None, "", prev)


def anchor(log) -> dict:
    """``{"entries": n, "head": hash}`` of a log (an :class:`AuditLog` or a path), to keep elsewhere."""
    if isinstance(log, AuditLog):
        return {"entries": len(log.entries), "head": log.head}
    v = verify(log)
    return {"entries": v.n_entries, "head": v.head}


def with_audit_anchor(project, log):
    """A copy of ``project`` whose ``settings["audit_anchor"]`` is :func:`anchor` of ``log``: save
    it with the project so that the report detects entries removed from the log's end."""
    from dataclasses import replace

    settings = dict(project.settings)
    settings["audit_anchor"] = anchor(log)
    return replace(project, settings=settings)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class _Lock:
    """Exclusive lock on an open file (fcntl or msvcrt; none elsewhere)."""

    def __init__(self, fh):
        self.fh = fh

    def __enter__(self):
        try:
            import fcntl

            fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX)
            self._unlock = lambda: fcntl.flock(self.fh.fileno(), fcntl.LOCK_UN)
        except ImportError:  # pragma: no cover - Windows
            try:
                import msvcrt

                self.fh.seek(0)
                msvcrt.locking(self.fh.fileno(), msvcrt.LK_LOCK, 1)
                self._unlock = lambda: (self.fh.seek(0), msvcrt.locking(self.fh.fileno(), msvcrt.LK_UNLCK, 1))
            except (ImportError, OSError):
                self._unlock = lambda: None
        return self

    def __exit__(self, *exc):
        self._unlock()


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return  # Windows cannot open folders; its metadata is journaled by NTFS
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class AuditLog:
    """An open audit log (see the module docstring). Use :meth:`open`."""

    def __init__(self, path: Path, entries: list[dict], verification: AuditVerification):
        self.path = Path(path)
        self._entries = list(entries)
        self.verification = verification

    @classmethod
    def open(cls, path, *, create: bool = True, strict: bool = True, anchor: Mapping | None = None) -> "AuditLog":
        """Open (and verify) the log at ``path``.

        Parameters
        ----------
        path : path
            The ``.audit.jsonl`` file (see :func:`audit_path`).
        create : bool
            A missing file is an empty log (created on the first append); else AuditError.
        strict : bool
            Raise :class:`AuditTamperedError` when the log does not verify; with False the log
            opens for reading (``verification`` says what is wrong) and refuses appends.
        anchor : mapping, optional
            See :func:`verify`.
        """
        p = Path(path)
        if not p.exists() and not create:
            raise AuditError(f"{p}: no audit log")
        v = verify(p, anchor=anchor)
        if not v.ok and strict:
            raise AuditTamperedError(p, v)
        entries, _ = _parse(p)
        return cls(p, [e for e in entries if isinstance(e, dict)], v)

    @property
    def entries(self) -> tuple[dict, ...]:
        return tuple(self._entries)

    @property
    def head(self) -> str:
        return self._entries[-1]["hash"] if self._entries else GENESIS

    def append(self, action: str, params: Mapping | None = None) -> dict:
        """Append one entry (``time`` now, UTC) and fsync it; returns the entry.

        Raises
        ------
        AuditTamperedError
            The log did not verify when opened, or another writer left it broken.
        AuditError
            ``params`` is not JSON, or the file cannot be written.
        """
        if not self.verification.ok:
            raise AuditTamperedError(self.path, self.verification)
        if not isinstance(action, str) or not action:
            raise AuditError(f"{self.path}: an audit action must be a non-empty string, got {action!r}")
        try:
            params = json.loads(canonical_json(dict(params or {})))
        except (TypeError, ValueError) as exc:
            raise AuditError(f"{self.path}: parameters of {action!r} are not JSON values ({exc})") from None
        new = not self.path.exists()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "a+b") as fh, _Lock(fh):
                # Another process may have appended since we read: chain on the file's head.
                v = verify(self.path)
                if not v.ok:
                    self.verification = v
                    raise AuditTamperedError(self.path, v)
                if v.n_entries != len(self._entries):
                    self._entries = [e for e in _parse(self.path)[0] if isinstance(e, dict)]
                entry = {"n": v.n_entries, "time": _now(), "action": action, "params": params, "prev": v.head}
                entry["hash"] = entry_hash(entry)
                fh.seek(0, os.SEEK_END)
                fh.write((canonical_json(entry) + "\n").encode("utf-8"))
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise AuditError(f"{self.path}: cannot append ({exc.strerror or exc})") from None
        if new:
            _fsync_dir(self.path.parent)
        self._entries.append(entry)
        self.verification = AuditVerification(True, len(self._entries), None, "", entry["hash"])
        return entry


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
