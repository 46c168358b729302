"""The sha256 of a file's bytes: the identity of imported motion, scene files and exports."""

from __future__ import annotations

import errno
import hashlib
import os
import stat

_BLOCK = 1 << 20


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a regular file's bytes, read in 1 MiB blocks (files may be gigabytes).

    Exactly the size the file reports when opened is read: a file that is not regular (a FIFO, a
    device) or that yields more bytes than it reports (``/proc`` files report 0 and never end)
    is refused, so that a hostile path can neither block nor run forever.

    Raises
    ------
    OSError
        The file cannot be read, is not a regular file, or changed size while it was read.
    """
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
                 | getattr(os, "O_BINARY", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, "not a regular file", str(path))
        h = hashlib.sha256()
        left = st.st_size
        while left > 0:
            block = os.read(fd, min(_BLOCK, left))
            if not block:
                raise OSError(errno.EIO, f"shorter than its size of {st.st_size} bytes (changed while read)", str(path))
            h.update(block)
            left -= len(block)
        if os.read(fd, 1):
            raise OSError(errno.EIO, f"holds more than its size of {st.st_size} bytes (a special or growing file)",
                          str(path))
        return h.hexdigest()
    finally:
        os.close(fd)
