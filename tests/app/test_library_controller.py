"""LibraryController without a window: where imports go, the background read that follows an
import (same library: new state applied; another: switched to), failures as one line, the CMU
download's exit code, and a read that ends after the window closed."""

from __future__ import annotations

import shutil

import pytest

pytest.importorskip("pytestqt")

from sketchanim.app import workers  # noqa: E402
from sketchanim.app.controllers.library_controller import LibraryController  # noqa: E402
from sketchanim.storage.library import DatabaseChoice, Library  # noqa: E402


def make(current, choice=None):
    audit: list = []
    ctl = LibraryController(lambda: current[0], choice, lambda a, p: audit.append((a, p)))
    seen: dict = {"errors": [], "messages": [], "switched": [], "reloaded": 0, "done": 0}
    ctl.error.connect(lambda m, d: seen["errors"].append(m))
    ctl.message.connect(lambda m, ms: seen["messages"].append(m))
    ctl.switched.connect(seen["switched"].append)
    ctl.reloaded.connect(lambda: seen.__setitem__("reloaded", seen["reloaded"] + 1))
    ctl.read_done.connect(lambda: seen.__setitem__("done", seen["done"] + 1))
    return ctl, seen, audit


def test_imports_go_to_the_users_library_never_the_starter(qtbot, mocap_db, tmp_path):
    lib = Library(mocap_db)
    try:
        ctl, _, _ = make([lib])
        assert ctl.import_target == lib.path  # no choice: the open library
        own = tmp_path / "own.sqlite"
        ctl.choice = DatabaseChoice(lib.path, True, True, own)
        assert ctl.import_target == own
    finally:
        lib.close()


def test_import_then_switch_to_the_new_user_library(qtbot, mocap_db, mocap, mocap_subset, tmp_path):
    lib = Library(mocap_db)
    own = tmp_path / "own.sqlite"
    ctl, seen, audit = make([lib], DatabaseChoice(lib.path, True, True, own))
    worker = ctl.start_import([str(mocap / mocap_subset[0])])
    with qtbot.waitSignal(ctl.switched, timeout=60000):
        pass
    assert worker.isFinished()
    (new,) = seen["switched"]
    try:
        assert new.path == own and new.n_clips == 1 and new is not lib
        assert ctl.choice.user_path == own and not ctl.choice.first_run and not ctl.is_loading
        assert ctl.last_import_message == "Imported 1 files" and seen["messages"][-1] == "Imported 1 files"
        assert audit == [("library.import", {"target": str(own), "imported": 1, "present": 0, "failed": 0,
                                             "cancelled": False})]
        assert seen["done"] == 1 and seen["errors"] == []
    finally:
        new.close()
        lib.close()


def test_the_same_library_is_read_again_in_place(qtbot, mocap_db):
    lib = Library(mocap_db)
    try:
        ctl, seen, _ = make([lib])
        old = lib.index
        with qtbot.waitSignal(ctl.reloaded, timeout=60000):
            ctl.switch_to_user_library()
            assert ctl.is_loading
            ctl.switch_to_user_library()  # asked again meanwhile: read once more after this one
        qtbot.waitUntil(lambda: seen["reloaded"] == 2 and not ctl.is_loading, timeout=60000)
        assert lib.index is not old and seen["switched"] == [] and seen["done"] == 2
    finally:
        lib.close()


def test_a_library_that_cannot_be_read_is_one_line(qtbot, mocap_db, tmp_path):
    lib = Library(mocap_db)
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"this is not a database" * 100)
    try:
        ctl, seen, _ = make([lib], DatabaseChoice(lib.path, False, False, bad))
        ctl.switch_to_user_library()
        qtbot.waitUntil(lambda: seen["done"] == 1, timeout=30000)
        (err,) = seen["errors"]
        assert err.startswith(f"Cannot open the library {bad}") and "\n" not in err and "Traceback" not in err
        assert seen["switched"] == [] and seen["reloaded"] == 0
    finally:
        lib.close()


def test_a_read_that_ends_after_shutdown_is_closed(qtbot, mocap_db, tmp_path, monkeypatch):
    lib = Library(mocap_db)
    closed = []
    real_close = Library.close
    monkeypatch.setattr(Library, "close", lambda self: closed.append(self.path) or real_close(self))
    try:
        ctl, seen, _ = make([lib])
        ctl.choice = DatabaseChoice(lib.path, False, False, tmp_path / "x.sqlite")
        shutil.copy(mocap_db, tmp_path / "x.sqlite")
        ctl.switch_to_user_library()
        ctl.shutdown()  # waits for the read; its library is not handed to anyone
        qtbot.wait(50)
        assert seen["switched"] == [] and tmp_path / "x.sqlite" in closed
        ctl.switch_to_user_library()  # closing: nothing starts
        assert not ctl.is_loading
    finally:
        lib.close()


def test_download_failure_names_the_exit_code_and_the_last_line(qtbot, mocap_db, monkeypatch):
    lib = Library(mocap_db)
    monkeypatch.setattr(workers.CommandWorker, "start",
                        lambda self: self.proc.start(workers.sys.executable,
                                                     ["-c", "import sys; print('mirror unreachable'); sys.exit(4)"]))
    try:
        ctl, seen, _ = make([lib])
        ctl.download_cmu()
        assert ctl.downloading
        ctl.download_cmu()
        assert seen["messages"][-1] == "The CMU download is already running"
        qtbot.waitUntil(lambda: len(seen["errors"]) > 0, timeout=30000)
        (err,) = seen["errors"]
        assert "exit code 4" in err and "mirror unreachable" in err and not ctl.downloading
    finally:
        lib.close()
