"""Crash-safe file writes: a temporary file in the target's folder, fsync, ``os.replace``, fsync dir.

A reader (or a process started after a crash) sees either the old file or the new one, never a
half-written mix: ``os.replace`` is atomic on POSIX and Windows when source and target are on
the same file system, which a temporary file in the same folder guarantees.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def fsync_dir(folder: Path) -> None:
    """fsync the folder ``folder``: makes a rename or a new file in it durable where the platform
    allows it (Windows cannot open folders: a no-op there)."""
    # Makes the rename itself durable where the platform allows it (not on Windows).
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def target_mode(p: Path) -> int:
    """The mode the file should get: an existing file's own, else 0o666 less the umask.

    ``mkstemp`` creates 0600 files; an exported animation or a project must be readable the
    way any other file the user saves is.
    """
    try:
        return p.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and durably; returns the path.

    The temporary file (``.<name>.<random>.tmp`` beside the target) is removed when anything
    fails, and the target is then left as it was.
    """
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, target_mode(p))
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    fsync_dir(folder)
    return p


def atomic_write_text(path, text: str) -> Path:
    """:func:`atomic_write_bytes` of ``text`` as UTF-8 with ``\\n`` line ends."""
    return atomic_write_bytes(path, text.encode("utf-8"))
