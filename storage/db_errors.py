"""The snapshot database's errors, each a :class:`DatabaseError` whose message names the file,
and the busy timeout of its writes."""

from __future__ import annotations

import sqlite3


class DatabaseError(Exception):
    """A database that cannot be used; the message names the file."""


class DatabaseNotFoundError(DatabaseError, FileNotFoundError):
    """No database file where one was expected (and ``create=False``)."""


class SchemaTooNewError(DatabaseError):
    """The file was written by a newer sketchanim than this one."""


class AlreadyPresentError(DatabaseError):
    """A source with this content hash is already in the database."""


class DatabaseLockedError(DatabaseError):
    """Another process held the database's write lock for longer than the busy timeout; the
    message names the file and what was not done (nothing of it was written)."""


class UnrecognisedDatabaseError(DatabaseError):
    """Not a file this program wrote: not SQLite, or a schema that holds objects sketchanim did
    not create (triggers, views, unknown tables or indexes) or lacks or redefines its own. Raised
    before anything in the file is changed; the message names the objects."""


class SchemaUpgradeError(DatabaseError):
    """An older schema, opened where no migration may run (a read-only command): the message
    says how to upgrade it (an import into that file)."""


class DatabaseContentError(DatabaseError):
    """A row or blob this program would not have written; the message names the file, the
    table, the row (clip id, setting key) and what is wrong with it."""


class StoredMotionError(DatabaseContentError):
    """A clip's stored motion (its ``clip_arrays`` rows) is malformed, or no longer hashes to
    the ``motion_sha256`` written when it was imported."""


#: Seconds a write waits for another process's write lock (SQLite's busy timeout).
BUSY_TIMEOUT_S = 30.0


def _is_busy(exc: BaseException) -> bool:
    """SQLITE_BUSY / SQLITE_LOCKED (any extended code), e.g. "database is locked"."""
    code = getattr(exc, "sqlite_errorcode", None)
    if code is not None:
        return code & 0xFF in (sqlite3.SQLITE_BUSY, sqlite3.SQLITE_LOCKED)
    return "locked" in str(exc) or "busy" in str(exc)
