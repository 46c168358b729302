"""Faults: disk full (during an import and during a BVH write), kill -9 during a BVH write,
and a database that is corrupt, truncated, damaged, locked by another process, from a newer
schema or read-only. Each ends with the previous state intact and, on the command line, a
one-line message and exit status 1, never a traceback.

kill -9 during an import is tests/test_cli_import.py::test_kill_9_mid_import_then_rerun_finishes.
Disk full uses a small tmpfs where this process may mount one (root in CI containers), else a
file-size limit (RLIMIT_FSIZE) in the child process.
"""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.skeleton import Motion, Skeleton
from sketchanim.storage.bvh import read_bvh, write_bvh
from sketchanim.storage.db import SCHEMA_VERSION

SMALL = "bvh-other/fairmotion/pfnn_hierarchy.bvh"  # 60 frames: imports in a fraction of a second
BIG = "cmu-iclone/001_01.bvh"  # ~270 KB of database


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def cli(*args, timeout=180, preexec_fn=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sketchanim", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=preexec_fn,
        env=dict(os.environ, SKETCHANIM_DB="/nonexistent/never-used.sqlite"),
    )


def clean_failure(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode == 1, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    for n in needles:
        assert n in proc.stderr, (n, proc.stderr)


def counts(db: Path) -> tuple:
    con = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True)
    try:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        return tuple(con.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in ("sources", "clips", "snapshots"))
    finally:
        con.close()


def try_mount(folder: Path, size: str) -> bool:
    folder.mkdir(parents=True, exist_ok=True)
    if not shutil.which("mount"):
        return False
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True)
    return proc.returncode == 0


def umount(folder: Path) -> None:
    subprocess.run(["umount", "-l", str(folder)], capture_output=True)


@pytest.fixture
def mounts():
    done: list[Path] = []
    yield done
    for m in reversed(done):
        umount(m)


@pytest.fixture(scope="module")
def one_clip_db(mocap, tmp_path_factory) -> Path:
    """A database holding one imported clip (SMALL)."""
    folder = tmp_path_factory.mktemp("db")
    db = folder / "one.sqlite"
    proc = cli("import", mocap / SMALL, "--db", db, "--no-progress", "-j", "1")
    assert proc.returncode == 0, proc.stderr
    con = sqlite3.connect(db)
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")  # everything in the main file, for copying
    con.close()
    return db


def _fsize_limit(limit: int):
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


# ------------------------------------------------------------------------------ disk full


@pytest.mark.parametrize("how", ["tmpfs", "rlimit"])
def test_disk_full_during_import_keeps_what_was_committed(mocap, one_clip_db, tmp_path, mounts, how):
    folder = tmp_path / "small"
    preexec = None
    if how == "tmpfs":
        if not try_mount(folder, "160k"):
            pytest.skip("cannot mount a tmpfs here (not root?); the rlimit variant covers it")
        mounts.append(folder)
    else:
        folder.mkdir()
        preexec = _fsize_limit(150_000)
    db = folder / "db.sqlite"
    shutil.copyfile(one_clip_db, db)
    before = counts(db)
    proc = cli("import", mocap / BIG, "--db", db, "--no-progress", "-j", "1", preexec_fn=preexec)
    clean_failure(proc, str(db), "cannot write", "full")
    assert counts(db) == before == (1, 1, before[2])
    info = cli("info", "--db", db, "--json")
    assert info.returncode == 0 and '"clips": 1' in info.stdout, info.stderr


def _motion(n_frames: int, n_joints: int = 30) -> tuple[Skeleton, Motion]:
    rng = np.random.default_rng(0)
    sk = Skeleton(tuple(f"j{i}" for i in range(n_joints)), np.arange(-1, n_joints - 1), rng.normal(size=(n_joints, 3)))
    rot = quat.from_euler(rng.uniform(-90, 90, size=(n_frames, n_joints, 3)), "ZYX")
    return sk, Motion(sk, rot, rng.normal(size=(n_frames, 3)), 30.0)


@pytest.mark.parametrize("how", ["tmpfs", "rlimit"])
def test_disk_full_during_write_bvh_keeps_the_previous_file(tmp_path, mounts, how):
    folder = tmp_path / "out"
    if how == "tmpfs":
        if not try_mount(folder, "1m"):
            pytest.skip("cannot mount a tmpfs here (not root?); the rlimit variant covers it")
        mounts.append(folder)
    else:
        folder.mkdir()
    target = folder / "take.bvh"
    sk, small = _motion(10)
    write_bvh(target, sk, small)
    before = sha(target)
    # About 3 MB of text: more than the tmpfs holds, more than the file-size limit allows.
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_hardening_faults import _motion
        from sketchanim.storage.bvh import write_bvh
        sk, big = _motion(5000)
        try:
            write_bvh({str(target)!r}, sk, big)
        except OSError as exc:
            print("refused", exc.errno)
            raise SystemExit(3)
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
        preexec_fn=_fsize_limit(400_000) if how == "rlimit" else None,
    )
    assert proc.returncode == 3, (proc.stdout, proc.stderr)
    assert sha(target) == before
    assert read_bvh(target).n_frames == 10
    assert sorted(p.name for p in folder.iterdir()) == ["take.bvh"]  # no temporary file left


def test_kill_9_during_write_bvh_leaves_a_whole_file(tmp_path):
    target = tmp_path / "take.bvh"
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_hardening_faults import _motion
        from sketchanim.storage.bvh import write_bvh
        sk, small = _motion(10)
        write_bvh({str(target)!r}, sk, small)
        print("ready", flush=True)
        sk, big = _motion(20000)
        while True:
            write_bvh({str(target)!r}, sk, big)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(2.0)  # mid-way through formatting or writing a big version
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    doc = read_bvh(target)  # the small version or a complete big one, never a torn file
    assert doc.n_frames in (10, 20000)
    assert np.isfinite(doc.values).all()


# ------------------------------------------------------------------------------ damaged databases


def test_garbage_and_truncated_databases_are_refused_clearly(one_clip_db, tmp_path, mocap):
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(os.urandom(50_000))
    truncated = tmp_path / "truncated.sqlite"
    data = one_clip_db.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    header_only = tmp_path / "header.sqlite"
    header_only.write_bytes(data[:100])
    damaged = tmp_path / "damaged.sqlite"
    damaged.write_bytes(data[:8192] + b"\xde\xad" * 2048 + data[8192 + 4096 :])
    for db in (garbage, truncated, header_only, damaged):
        before = sha(db)
        clean_failure(cli("info", "--db", db), db.name)
        clean_failure(cli("import", mocap / SMALL, "--db", db, "--no-progress", "-j", "1"), db.name)
        assert sha(db) == before, db.name


def test_newer_schema_is_refused_and_left_alone(one_clip_db, tmp_path, mocap):
    db = tmp_path / "newer.sqlite"
    shutil.copyfile(one_clip_db, db)
    con = sqlite3.connect(db)
    con.execute("INSERT INTO schema_version (version, applied_at) VALUES (?, 'future')", [SCHEMA_VERSION + 1])
    con.commit()
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    con.close()
    before = sha(db)
    clean_failure(cli("info", "--db", db), "newer.sqlite", f"version {SCHEMA_VERSION + 1} is newer", "upgrade")
    clean_failure(cli("import", mocap / BIG, "--db", db, "--no-progress", "-j", "1"), "is newer")
    assert sha(db) == before


_LOCKER = textwrap.dedent(
    """
    import sqlite3, sys, time
    con = sqlite3.connect(sys.argv[1], isolation_level=None)
    con.execute("BEGIN EXCLUSIVE")
    con.execute("INSERT INTO settings (key, value) VALUES ('locked', '1')")
    print("locked", flush=True)
    time.sleep(float(sys.argv[2]))
    con.execute("ROLLBACK")
    """
)


def _lock(db: Path, seconds: float) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", _LOCKER, str(db), str(seconds)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_briefly_locked_database_is_waited_for(one_clip_db, tmp_path, mocap):
    db = tmp_path / "busy.sqlite"
    shutil.copyfile(one_clip_db, db)
    locker = _lock(db, 8.0)  # still held when the clip is ready to be written
    try:
        proc = cli("import", mocap / BIG, "--db", db, "--no-progress", "-j", "1")
        assert locker.poll() is not None, "the import finished while the lock was held"
    finally:
        locker.wait(timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert counts(db)[:2] == (2, 2)


def test_a_database_locked_throughout_fails_clearly_after_a_bounded_wait(one_clip_db, tmp_path, mocap):
    db = tmp_path / "locked.sqlite"
    shutil.copyfile(one_clip_db, db)
    locker = _lock(db, 120.0)
    try:
        t0 = time.monotonic()
        proc = cli("import", mocap / BIG, "--db", db, "--no-progress", "-j", "1", timeout=150)
        waited = time.monotonic() - t0
        info = cli("info", "--db", db, "--json")  # readers are not blocked by the writer (WAL)
    finally:
        locker.kill()
        locker.wait(timeout=30)
    clean_failure(proc, "locked.sqlite", "database is locked")
    # It waited for the lock (SQLite's busy timeout, 30 s), then gave up: bounded.
    assert 20 < waited < 120, waited
    assert info.returncode == 0 and '"clips": 1' in info.stdout, info.stderr
    assert counts(db)[:2] == (1, 1)


@pytest.mark.parametrize("how", ["read-only mount", "chmod"])
def test_read_only_database_opens_for_reading_and_import_fails_clearly(one_clip_db, tmp_path, mocap, mounts, how):
    folder = tmp_path / "ro"
    if how == "read-only mount":
        if not try_mount(folder, "2m"):
            pytest.skip("cannot mount a tmpfs here (not root?)")
        mounts.append(folder)
        shutil.copyfile(one_clip_db, folder / "lib.sqlite")
        assert subprocess.run(["mount", "-o", "remount,ro", str(folder)]).returncode == 0
    else:
        if os.geteuid() == 0:
            pytest.skip("root ignores file modes; the read-only mount covers it")
        folder.mkdir()
        shutil.copyfile(one_clip_db, folder / "lib.sqlite")
        os.chmod(folder / "lib.sqlite", 0o444)
        os.chmod(folder, 0o555)
    db = folder / "lib.sqlite"
    before = sha(db)
    try:
        info = cli("info", "--db", db, "--json")
        assert info.returncode == 0 and '"clips": 1' in info.stdout, info.stderr
        clean_failure(cli("import", mocap / BIG, "--db", db, "--no-progress", "-j", "1"), "lib.sqlite", "readonly")
        assert sha(db) == before
    finally:
        if how == "chmod":
            os.chmod(folder, 0o755)
