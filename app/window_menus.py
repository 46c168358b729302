"""The window's menus and their shortcuts (every action is also a window shortcut).

Shortcuts: Ctrl+N new, Ctrl+O open, Ctrl+S save (Save As when untitled), Ctrl+Shift+S save as,
Ctrl+E export, Ctrl+I import a folder, Ctrl+Q quit; F1 getting started, Ctrl+/ keyboard
shortcuts (Help > Keyboard shortcuts lists them all, read from these actions); Ctrl+Z /
Ctrl+Shift+Z (or Ctrl+Y) undo / redo (the sketch's strokes while the canvas has the focus,
else the scene's latest edit: a cast edit or any character's timeline edit), Ctrl+Del clear the sketch; ] / [ (or Alt+Right / Alt+Left) next / previous result, Enter
(or A) add it to the sequence; Space play / stop, Ctrl+M slow motion, V sketch view. The
canvas's own keys (M, R, 1-6, Delete, Esc) and the timeline's (Delete, Left / Right, F, with
the focus) carry no modifier, so none of them clashes with these.

Edit > *Keep each block's own bone lengths* (checkable, :attr:`act_own_bone_lengths`) is the
project's bone-lengths mode (``settings["bone_lengths"]``: checked ``"own"``, unchecked
``"common"``): switching it is an edit of the project and the animation is composed again.

Characters > *Add character* adds an empty character to the scene (the Characters dock lists
them); *Place relative to another character* places the selected block of the selected one.

Sequence > *Join added results with a hard cut* (checkable, :attr:`act_join_hard_cut`,
unchecked on every start) is :attr:`ResultBlocks.join
<sketchanim.app.controllers.result_blocks.ResultBlocks.join>`: unchecked, a result added after
the last block blends over its end; checked, it follows with a hard cut.
"""

from __future__ import annotations

from PyQt6.QtCore import Qt
from PyQt6.QtGui import QAction, QKeySequence

__all__ = ["add_action", "make_menus"]


def add_action(w, menu, text: str, slot, shortcuts=(), tip: str = "") -> QAction:
    """An action of window ``w`` in ``menu`` running ``slot`` through ``w._guarded`` (a failure
    is reported, never raised into Qt); ``shortcuts`` work anywhere in the window."""
    a = QAction(text, w)
    if shortcuts:
        a.setShortcuts([QKeySequence(s) for s in shortcuts])
        a.setShortcutContext(Qt.ShortcutContext.WindowShortcut)
    if tip:
        a.setStatusTip(tip)
    a.triggered.connect(lambda *_: w._guarded(slot))
    menu.addAction(a)
    w.addAction(a)
    return a


def _bone_lengths_action(w, action: QAction) -> None:
    """``w.act_own_bone_lengths``: checkable, checked while the project's bone-lengths mode is
    ``"own"``; the animation composes with the project's mode (ProjectController.bone_lengths)."""
    w.act_own_bone_lengths = action
    action.setCheckable(True)
    ctl = w.project_ctl
    action.setChecked(ctl.bone_lengths == "own")
    w.animation.set_bone_lengths(ctl.bone_lengths)
    ctl.bone_lengths_changed.connect(lambda mode: action.setChecked(mode == "own"))
    ctl.bone_lengths_changed.connect(w.animation.set_bone_lengths)


def _toggle_own_bone_lengths(w) -> None:
    """The person switched the action: the project's mode follows it (an edit, recomposed)."""
    w.project_ctl.set_bone_lengths("own" if w.act_own_bone_lengths.isChecked() else "common")


def _undo(w, undo: bool) -> None:
    """Edit > Undo / Redo: the sketch's own while the canvas has the focus; else the scene's
    latest edit, a cast edit or a timeline edit of any character (``CastController.undo``,
    which says what it undid), and when it has none, the window's (the focused timeline's,
    else the sketch's)."""
    from PyQt6.QtWidgets import QApplication

    f = QApplication.focusWidget()
    on_canvas = f is not None and (f is w.canvas or w.canvas.isAncestorOf(f))
    ctl = getattr(w, "cast_ctl", None)
    if (not on_canvas and ctl is not None and (ctl.can_undo if undo else ctl.can_redo)
            and (ctl.undo if undo else ctl.redo)()):
        return
    (w.undo if undo else w.redo)()


def make_menus(w) -> None:
    """Build the menu bar of MainWindow ``w`` and set its ``act_*`` attributes."""

    def add(menu, text, slot, shortcuts=(), tip=""):
        return add_action(w, menu, text, slot, shortcuts, tip)

    mb = w.menuBar()
    m = mb.addMenu("&File")
    w.act_new_project = add(m, "&New project", w.new_project_dialog, ["Ctrl+N"])
    w.act_open_project = add(m, "&Open project...", w.open_project_dialog, ["Ctrl+O"])
    w.act_save_project = add(m, "&Save project", w.save_project_dialog, ["Ctrl+S"])
    w.act_save_project_as = add(m, "Save project &as...", w.save_project_as_dialog, ["Ctrl+Shift+S"])
    w.act_recover_untitled = add(m, "Recover &unsaved project", w.recover_untitled)
    w.act_export = add(m, "&Export animation (BVH, glTF)...", w.export_dialog, ["Ctrl+E"])
    w.act_report = add(m, "Forensic &report (HTML, JSON, PDF)...", w.report_dialog)
    w.act_import_plan = add(m, "Import &floor plan image...", w.import_floor_plan_dialog)
    w.act_import_mesh = add(m, "Import scene &mesh...", w.import_scene_mesh_dialog)
    m.addSeparator()
    w.act_open = add(m, "Open s&ketch...", w.open_sketch_dialog)
    w.act_save = add(m, "Save ske&tch...", w.save_sketch_dialog)
    m.addSeparator()
    w.act_import = add(m, "&Import folder...", w.import_folder_dialog, ["Ctrl+I"])
    w.act_download = add(m, "&Download CMU collection", w.download_cmu)
    m.addSeparator()
    w.act_quit = add(m, "&Quit", w.close, ["Ctrl+Q"])
    m = mb.addMenu("&Edit")
    w.act_undo = add(m, "&Undo", lambda: _undo(w, True), ["Ctrl+Z"])
    w.act_redo = add(m, "&Redo", lambda: _undo(w, False), ["Ctrl+Shift+Z", "Ctrl+Y"])
    w.act_clear = add(m, "&Clear sketch", lambda: w.keyposes.current_model.clear(), ["Ctrl+Del", "Ctrl+Backspace"])
    w.act_back_to_sketch = add(m, "&Back to my sketch", w.pages.back)
    w.act_back_to_sketch.setEnabled(False)
    m.addSeparator()
    _bone_lengths_action(w, add(m, "Keep each block's own &bone lengths", lambda: _toggle_own_bone_lengths(w),
                                tip="Checked: every block keeps its own clip's bones (a retrieved frame is its source "
                                    "frame, as the report composes it); unchecked: every block is posed on the first "
                                    "block's bones"))
    m = mb.addMenu("&Results")
    w.act_next = add(m, "&Next result", lambda: w.results_model.select_next(1), ["]", "Alt+Right"])
    w.act_prev = add(m, "&Previous result", lambda: w.results_model.select_next(-1), ["[", "Alt+Left"])
    w.act_add = add(m, "&Add selected result to sequence", w.add_selected, ["Return", "Enter", "A"])
    m = mb.addMenu("&Sequence")
    w.act_timeline_undo = add(m, "&Undo timeline edit", w.sequence.undo)
    w.act_timeline_redo = add(m, "&Redo timeline edit", w.sequence.redo)
    w.act_rotate = add(m, "R&otate selected block...", lambda: w.timeline_view.rotate_dialog())
    w.act_remove_block = add(m, "Re&move selected block", w.timeline_view.remove_selected)
    w.act_retrieved_only = add(m, "Retrieved frames &only", w._toggle_retrieved_only)
    w.act_retrieved_only.setCheckable(True)
    w.act_join_hard_cut = add(m, "Join added results with a &hard cut",
                              lambda: w.blocks.set_join("cut" if w.act_join_hard_cut.isChecked() else "blend"),
                              tip="Unchecked (the default): a result added after the last block blends over its "
                                  "end (0.2-0.5 s, from the two motions' speeds); checked: it starts where the last "
                                  "block ends, a hard cut")
    w.act_join_hard_cut.setCheckable(True)
    w.act_join_hard_cut.setChecked(w.blocks.join == "cut")
    w.act_clear_sequence = add(m, "&Clear sequence", w.sequence.clear)
    w.act_calibrate = add(m, "Ca&librate subject...", w.calibration_dialog_show)
    w.sequence.changed.connect(lambda: w.act_retrieved_only.setChecked(w.sequence.retrieved_only))
    w.sequence.changed.connect(lambda: w.animation.set_retrieved_only(w.sequence.retrieved_only))
    m = mb.addMenu("C&haracters")
    w.act_add_character = add(m, "&Add character", lambda: w.cast_ctl.add(),
                              tip="A new, empty character in the scene; select it in the Characters list to sketch it")
    w.act_place_relative = add(m, "&Place relative to another character...", w.cast_panel.place_dialog)
    m = mb.addMenu("&Playback")
    w.act_play = add(m, "&Play / stop", w.toggle_play, ["Space"])
    w.act_slow = add(m, "&Slow motion", w.toggle_slow_motion, ["Ctrl+M"])
    w.act_slow.setCheckable(True)
    w.act_sketch_view = add(m, "S&ketch view", w.sketch_view, ["V"],
                            "View the block under the playhead from the camera its sketch was matched with")
    m = mb.addMenu("&View")
    for d in w.docks.values():
        m.addAction(d.toggleViewAction())
    m = mb.addMenu("&Help")
    w.act_getting_started = add(m, "&Getting started", w.getting_started, ["F1"])
    w.act_keyboard_shortcuts = add(m, "&Keyboard shortcuts", w.keyboard_shortcuts, ["Ctrl+/"])
    m.addSeparator()
    w.act_open_data_folder = add(m, "Open &data folder", w.open_data_folder)
    w.act_show_log = add(m, "Show &log file", w.show_log_file)
    m.addSeparator()
    w.act_about = add(m, "&About sketchanim", w.about)
