"""Help menu: Getting started, Keyboard shortcuts (read from the window's own QActions), Open
data folder, Show log file, and About stating the version and crediting CMU only when the
loaded library holds CMU-licensed sources. Nothing modal: every box is shown, read and closed."""

from __future__ import annotations

from pathlib import Path

import pytest
from _window import show_window
from PyQt6.QtCore import QSettings
from PyQt6.QtGui import QAction, QDesktopServices, QKeySequence
from PyQt6.QtWidgets import QDialog, QMessageBox
from sketchanim.app.window_dialogs import (
    CANVAS_KEYS,
    CMU_ACK,
    about_text,
    shortcut_rows,
)

from sketchanim import __version__


@pytest.fixture
def settings(tmp_path):
    return QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)


@pytest.fixture
def opened(monkeypatch):
    """URLs the desktop was asked to open (none really is)."""
    urls = []
    monkeypatch.setattr(QDesktopServices, "openUrl", staticmethod(lambda url: urls.append(url) or True))
    return urls


def _window(qtbot, library, settings):
    from sketchanim.app.main_window import MainWindow

    w = show_window(qtbot, MainWindow(library, settings=settings))
    return w


@pytest.fixture
def starter_window(qtbot, data_dir, settings, tmp_path):
    from sketchanim.storage.library import Library, build_starter_database

    w = _window(qtbot, Library(build_starter_database(tmp_path / "starter.sqlite"), is_starter=True), settings)
    yield w
    w.close()


@pytest.fixture
def cmu_window(qtbot, mocap_db, data_dir, settings):
    from sketchanim.storage.library import Library

    w = _window(qtbot, Library(mocap_db), settings)
    yield w
    w.close()


def _help_menu(w):
    (menu,) = [a.menu() for a in w.menuBar().actions() if a.text() == "&Help"]
    return menu


def _shown(w, kind):
    boxes = [b for b in w.findChildren(kind) if b.isVisible()]
    assert len(boxes) == 1, boxes
    return boxes[0]


def test_the_help_menu_holds_the_guide_the_keys_the_folders_and_about(starter_window):
    texts = [a.text() for a in _help_menu(starter_window).actions() if not a.isSeparator()]
    assert texts == ["&Getting started", "&Keyboard shortcuts", "Open &data folder", "Show &log file",
                     "&About sketchanim"]


def test_about_on_the_starter_library_credits_no_cmu_and_states_the_version(starter_window, qtbot):
    starter_window.act_about.trigger()
    box = _shown(starter_window, QMessageBox)
    text = box.text()
    assert text.startswith(f"sketchanim {__version__}\n")
    assert "Starter library (bundled):" in text and "keyframed by hand in the sketchanim project" in text
    assert "cmu" not in text.lower() and CMU_ACK not in text
    assert str(starter_window.library.path) in text
    box.close()


def test_about_on_a_cmu_library_credits_cmu_and_names_the_licence(cmu_window):
    cmu_window.act_about.trigger()
    box = _shown(cmu_window, QMessageBox)
    text = box.text()
    n = cmu_window.library.n_clips
    assert f"Motion library: {cmu_window.library.title} ({cmu_window.library.path}), {n} clips." in text
    assert f"Imported motion: {n} clips." in text
    assert CMU_ACK in text
    assert "sources: CMU mocap: free for research" in text
    assert "Starter library" not in text
    box.close()


def test_about_still_opens_when_the_sources_cannot_be_read(starter_window):
    lib = starter_window.library

    class Broken:
        title, path = lib.title, lib.path

        def clips(self):
            return lib.clips()

        def db(self):
            raise RuntimeError("table sources, row 1: licence is not text")

    text = about_text(Broken())
    assert text.splitlines()[0] == f"sketchanim {__version__}"
    assert text.splitlines()[-1] == "The sources' licence notes cannot be read (table sources, row 1: licence is not text)."
    assert CMU_ACK not in text


def test_keyboard_shortcuts_are_read_from_the_windows_actions(starter_window):
    w = starter_window
    w.act_keyboard_shortcuts.trigger()
    dlg = _shown(w, QDialog)
    table = dlg.table
    rows = [tuple(table.item(r, c).text() for c in range(3)) for r in range(table.rowCount())]
    native = QKeySequence.SequenceFormat.NativeText
    assert ("File", "Save project", QKeySequence("Ctrl+S").toString(native)) in rows
    assert ("Edit", "Redo", " or ".join(QKeySequence(k).toString(native) for k in ("Ctrl+Shift+Z", "Ctrl+Y"))) in rows
    assert ("Playback", "Play / stop", QKeySequence("Space").toString(native)) in rows
    assert ("Help", "Keyboard shortcuts", QKeySequence("Ctrl+/").toString(native)) in rows
    assert [r for r in rows if r[0] == "Canvas"] == [("Canvas", what, key) for key, what in CANVAS_KEYS]
    # every menu action with a shortcut is listed, and no action without one
    menu_actions = [a for top in w.menuBar().actions() if top.menu() for a in top.menu().actions()]
    with_keys = [a for a in menu_actions if any(not k.isEmpty() for k in a.shortcuts())]
    assert len([r for r in rows if r[0] != "Canvas"]) == len(with_keys) >= 15
    assert not any(r[1] == "Download CMU collection" for r in rows)
    dlg.close()


def test_a_new_action_shows_up_in_the_table_without_editing_it(starter_window):
    w = starter_window
    (view,) = [a.menu() for a in w.menuBar().actions() if a.text() == "&View"]
    extra = QAction("&Zoom to fit", w)
    extra.setShortcut(QKeySequence("Ctrl+0"))
    view.addAction(extra)
    assert ("View", "Zoom to fit", QKeySequence("Ctrl+0").toString(QKeySequence.SequenceFormat.NativeText)) \
        in shortcut_rows(w)


def test_no_two_actions_share_a_shortcut(starter_window):
    keys = [k for _, _, ks in shortcut_rows(starter_window) for k in ks.split(" or ")]
    assert len(keys) == len(set(keys)), sorted(k for k in keys if keys.count(k) > 1)


def test_getting_started_explains_the_strokes_curves_and_poses(starter_window):
    starter_window.act_getting_started.trigger()
    box = _shown(starter_window, QMessageBox)
    text = box.text()
    for needle in ("six strokes", "spine, head, arm, arm, leg, leg", "does not matter", "M (motion)",
                   "R (rotation)", "+ pose", "Enter", "Keyboard shortcuts"):
        assert needle in text, needle
    box.close()


def test_open_data_folder_opens_the_users_data_folder(starter_window, data_dir, opened):
    starter_window.act_open_data_folder.trigger()
    assert [u.toLocalFile() for u in opened] == [str(data_dir)]
    assert data_dir.is_dir()


def test_show_log_file_opens_the_log_or_says_there_is_none(starter_window, data_dir, opened):
    from sketchanim.app.main_window import setup_logging

    log = data_dir / "logs" / "sketchanim.log"
    if log.exists():
        log.unlink()
    starter_window.act_show_log.trigger()
    assert opened == []
    assert starter_window.statusBar().currentMessage() == f"No log file yet ({log})"
    path = setup_logging()
    path.write_text("a line\n")
    starter_window.act_show_log.trigger()
    assert [Path(u.toLocalFile()) for u in opened] == [path]


def test_a_desktop_that_cannot_open_the_folder_is_told(starter_window, data_dir, monkeypatch):
    monkeypatch.setattr(QDesktopServices, "openUrl", staticmethod(lambda url: False))
    starter_window.act_open_data_folder.trigger()
    assert starter_window.statusBar().currentMessage() == f"Cannot open the data folder: {data_dir}"
