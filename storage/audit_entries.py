"""The audit log's entries: their canonical JSON and hash chain, the log's path and the checks
of where it lies, splitting its bytes into entries, the errors and the verification result."""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .jsonvalues import json_default

AUDIT_SUFFIX = ".audit.jsonl"
GENESIS = "0" * 64
STATUSES = ("verified", "unsigned", "failed", "absent")
_REQUIRED = ("n", "time", "action", "params", "prev", "hash")
_SIGNATURE = ("key", "sig")
_NOT_HASHED = ("hash", "sig")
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
        ``params`` of the last ``project.save`` entry among those checked (its ``sha256``, its
        ``database_sha256``: the content identity of the project's database at the save, None
        when it could not be read, absent in a save written before saves recorded it, and, when
        the project's database could be read at the save, its ``clips``); None when none.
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


# -- entry times ---------------------------------------------------------------------------------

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
