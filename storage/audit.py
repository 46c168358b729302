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
  the project file's bytes now (:func:`save_project_logged` writes it on every save).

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
"""

from __future__ import annotations

import base64
import binascii
import datetime as _dt
import errno
import hashlib
import json
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .atomic import fsync_dir
from . import signing
from .jsonvalues import json_default
from .project import RecordingHistory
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

AUDIT_SUFFIX = ".audit.jsonl"
GENESIS = "0" * 64
STATUSES = ("verified", "unsigned", "failed", "absent")
_REQUIRED = ("n", "time", "action", "params", "prev", "hash")
_SIGNATURE = ("key", "sig")
_NOT_HASHED = ("hash", "sig")
#: Largest log read (bytes): a log of a long investigation is a few MB; past this it is refused
#: rather than read into memory.
MAX_LOG_BYTES = 256 * 1024 * 1024
#: Longest entry line (bytes): entries hold a few parameters; a longer line is not parsed.
MAX_ENTRY_BYTES = 1024 * 1024
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)


class AuditError(Exception):
    """The audit log cannot be read or written (names the file)."""


class AuditTamperedError(AuditError):
    """The log does not verify (or cannot be trusted to append to); ``verification`` says where and why."""

    def __init__(self, path, verification: "AuditVerification"):
        self.path, self.verification = Path(path), verification
        where = f" at entry {verification.first_bad_index}" if verification.first_bad_index is not None else ""
        super().__init__(f"{path}: audit log does not verify{where}: {verification.reason}")


@dataclass(frozen=True)
class AuditVerification:
    """Result of :func:`verify`.

    Attributes
    ----------
    ok : bool
        True exactly when ``status == "verified"``.
    n_entries : int
        Complete lines read (entries that parsed or not; a torn tail is not counted).
    first_bad_index : int or None
        0-based index of the first entry that fails (``n_entries`` when the file is shorter
        than the anchor says); None when nothing failed or the failure is not an entry's.
    reason : str
        Why the first problem fails (without the file name); ``""`` when none.
    head : str
        Hash of the last entry that chained (:data:`GENESIS` for an empty log).
    status : str
        ``"verified"`` (chain intact, every entry after the legacy prefix signed by a trusted
        key, anchor and project content hold), ``"unsigned"`` (intact, but no entry is signed),
        ``"failed"`` (``problems`` says why) or ``"absent"`` (no log, or no entry in it).
    signers : tuple of str
        Fingerprints (:func:`~.signing.fingerprint`) of the keys with a valid signature on some
        entry, in order of first appearance (trusted or not: ``problems`` names the untrusted).
    problems : tuple of str
        One line per problem, each naming the file and the entry (empty unless ``"failed"``).
    warnings : tuple of str
        What holds but a reader should know (a torn final record, a legacy unsigned prefix).
    torn_tail_bytes : int
        Length of a torn final record (an interrupted append), ignored; 0 when none.
    project_ok : bool or None
        With ``project_path``: whether the project file's sha256 is the one its last
        ``project.save`` entry records; None when not checked or not checkable.
    path : str
        The log checked.
    unsigned_entries : int
        Entries without a signature (a legacy prefix in a log that verifies).
    last_save : dict or None
        ``params`` of the last ``project.save`` entry among those checked (its ``sha256`` and,
        when the project's database could be read at the save, its ``clips``); None when none.
    """

    ok: bool
    n_entries: int
    first_bad_index: int | None
    reason: str
    head: str = GENESIS
    status: str = "failed"
    signers: tuple = ()
    problems: tuple = ()
    warnings: tuple = ()
    torn_tail_bytes: int = 0
    project_ok: bool | None = None
    path: str = ""
    unsigned_entries: int = 0
    last_save: dict | None = None

    @property
    def appendable(self) -> bool:
        """Whether the log may be appended to: nothing failed (an unsigned or absent log may:
        the signed entries written after it cover it)."""
        return self.status != "failed"

    def describe(self) -> str:
        """One line: the status first; ``verified`` appears only when the status is."""
        if self.status == "verified":
            text = (f"verified: {self.n_entries} entries, chain intact, signed by {', '.join(self.signers)}, "
                    f"head {self.head[:16]}…")
            if self.unsigned_entries:
                text += f" ({self.unsigned_entries} earlier unsigned entries covered by the signed chain)"
        elif self.status == "unsigned":
            text = (f"UNSIGNED: {self.n_entries} entries, chain intact, but no entry is signed (a log written "
                    "before signing): who wrote it cannot be established")
        elif self.status == "absent":
            text = "ABSENT: no audit entries" + (f" at {self.path}" if self.path else "")
        else:
            where = f" at entry {self.first_bad_index}" if self.first_bad_index is not None else ""
            text = f"FAILED{where}: {self.reason}"
            if len(self.problems) > 1:
                text += f" (and {len(self.problems) - 1} more problems)"
        if self.torn_tail_bytes:
            text += f"; a torn final record of {self.torn_tail_bytes} bytes ignored"
        return text


def canonical_json(obj: Any) -> str:
    """Keys sorted, no whitespace, non-ASCII kept, NaN refused: the text that is hashed."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False,
                      default=json_default)


def entry_body(entry: Mapping) -> dict:
    """``entry`` without ``hash`` and ``sig``: what is hashed and signed."""
    return {k: v for k, v in entry.items() if k not in _NOT_HASHED}


def entry_hash(entry: Mapping) -> str:
    """sha256 (hex) of the canonical JSON of ``entry`` without its ``hash`` and ``sig`` fields."""
    return hashlib.sha256(canonical_json(entry_body(entry)).encode("utf-8")).hexdigest()


def audit_path(project_path) -> Path:
    """``<name>.sketchanim.audit.jsonl`` beside the project file."""
    p = Path(project_path)
    return p.with_name(p.name + AUDIT_SUFFIX)


# -- reading -------------------------------------------------------------------------------------

def _location_problem(p: Path) -> str | None:
    """Why the log at ``p`` must not be used (a link, not a regular file, resolving outside its
    folder), or None. Without the file name."""
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        return f"cannot be examined ({exc.strerror or exc})"
    if st is not None and stat.S_ISLNK(st.st_mode):
        target = Path(os.path.realpath(p))
        inside = target.parent == p.parent.resolve()
        return (f"the audit log is a symbolic link to {target} ({'inside' if inside else 'outside'} the project "
                "folder); refused: a log is never followed through a link")
    if st is not None and not stat.S_ISREG(st.st_mode):
        return "the audit log is not a regular file; refused"
    try:
        resolved, folder = p.resolve(), p.parent.resolve()
    except (OSError, RuntimeError) as exc:  # a link loop in the folders above
        return f"its folder cannot be resolved ({exc})"
    if resolved.parent != folder:
        return f"the audit log resolves to {resolved}, outside its folder {folder}; refused"
    return None


def _read_fd(fd: int) -> bytes:
    os.lseek(fd, 0, os.SEEK_SET)
    chunks = []
    while True:
        b = os.read(fd, 1 << 20)
        if not b:
            return b"".join(chunks)
        chunks.append(b)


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


def _split(data: bytes, first_line: int = 0) -> tuple[list, int]:
    """The complete lines of ``data`` as entries (a dict, or a string saying why the line is not
    one) and the length of the torn tail (bytes after the last newline; or else a final line
    that does not parse, with its newline)."""
    end = data.rfind(b"\n") + 1
    lines = data[:end].split(b"\n")[:-1] if end else []
    torn = len(data) - end
    out: list = []
    for k, raw in enumerate(lines):
        if len(raw) > MAX_ENTRY_BYTES:
            out.append(f"line {first_line + k + 1} is {len(raw):,} bytes long, more than the {MAX_ENTRY_BYTES:,} an "
                       "entry may hold")
            continue
        try:
            e = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            out.append(f"line {first_line + k + 1} is not a JSON entry ({exc})")
            continue
        except RecursionError:
            out.append(f"line {first_line + k + 1} is nested too deeply")
            continue
        out.append(e if isinstance(e, dict) else f"line {first_line + k + 1} is not a JSON object")
    if not torn and out and isinstance(out[-1], str):
        torn = len(lines[-1]) + 1
        out.pop()
    return out, torn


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


# -- verifying -----------------------------------------------------------------------------------

def _parse_time(value) -> _dt.datetime | None:
    if not isinstance(value, str) or not value.endswith("Z"):
        return None
    try:
        t = _dt.datetime.fromisoformat(value[:-1] + "+00:00")
    except ValueError:
        return None
    return t


def _format_time(t: _dt.datetime) -> str:
    return t.astimezone(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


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
    from dataclasses import replace

    settings = dict(project.settings)
    settings["audit_anchor"] = anchor(log)
    return replace(project, settings=settings)


def save_project_logged(path, project, log: "AuditLog | None" = None) -> tuple[Path, dict]:
    """Save ``project`` to ``path`` and append ``project.save`` to its audit log.

    The project is written atomically by :func:`~sketchanim.storage.project.save_project` with
    ``settings["audit_anchor"]`` naming the log as it is *before* the save entry (so the signed
    save entry, whose ``params.sha256`` is the sha256 of the bytes written, covers the anchor
    and every entry before it); then ``{"sha256": ..., "path": <file name>, "clips": {...}}`` is
    appended, ``clips`` being what the project's database holds for each clip its blocks use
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
    from .project import save_project

    p = Path(path)
    log = log if log is not None else AuditLog.open(audit_path(p))
    if Path(log.path).absolute() != audit_path(p).absolute():
        raise AuditError(f"{log.path}: not the audit log of {p} (expected {audit_path(p)})")
    if not log.appendable or not log.refresh().appendable:
        raise AuditTamperedError(log.path, log.verification)
    from .verify import project_clip_identities

    clips = project_clip_identities(project)
    saved = save_project(p, with_audit_anchor(project, log))
    try:
        digest = hashlib.sha256(Path(saved).read_bytes()).hexdigest()
    except OSError as exc:
        raise AuditError(f"{saved}: saved, but cannot be read back to log it ({exc.strerror or exc})") from None
    params = {"sha256": digest, "path": Path(saved).name}
    if clips is not None:
        params["clips"] = clips
    entry = log.append("project.save", params)
    return Path(saved), entry


# -- writing -------------------------------------------------------------------------------------

def _now() -> _dt.datetime:
    return _dt.datetime.now(_dt.timezone.utc)


class _Lock:
    """Exclusive lock on an open file descriptor (fcntl or msvcrt; none elsewhere)."""

    def __init__(self, fd: int):
        self.fd = fd

    def __enter__(self):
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
