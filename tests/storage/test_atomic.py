"""Atomic writes keep the previous file on failure and give files ordinary permissions."""

import os
import stat

import pytest

from sketchanim.storage.atomic import atomic_write_bytes, atomic_write_text


def test_new_file_gets_umask_mode_and_existing_keeps_its_own(tmp_path):
    old = os.umask(0o022)
    try:
        p = atomic_write_text(tmp_path / "a.txt", "hello")
        assert stat.S_IMODE(p.stat().st_mode) == 0o644
        os.chmod(p, 0o600)
        atomic_write_text(p, "again")
        assert stat.S_IMODE(p.stat().st_mode) == 0o600
        assert p.read_text() == "again"
    finally:
        os.umask(old)


def test_failure_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "b.bin"
    atomic_write_bytes(p, b"old")

    with pytest.raises(TypeError):
        atomic_write_bytes(p, object())  # not bytes: fails while writing
    assert p.read_bytes() == b"old"
    assert [f.name for f in tmp_path.iterdir()] == ["b.bin"]
