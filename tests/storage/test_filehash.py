"""file_sha256 reads exactly the size a regular file reports: a FIFO, a device or a /proc file
named as a source or scene file neither blocks nor runs forever."""

from __future__ import annotations

import hashlib
import os
import time

import pytest

from sketchanim.storage.filehash import file_sha256


def test_a_regular_file_hashes_as_hashlib_does(tmp_path):
    p = tmp_path / "a.bin"
    data = os.urandom(3 * (1 << 20) + 17)
    p.write_bytes(data)
    assert file_sha256(p) == hashlib.sha256(data).hexdigest()
    (tmp_path / "empty").write_bytes(b"")
    assert file_sha256(tmp_path / "empty") == hashlib.sha256(b"").hexdigest()


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this platform")
def test_a_fifo_is_refused_at_once(tmp_path):
    fifo = tmp_path / "f.bvh"
    os.mkfifo(fifo)
    t = time.perf_counter()
    with pytest.raises(OSError, match="not a regular file"):
        file_sha256(fifo)
    assert time.perf_counter() - t < 1.0


@pytest.mark.parametrize("path", ["/dev/zero", "/proc/self/pagemap", "/proc/self/status"])
def test_special_files_are_refused_at_once(path):
    if not os.path.exists(path):
        pytest.skip(f"{path} does not exist here")
    t = time.perf_counter()
    with pytest.raises(OSError):
        file_sha256(path)
    assert time.perf_counter() - t < 1.0
