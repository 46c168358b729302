"""The window as a document application: Ctrl+S / Ctrl+Shift+S / Ctrl+O, what a project
remembers (sketches, queries, how each block was found, the canvas), the question before unsaved
changes are lost, and file dialogs that start where the person expects.

The sketch is drawn with QTabletEvents (tests/app/_pen.py) from the projection of a real frame
of a clip of the session's small CMU library; keys are QTest key clicks on the window; only the
operating system's file dialog and message box are replaced (monkeypatched), so the window's
own slots, FileDialogs and the project file do the work. Screenshots: /tmp/sketchanim_doc_*.png.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QSettings, Qt, QTimer  # noqa: E402
from PyQt6.QtTest import QTest  # noqa: E402
from PyQt6.QtWidgets import QFileDialog, QMessageBox  # noqa: E402

from _pen import draw_stroke, stylus_device  # noqa: E402  (tests/app is on sys.path)
from _window import show_window  # noqa: E402
from test_main_window import TARGET, TARGET_FRAME, sketch_of  # noqa: E402

from sketchanim.app.time_strip import pose_label  # noqa: E402

CTRL = Qt.KeyboardModifier.ControlModifier
SHOT = Path("/tmp")


@pytest.fixture
def settings(tmp_path):
    return QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)


def new_window(qtbot, mocap_db, settings, **kw):
    from sketchanim.app.main_window import MainWindow
    from sketchanim.storage.library import Library

    unsaved = kw.pop("unsaved", "discard")
    return show_window(qtbot, MainWindow(Library(mocap_db), settings=settings, **kw), synthetic_clock=True,
                       unsaved=unsaved)


class Chooser:
    """Stands in for QFileDialog's static functions: records where each dialog started and
    answers with the next path given."""

    def __init__(self, monkeypatch):
        self.answers: list[str] = []
        self.started: list[tuple[str, str]] = []
        monkeypatch.setattr(QFileDialog, "getSaveFileName", staticmethod(self._file))
        monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(self._file))

    def _file(self, parent, title, start, filters):
        self.started.append((title, start))
        return (self.answers.pop(0) if self.answers else ""), filters.split(";;")[0]


def draw_and_add(qtbot, w, stylus):
    """Draw the target frame stroke by stroke, wait for the answer, add the target's result."""
    lib = w.library
    target = next(c for c in lib.clips() if c.source.endswith(TARGET))
    g = sketch_of(lib.clip_positions(target.id)[TARGET_FRAME], w.canvas.width(), w.canvas.height())
    for stroke in g.sketch.strokes:
        draw_stroke(w.canvas, stylus, stroke.points)
    gen = w.results_model.generation
    qtbot.waitUntil(lambda: w.results_model.shown_generation == gen and len(w.results_model) > 0, timeout=60000)
    results = w.results_model.results
    row = next(i for i, r in enumerate(results) if r.clip_id == target.id)
    w.results_model.select(row)
    qtbot.waitUntil(lambda: w.pose_panel.result == results[row], timeout=5000)
    QTest.keyClick(w, Qt.Key.Key_Return)  # Enter adds the selected result
    assert len(w.sequence) == 1
    return row, results[row]


def test_save_with_ctrl_s_and_reopen_restores_sketches_queries_links_and_canvas(
        qtbot, mocap_db, data_dir, settings, tmp_path, monkeypatch):
    from sketchanim.storage.project import autosave_path

    stylus = stylus_device()
    chooser = Chooser(monkeypatch)
    w = new_window(qtbot, mocap_db, settings)
    row, hit = draw_and_add(qtbot, w, stylus)
    b = w.sequence.blocks[0]
    assert (b.info["query"], b.info["result"]) == (len(w.query_log) - 1, row)
    assert w.dirty and w.windowTitle().startswith("Untitled*")
    w.grab().save(str(SHOT / "sketchanim_doc_before_save.png"))

    # Ctrl+S on an untitled project is Save As: the dialog starts in the home folder (nothing
    # remembered), the chosen file is written and the title names it
    path = tmp_path / "cases" / "case.sketchanim"
    path.parent.mkdir()
    chooser.answers.append(str(path))
    QTest.keyClick(w, Qt.Key.Key_S, CTRL)
    assert chooser.started == [("Save project", str(Path.home() / "untitled.sketchanim"))]
    assert path.is_file() and not w.dirty and w.windowTitle().startswith("case - ")
    doc = json.loads(path.read_text())
    assert doc["format"] == "sketchanim.project/1"
    assert doc["sketches"] == list(w.query_log.sketches) and len(doc["sketches"]) >= 1
    assert doc["queries"] == list(w.query_log.queries) and len(doc["queries"]) >= 1
    blk = doc["sequence"]["blocks"][0]
    q = doc["queries"][blk["query"]]
    assert blk["result"] == row
    # the linked query answered this very block: its result of that rank is the block's clip
    # and matched frame, and the query was asked with the sketch on the canvas
    chosen = q["matches"]["results"][blk["result"]]
    assert (chosen["clip_id"], chosen["frame"]) == (hit.clip_id, hit.frame) == (blk["clip_id"], blk["match_frame"])
    assert [doc["sketches"][i] for i in q["sketches"]] == w.keyposes.to_dicts(posed_only=True)
    assert doc["settings"]["canvas"]["pages"] == w.keyposes.to_dicts()

    # a second Ctrl+S after an edit writes the same file without asking
    w.sequence.do("rotate", 0, 30.0)
    assert w.dirty
    QTest.keyClick(w, Qt.Key.Key_S, CTRL)
    assert len(chooser.started) == 1 and not w.dirty  # no dialog
    assert json.loads(path.read_text())["sequence"]["blocks"][0]["yaw_deg"] == pytest.approx(30.0)
    assert not autosave_path(path).exists()

    # Ctrl+E exports: its dialog starts in the project's folder, offering the project's name
    chooser.answers.append(str(path.parent / "case.bvh"))
    QTest.keyClick(w, Qt.Key.Key_E, CTRL)
    assert chooser.started[-1] == ("Export animation", str(path.parent / "case.bvh"))
    assert (path.parent / "case.bvh").read_text().startswith("HIERARCHY")
    assert len(chooser.started) == 2

    # Ctrl+O in a new window: its dialog starts in the folder the project was saved in
    w2 = new_window(qtbot, mocap_db, settings)
    chooser.answers.append(str(path))
    QTest.keyClick(w2, Qt.Key.Key_O, CTRL)
    assert chooser.started[-1] == ("Open project", str(path.parent))
    assert w2.project_path == path and not w2.dirty
    assert w2.query_log.sketches == w.query_log.sketches
    assert w2.query_log.queries == w.query_log.queries
    b2 = w2.sequence.blocks[0]
    assert (b2.info["query"], b2.info["result"]) == (blk["query"], row)
    assert w2.keyposes.to_dicts() == w.keyposes.to_dicts()
    assert w2.canvas.model is w2.keyposes.pages[0] and len(w2.keyposes.current_model.strokes) == len(w.sketch.strokes)
    qtbot.waitUntil(lambda: len(w2.results_model) > 0, timeout=60000)  # the restored sketch queries again
    w2.grab().save(str(SHOT / "sketchanim_doc_reopened.png"))

    # picking the block shows the sketch that found it; Back to my sketch restores the pages
    w2.keyposes.clear()
    assert not w2.keyposes.to_dicts(posed_only=True)
    w2.timeline_view.select(0)
    assert w2.keyposes.to_dicts(posed_only=True) == w2.query_log.sketches_of(blk["query"])
    assert w2.act_back_to_sketch.isEnabled()
    w2.grab().save(str(SHOT / "sketchanim_doc_block_sketch.png"))
    w2.act_back_to_sketch.trigger()
    assert not w2.keyposes.to_dicts(posed_only=True) and not w2.act_back_to_sketch.isEnabled()
    # another project's content replaces the pages: there is nothing to go back to any more
    w2.keyposes.clear()
    w2.timeline_view.select(-1)
    w2.timeline_view.select(0)
    assert w2.act_back_to_sketch.isEnabled()
    w2.open_project(path)
    assert not w2.act_back_to_sketch.isEnabled() and w2.pages.stashed is None

    # Ctrl+Shift+S is Save As even when the project has a file
    copy = tmp_path / "copy.sketchanim"
    chooser.answers.append(str(copy))
    QTest.keyClick(w2, Qt.Key.Key_S, CTRL | Qt.KeyboardModifier.ShiftModifier)
    assert chooser.started[-1] == ("Save project", str(path.parent / "case.sketchanim"))
    assert copy.is_file() and w2.project_path == copy


def in_event_loop(qtbot, action) -> None:
    """Run ``action`` from the running event loop, as a person's click or key press is."""
    QTimer.singleShot(0, action)
    qtbot.wait(100)


def test_closing_with_unsaved_changes_asks(qtbot, mocap_db, data_dir, settings, tmp_path, monkeypatch):
    """Cancel keeps the window open; a failed save keeps it open; Discard closes it and leaves
    no autosave, so the next opening does not offer to recover a crash."""
    from sketchanim.storage.project import autosave_path, recovery_available

    w = new_window(qtbot, mocap_db, settings, unsaved=None, autosave_s=0.2)
    path = w.save_project(tmp_path / "q.sketchanim")
    w.sequence.append(1, "x.bvh", 0, 29, 30.0)  # an edit
    assert w.dirty
    qtbot.waitUntil(lambda: autosave_path(path).is_file(), timeout=5000)  # it was autosaved meanwhile
    asked = []

    def answer(button):
        def exec_(box):
            asked.append(box.text())
            return button
        monkeypatch.setattr(QMessageBox, "exec", exec_)

    answer(QMessageBox.StandardButton.Cancel)
    in_event_loop(qtbot, w.close)
    assert w.isVisible() and w.dirty and asked == ["q has unsaved changes. Save them?"]
    in_event_loop(qtbot, lambda: QTest.keyClick(w, Qt.Key.Key_Q, CTRL))  # Ctrl+Q asks the same
    assert w.isVisible() and len(asked) == 2

    # Save that fails (the disk is full): the quit is cancelled, the message shown
    answer(QMessageBox.StandardButton.Save)
    real = w.forensic_ctl.save

    def full(*a):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(w.forensic_ctl, "save", full)
    in_event_loop(qtbot, w.close)
    assert len(asked) == 3 and w.isVisible() and w.dirty
    assert "No space left" in w.last_error and "Traceback" not in w.last_error
    monkeypatch.setattr(w.forensic_ctl, "save", real)

    answer(QMessageBox.StandardButton.Discard)
    w.grab().save(str(SHOT / "sketchanim_doc_unsaved.png"))
    in_event_loop(qtbot, w.close)
    assert len(asked) == 4 and not w.isVisible()
    assert not autosave_path(path).exists() and not recovery_available(path)
    w2 = new_window(qtbot, mocap_db, settings, ask_recovery=lambda p: pytest.fail("a normal quit was taken for a crash"))
    w2.open_project(path)
    assert len(w2.sequence) == 0 and not w2.dirty


def test_a_window_closed_by_a_script_keeps_its_changes_as_the_autosave(qtbot, mocap_db, data_dir, settings,
                                                                        tmp_path, monkeypatch):
    """No event loop runs (a script, a bench): nobody can answer, so no box blocks; the changes
    stay recoverable."""
    from sketchanim.storage.project import recover, recovery_available

    w = new_window(qtbot, mocap_db, settings, unsaved=None)
    monkeypatch.setattr(QMessageBox, "exec", lambda box: pytest.fail("a box nobody can answer"))
    path = w.save_project(tmp_path / "s.sketchanim")
    w.sequence.append(1, "x.bvh", 0, 29, 30.0)
    assert w.close() is True
    assert recovery_available(path) and len(recover(path).timeline()) == 1


def test_save_on_close_saves_then_closes(qtbot, mocap_db, data_dir, settings, tmp_path, monkeypatch):
    from sketchanim.storage.project import load_project, untitled_recoveries

    chooser = Chooser(monkeypatch)
    w = new_window(qtbot, mocap_db, settings, unsaved="save", autosave_s=0.2)
    w.sequence.append(1, "x.bvh", 0, 29, 30.0)
    qtbot.waitUntil(lambda: len(untitled_recoveries()) == 1, timeout=5000)
    chooser.answers.append("")  # the Save As dialog cancelled: the window stays
    assert w.close() is False and w.isVisible()
    chooser.answers.append(str(tmp_path / "kept"))
    assert w.close() is True
    assert load_project(tmp_path / "kept.sketchanim").timeline()[0].source == "x.bvh"
    assert untitled_recoveries() == []  # the untitled autosave went with the save


def test_file_dialogs_remember_the_folder_per_kind(qtbot, tmp_path, settings, monkeypatch):
    from sketchanim.app.file_dialogs import FileDialogs

    project = {"path": None}
    d = FileDialogs(settings, lambda: project["path"])
    chooser = Chooser(monkeypatch)
    monkeypatch.setattr(QFileDialog, "getExistingDirectory",
                        staticmethod(lambda parent, title, start: chooser.started.append((title, start))
                                     or str(tmp_path / "mocap")))
    (tmp_path / "mocap").mkdir()
    for sub in ("a", "b", "exports", "other"):
        (tmp_path / sub).mkdir()
    assert d.start_dir("export") == Path.home()  # nothing remembered, no project
    chooser.answers.append(str(tmp_path / "exports" / "walk.bvh"))
    assert d.save_file("export", "Export", "x.bvh", "BVH (*.bvh)") == (tmp_path / "exports" / "walk.bvh", "BVH (*.bvh)")
    assert d.start_dir("export") == tmp_path / "exports"  # untitled: the last folder
    assert d.start_dir("report") == Path.home()  # another kind has its own memory

    # a project in a: the project's kinds start in its folder, not the last one of another project
    project["path"] = tmp_path / "a" / "case.sketchanim"
    assert d.start_dir("export") == tmp_path / "a"
    chooser.answers.append(str(tmp_path / "other" / "walk.bvh"))
    d.save_file("export", "Export", "x.bvh", "BVH (*.bvh)")
    assert d.start_dir("export") == tmp_path / "other"  # chosen while this project was open
    project["path"] = tmp_path / "b" / "case.sketchanim"
    assert d.start_dir("export") == tmp_path / "b"
    # projects and imports are not tied to a project: their last folder wins
    assert d.folder("import", "Import") == tmp_path / "mocap"
    assert d.start_dir("import") == tmp_path / "mocap"
    chooser.answers.append(str(tmp_path / "a" / "case.sketchanim"))
    d.open_file("project", "Open project", "Projects (*.sketchanim)")
    assert d.start_dir("project") == tmp_path / "a"

    # across runs: a new FileDialogs on the same settings file remembers; a folder that is gone
    # falls back to the project's folder, then home
    again = FileDialogs(QSettings(settings.fileName(), QSettings.Format.IniFormat), lambda: None)
    assert again.start_dir("import") == tmp_path / "mocap"
    (tmp_path / "mocap").rmdir()
    assert again.start_dir("import") == Path.home()
    # cancelled dialogs remember nothing
    assert d.save_file("report", "Report", "r.html", "HTML (*.html)") is None
    assert d.start_dir("report") == tmp_path / "b"
    with pytest.raises(ValueError, match="unknown file kind 'video'"):
        d.start_dir("video")


def test_two_key_poses_come_back_on_their_pages(qtbot, mocap_db, data_dir, settings, tmp_path):
    """A two-pose query's project reopens with both pages at their times, the page that was
    drawn on current, and the page before it under the canvas."""
    w = new_window(qtbot, mocap_db, settings)
    lib = w.library
    target = next(c for c in lib.clips() if c.source.endswith(TARGET))
    world = lib.clip_positions(target.id)
    dt = 0.5
    for k, frame in enumerate((TARGET_FRAME, TARGET_FRAME + int(round(dt * target.fps)))):
        if k:
            w.keyposes.add_pose(dt)
        for st in sketch_of(world[frame], w.canvas.width(), w.canvas.height()).sketch.strokes:
            w.keyposes.current_model.add_stroke(st.points)
    gen = w.results_model.generation
    qtbot.waitUntil(lambda: w.results_model.shown_generation == gen and len(w.results_model) > 0, timeout=120000)
    w.results_model.select(0)
    w.add_selected()
    path = w.save_project(tmp_path / "two")
    doc = json.loads(path.read_text())
    q = doc["queries"][doc["sequence"]["blocks"][0]["query"]]
    assert len(q["sketches"]) == 2 and [doc["sketches"][i]["time"] for i in q["sketches"]] == [0.0, dt]

    w2 = new_window(qtbot, mocap_db, settings)
    w2.open_project(path)
    assert w2.keyposes.times == (0.0, dt) and w2.keyposes.current == 1
    assert w2.canvas.model is w2.keyposes.pages[1] and w2.canvas.underlay() is w2.keyposes.pages[0]
    assert w2.keyposes.to_dicts() == w.keyposes.to_dicts()
    assert pose_label(1, w2.keyposes.times) == "pose 2 at +0.5 s"
    w2.grab().save(str(SHOT / "sketchanim_doc_two_poses.png"))


def test_new_and_open_ask_before_unsaved_changes_go(qtbot, mocap_db, data_dir, settings, tmp_path, monkeypatch):
    chooser = Chooser(monkeypatch)
    w = new_window(qtbot, mocap_db, settings, unsaved="cancel")
    w.sequence.append(1, "x.bvh", 0, 29, 30.0)
    w.act_new_project.trigger()
    chooser.answers.append(str(tmp_path / "other.sketchanim"))
    w.act_open_project.trigger()
    assert len(w.sequence) == 1 and w.dirty and chooser.started == []  # cancelled: no dialog either
    w.ask_unsaved = lambda name: "discard"
    w.act_new_project.trigger()
    assert len(w.sequence) == 0 and not w.dirty and w.windowTitle().startswith("Untitled - ")
