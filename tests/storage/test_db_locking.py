"""Writes under another process's write lock (storage/db.py).

Every write method of :class:`Database` starts ``BEGIN IMMEDIATE``: it waits (up to the busy
timeout) for a lock held by another process and then succeeds, instead of starting a deferred
transaction that reads and then fails "database is locked" at its first write (at once, or as
soon as the other process commits: its snapshot is stale). A lock held past the timeout gives a
:class:`DatabaseLockedError` naming the file, "locked by another process" and what was not
done, with the database unchanged. The lock holder is a second process (a ``python -c`` child).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from sketchanim.storage.db import SCHEMA_VERSION, Database, DatabaseError, DatabaseLockedError

from test_db import synthetic_clip  # noqa: E402  (rootdir-relative: tests/storage on sys.path)

_LOCKER = textwrap.dedent(
    """
    import sqlite3, sys, time
    con = sqlite3.connect(sys.argv[1], isolation_level=None)
    con.execute("BEGIN IMMEDIATE")
    con.execute("INSERT INTO settings (key, value) VALUES ('held_by_other', '1')")
    print("locked", flush=True)
    time.sleep(float(sys.argv[2]))
    con.execute("COMMIT")  # a commit: a reader's snapshot taken before it is now stale
    print("released", flush=True)
    sys.stdin.read()  # stay alive (with the connection open) until the test closes stdin
    """
)


class Locker:
    """A child process holding ``path``'s write lock for ``seconds``, then committing."""

    def __init__(self, path: Path, seconds: float):
        self.proc = subprocess.Popen([sys.executable, "-c", _LOCKER, str(path), str(seconds)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout.readline().strip() == "locked"

    def close(self):
        if self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def lib(tmp_path) -> Path:
    path = tmp_path / "lib.sqlite"
    with Database.open(path) as db:
        db.add_clip(synthetic_clip(n_frames=120, seed=1), sha256="a" * 64, library="starter")
        db.add_clip(synthetic_clip(n_frames=120, seed=2, source="synthetic/run.bvh"), sha256="b" * 64, library="user")
    return path


def _state(path: Path):
    with Database.open(path, create=False) as db:
        return (db.count("sources"), db.count("clips"), db.count("snapshots"), db.snapshot_thresholds(),
                sorted(db.settings()))


OPERATIONS = {  # name -> (call, what its error says was not done)
    "set_snapshot_thresholds": (lambda db: db.set_snapshot_thresholds(10.0, 30.0),
                                "the snapshot thresholds were not changed"),
    "remove_source": (lambda db: db.remove_source(db.sources()[0]["id"]), "was not removed"),
    "remove_library": (lambda db: db.remove_library("starter"), "the 'starter' library was not removed"),
    "set_setting": (lambda db: db.set_setting("ui", {"a": 1}), "setting 'ui' was not changed"),
    "add_clip": (lambda db: db.add_clip(synthetic_clip(n_frames=90, seed=3, source="s/jump.bvh"), sha256="c" * 64),
                 "the database is as it was before this file"),
}


@pytest.mark.parametrize("name", sorted(OPERATIONS))
def test_write_waits_for_a_lock_released_within_the_timeout(lib, name):
    call, _ = OPERATIONS[name]
    before = _state(lib)
    with Database.open(lib, create=False, timeout=20.0) as db:
        db.clips()  # this connection has read before: no snapshot may be kept open across the wait
        locker = Locker(lib, 1.0)
        try:
            t0 = time.monotonic()
            call(db)
            waited = time.monotonic() - t0
            assert locker.proc.stdout.readline().strip() == "released"
        finally:
            locker.close()
    assert 0.5 < waited < 15, waited  # it waited for the other process, then wrote
    after = _state(lib)
    assert "held_by_other" in after[4] and after != before  # both writes landed


@pytest.mark.parametrize("name", sorted(OPERATIONS))
def test_write_under_a_lock_held_past_the_timeout_fails_typed_and_changes_nothing(lib, name):
    call, not_done = OPERATIONS[name]
    before = _state(lib)
    locker = Locker(lib, 60.0)
    try:
        with Database.open(lib, create=False, timeout=0.6) as db:
            t0 = time.monotonic()
            with pytest.raises(DatabaseLockedError) as info:
                call(db)
            waited = time.monotonic() - t0
            # the connection is usable afterwards (no transaction left open)
            assert not db.db.conn.in_transaction and db.count("clips") == 2
    finally:
        locker.proc.kill()
        locker.proc.wait()
    msg = str(info.value)
    assert isinstance(info.value, DatabaseError)
    assert msg.startswith(f"{lib}: locked by another process") and "database is locked" in msg, msg
    assert not_done in msg, msg
    assert 0.4 < waited < 10, waited  # the busy timeout was waited, not skipped
    assert _state(lib) == before


def test_opening_an_old_schema_under_a_lock_fails_typed(tmp_path):
    path = tmp_path / "old.sqlite"
    with Database.open(path, max_version=SCHEMA_VERSION - 1):
        pass
    locker = Locker(path, 60.0)
    try:
        with pytest.raises(DatabaseLockedError, match=r"old\.sqlite: locked by another process .*not opened"):
            Database.open(path, create=False, timeout=0.5)
    finally:
        locker.proc.kill()
        locker.proc.wait()
    with Database.open(path, create=False) as db:  # the upgrade runs once the lock is gone
        assert db.schema_version == SCHEMA_VERSION


def test_readers_are_not_blocked_by_the_lock(lib):
    locker = Locker(lib, 60.0)
    try:
        with Database.open(lib, create=False, timeout=0.5) as db:
            t0 = time.monotonic()
            assert db.count("clips") == 2 and len(db.load_snapshots()) > 0 and db.snapshot_thresholds() == (15.0, 45.0)
            assert time.monotonic() - t0 < 0.4
    finally:
        locker.proc.kill()
        locker.proc.wait()
