"""The application window: it builds the widgets, connects them to the models and controllers
and holds thin slots.

Layout: the central widget is the sketch canvas (the key pose drawn on, the one before it faint
underneath) with the key poses' time strip under it; *Characters*, *Results*, *Pose*,
*Sequence*, *Animation*, *Interactions* and *Forensic* are dock panels (layout and geometry
kept in :class:`QSettings`).

Jobs, each in its own controller (``app/controllers/``): the live query and the engine's
warm-up (:class:`LiveQuery`), a chosen result added as a block (:class:`ResultBlocks`), the
project (:class:`ProjectController`: new, open, save, autosave, recovery, dirty state), the
forensic context, exports and the report (:class:`ForensicController`), imports, downloads and
reloads (:class:`LibraryController`), the canvas's key-pose pages and how a block was found
(:class:`SketchPages`), the scene's characters (:class:`CastController`: the selected one is in
the window's models, the others are kept there and composed beside it); file dialogs start where the person expects (:class:`FileDialogs`).
Where the widgets go: :mod:`sketchanim.app.window_layout`; menus and shortcuts:
:mod:`sketchanim.app.window_menus`; the slots that ask first (file dialogs, the calibration
dialog, About): :mod:`sketchanim.app.window_dialogs`.

Closing, New and Open with unsaved changes ask Save / Discard / Cancel
(:attr:`MainWindow.ask_unsaved`); a window a person closes leaves no autosave behind, so the
next start never takes a normal quit for a crash (one closed by a script, with no event loop to
answer a question, keeps its changes as the autosave). Every failure reaches the user as a status-bar
message and a non-modal message box (no traceback) and is logged with its traceback to
``<data dir>/logs/sketchanim.log`` (:func:`setup_logging`).
"""

from __future__ import annotations

import logging
import traceback
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from PyQt6.QtCore import QByteArray, QSettings, Qt, QTimer, pyqtSignal
from PyQt6.QtWidgets import QApplication, QMainWindow, QMessageBox

from sketchanim.app.animation import AnimationPanel
from sketchanim.app.canvas import SketchCanvas
from sketchanim.app.cast_panel import CastPanel
from sketchanim.app.controllers.cast_controller import CastController
from sketchanim.app.controllers.forensic_controller import ForensicController
from sketchanim.app.controllers.library_controller import LibraryController
from sketchanim.app.controllers.live_query import DRAW_PROMPT, LiveQuery
from sketchanim.app.controllers.project_controller import ProjectController
from sketchanim.app.controllers.result_blocks import ResultBlocks
from sketchanim.app.controllers.sketch_pages import SketchPages
from sketchanim.app.errors import LOG_FILENAME, setup_logging
from sketchanim.app.errors import readable as _readable
from sketchanim.app.file_dialogs import FileDialogs
from sketchanim.app.file_dialogs import ask_recovery as ask_recovery_box
from sketchanim.app.file_dialogs import ask_unsaved as ask_unsaved_box
from sketchanim.app.forensic import MeasurePanel, ScenePanel
from sketchanim.app.interaction_panel import InteractionPanel
from sketchanim.app.models.keypose_model import KeyPoseSet
from sketchanim.app.models.query_log import QueryLog
from sketchanim.app.models.results_model import ResultsModel
from sketchanim.app.models.sequence_model import SequenceModel
from sketchanim.app.models.sketch_model import SketchModel
from sketchanim.app.results import PosePanel, ResultsPanel
from sketchanim.app.time_strip import follow_pages
from sketchanim.app.timeline_view import ThumbnailRenderer, TimelinePanel
from sketchanim.app.window_dialogs import DialogSlots
from sketchanim.app.window_layout import make_layout
from sketchanim.app.window_menus import make_menus
from sketchanim.storage.library import DEFAULT_TOP_K, DatabaseChoice, Library
from sketchanim.storage.project import DEFAULT_AUTOSAVE_S

ORGANISATION = "sketchanim"
APPLICATION = "sketchanim"

log = logging.getLogger("sketchanim.app")

# setup_logging and LOG_FILENAME live in app/errors.py; the window's module names them too
__all__ = ["APPLICATION", "LOG_FILENAME", "MainWindow", "ORGANISATION", "setup_logging"]


def _forward(owner: str, name: str) -> property:
    """A window attribute or method that is ``self.<owner>.<name>`` (the window's callers and
    tests keep using the window's names)."""
    return property(lambda self: getattr(getattr(self, owner), name),
                    lambda self, value: setattr(getattr(self, owner), name, value))


class MainWindow(DialogSlots, QMainWindow):
    """The sketchanim window.

    Parameters
    ----------
    library : Library
        The open motion library.
    choice : DatabaseChoice, optional
        How the library was chosen (for the first-run banner and where imports go).
    settings : QSettings, optional
        Where window state and the dialogs' folders are kept (default:
        ``QSettings("sketchanim", "sketchanim")``).
    top_k : int
        Results per query.
    autosave_s : float
        Seconds between an unsaved change and its autosave.
    ask_recovery : callable Path -> bool, optional
        Asked when an opened project has a newer autosave: True recovers it. Default: a
        question box (tests pass a function instead).
    ask_unsaved : callable str -> str, optional
        Asked (with the project's name) before unsaved changes would be lost: ``"save"``,
        ``"discard"``, ``"keep"`` (as the autosave) or ``"cancel"``. Default:
        :func:`~sketchanim.app.file_dialogs.ask_unsaved` (a Save / Discard / Cancel box).

    Signals
    -------
    results_shown(int, float)
        ``(generation, latency ms from the pen-up)`` once new results' previews are on screen.
    """

    results_shown = pyqtSignal(int, float)

    calibration = _forward("forensic_ctl", "calibration")
    scene_context = _forward("forensic_ctl", "scene_context")
    measurements = _forward("forensic_ctl", "measurements")
    kept_settings = _forward("forensic_ctl", "kept_settings")
    audit = _forward("forensic_ctl", "audit")
    project_path = _forward("project_ctl", "path")
    dirty = _forward("project_ctl", "dirty")
    autosaver = _forward("project_ctl", "autosaver")
    choice = _forward("library_ctl", "choice")
    import_target = _forward("library_ctl", "import_target")
    library_loading = _forward("library_ctl", "is_loading")
    last_import_message = _forward("library_ctl", "last_import_message")
    engine_ready_s = _forward("live", "engine_ready_s")
    last_latency_ms = _forward("live", "last_latency_ms")  # ms from the last answered pen-up to its previews
    last_latency_stamps = _forward("live", "last_latency_stamps")  # pen_up, submitted, answered, shown
    # what the controllers do, under the window's names
    request_query = _forward("live", "request")  # query the key poses now (as after a stroke)
    add_selected = _forward("blocks", "add_selected")
    open_project = _forward("project_ctl", "open")
    recover_untitled = _forward("project_ctl", "recover_untitled")
    save_project = _forward("project_ctl", "save")
    set_calibration = _forward("forensic_ctl", "set_calibration")
    import_floor_plan = _forward("forensic_ctl", "import_floor_plan")
    place_block = _forward("forensic_ctl", "place_block")
    export_animation = _forward("forensic_ctl", "export_animation")
    start_import = _forward("library_ctl", "start_import")
    download_cmu = _forward("library_ctl", "download_cmu")

    def __init__(self, library: Library, *, choice: DatabaseChoice | None = None,
                 settings: QSettings | None = None, top_k: int = DEFAULT_TOP_K,
                 autosave_s: float = DEFAULT_AUTOSAVE_S,
                 ask_recovery: Callable[[Path], bool] | None = None,
                 ask_unsaved: Callable[[str], str] | None = None) -> None:
        super().__init__()
        self.library = library
        self.settings = settings if settings is not None else QSettings(ORGANISATION, APPLICATION)
        self.top_k = int(top_k)
        self.last_error: str | None = None
        self._retired: list[Library] = []
        self._closed = False
        self.show_error_dialogs = True
        self.hold_previews_during_query = True  # bench/ui_latency.py --ab hold measures it
        self.ask_unsaved = ask_unsaved if ask_unsaved is not None else lambda name: ask_unsaved_box(self, name)
        self.setObjectName("MainWindow")

        # -- live query (LiveQuery: app/controllers/live_query.py) --
        self.sketch = SketchModel()
        self.keyposes = KeyPoseSet(self.sketch)
        self.canvas = SketchCanvas(self.sketch, self)
        self.results_model = ResultsModel()
        self.sequence = SequenceModel()
        self.query_log = QueryLog()
        self.live = LiveQuery(library, self.keyposes, self.results_model, self.query_log, self._audit, self,
                              top_k=self.top_k)
        self.runner = self.live.runner
        # -- panels --
        self.results = ResultsPanel(self.results_model, library, self)
        self.pose_panel = PosePanel(library, self)
        self.thumbnails = ThumbnailRenderer(library)
        self.sequence_panel = TimelinePanel(self.sequence, self.thumbnails, self)
        self.timeline_view = self.sequence_panel.view
        self.animation = AnimationPanel(self.sequence, library, self)
        # -- controllers --
        self.library_ctl = LibraryController(lambda: self.library, choice, self._audit, self)
        self.forensic_ctl = ForensicController(self.sequence, self.animation, lambda: self.library.path, self)
        self.project_ctl = ProjectController(
            sequence=self.sequence, query_log=self.query_log, keyposes=self.keyposes, forensic=self.forensic_ctl,
            library=lambda: self.library, view_settings=self._view_settings,
            apply_view_settings=self._apply_view_settings, autosave_s=autosave_s,
            ask_recovery=ask_recovery if ask_recovery is not None else lambda p: ask_recovery_box(self, p),
            parent=self)
        self.pages = SketchPages(self.keyposes, self.project_ctl, self)
        self.blocks = ResultBlocks(results_model=self.results_model, pose_panel=self.pose_panel,
                                   sequence=self.sequence, animation=self.animation, live=self.live,
                                   forensic=self.forensic_ctl, library=lambda: self.library, audit=self._audit,
                                   parent=self)
        # -- characters (CastController: the others' states, swapped in on select) --
        self.cast_ctl = CastController(self)
        self.cast_model = self.cast_ctl.model
        self.cast_panel = CastPanel(self.cast_ctl, self)
        self.interaction_panel = InteractionPanel(self)
        self.dialogs = FileDialogs(self.settings, lambda: self.project_ctl.path, self)
        self.measure_panel = MeasurePanel(self.forensic_ctl.measure, self)
        self.scene_panel = ScenePanel(self.forensic_ctl.place_block, self.import_floor_plan_dialog,
                                      self.import_scene_mesh_dialog, self)
        make_layout(self)
        make_menus(self)
        self._connect(autosave_s)
        self._update_units_label()
        self._update_library_label()
        self._restore_state()
        self._update_prompt()

    # -- construction -----------------------------------------------------------------------------

    def _connect(self, autosave_s: float) -> None:
        status = self.statusBar().showMessage
        # -- live query --
        self.keyposes.changed.connect(self._sketch_changed)
        self.sketch.mode_changed.connect(self._update_prompt)
        self.live.results_shown.connect(self.results_shown)
        self.live.message.connect(lambda msg: self.statusBar().showMessage(msg, 8000))
        self.live.error.connect(self.report_error)
        self.live.engine_status.connect(status)
        self.runner.busy_changed.connect(self._runner_busy)
        self.runner.warmed.connect(lambda _s: None if self.runner.busy else self._close_retired())
        self.live.warm_up()  # the matching kernels are prepared while the person starts drawing
        self.results_model.selection_changed.connect(self._selection_changed)
        self.results.chosen.connect(self.blocks.add_result)
        self.results.rendered.connect(self.live.previews_rendered)
        self.pose_panel.add_requested.connect(self.blocks.add_window)
        self.blocks.message.connect(status)
        # -- key-pose pages and the sequence --
        follow_pages(self.canvas, self.keyposes)  # the current page, the one before it faint underneath
        self.keyposes.current_changed.connect(lambda _: self._update_prompt())
        self.pages.message.connect(status)
        self.pages.can_go_back.connect(self.act_back_to_sketch.setEnabled)
        self.animation.composed_changed.connect(lambda: self.timeline_view.set_composed(self.animation.composed))
        self.animation.frame_changed.connect(self.timeline_view.set_playhead)
        self.timeline_view.scrubbed.connect(self.animation.seek)
        self.timeline_view.edit_failed.connect(lambda msg: status(msg, 10000))
        self.timeline_view.selection_changed.connect(self.pages.show_block)
        self.sequence.changed.connect(self._mark_dirty)
        # -- controllers --
        for ctl in (self.project_ctl, self.forensic_ctl, self.library_ctl):
            ctl.message.connect(status)
            ctl.error.connect(self.report_error)
        self.cast_ctl.connect_window()
        self.project_ctl.state_changed.connect(self._update_library_label)
        self.project_ctl.audit_checked.connect(lambda w: self.warn_tampered(w) if w else self.audit_banner.hide())
        self.forensic_ctl.changed.connect(self._context_changed)
        self.library_ctl.loading.connect(lambda _: self.library_label.setText(
            f"{self.library_label.text()} (reloading...)"))
        self.library_ctl.read_done.connect(self._update_library_label)
        self.library_ctl.reloaded.connect(self._library_reloaded)
        self.library_ctl.switched.connect(self._library_switched)
        self._fps_timer = QTimer(self)
        self._fps_timer.setInterval(1000)
        self._fps_timer.timeout.connect(self._show_fps)
        self._fps_timer.start()
        self._autosave_timer = QTimer(self)
        self._autosave_timer.setInterval(int(min(5.0, autosave_s) * 1000))
        self._autosave_timer.timeout.connect(lambda: self.project_ctl.autosave_tick(self.runner.busy))
        self._autosave_timer.start()

    # -- state ------------------------------------------------------------------------------------

    def _restore_state(self) -> None:
        g = self.settings.value("window/geometry")
        s = self.settings.value("window/state")
        if isinstance(g, QByteArray):
            self.restoreGeometry(g)
        if isinstance(s, QByteArray):
            self.restoreState(s)

    def save_state(self) -> None:
        self.settings.setValue("window/geometry", self.saveGeometry())
        self.settings.setValue("window/state", self.saveState())
        self.settings.sync()

    def settle_unsaved(self) -> bool:
        """Before the project is closed (quit, New, Open): True when it may go. With unsaved
        changes :attr:`ask_unsaved` decides: Save (a failed or cancelled save keeps the project),
        Discard (its autosave is removed), Keep (nobody to ask: the changes stay as the
        autosave, recoverable), Cancel."""
        if not self.dirty:
            return True
        answer = self.ask_unsaved(self.project_ctl.name)
        if answer == "save":
            self._guarded(self.save_project_dialog)
            return not self.dirty
        if answer == "discard":
            self.project_ctl.discard_changes()
        elif answer == "keep":
            self.project_ctl.autosaver.save_now()
        return answer in ("discard", "keep")

    def closeEvent(self, event) -> None:
        if self._closed:
            super().closeEvent(event)
            return
        if not self.settle_unsaved():
            event.ignore()
            return
        self._closed = True
        self.save_state()
        self.library_ctl.shutdown()
        self.live.stop(30000)
        self._close_retired()
        self.results.close_scene()
        self.pose_panel.close_scene()
        self.animation.close_scene()
        self.thumbnails.close()
        self._autosave_timer.stop()
        log.info("window closed normally")
        super().closeEvent(event)

    def _update_library_label(self) -> None:
        lib = self.library
        self.setWindowTitle(f"{self.project_ctl.name}{'*' if self.dirty else ''} - sketchanim - {lib.title}")
        self.library_label.setText(f"{lib.title}: {lib.n_clips} clips, {lib.n_snapshots:,} snapshots")

    def _update_prompt(self) -> None:
        page = self.keyposes.current_model
        msg = page.prompt
        if page.pose_error:
            msg += f"  ({page.pose_error})"
        self.statusBar().showMessage(msg)

    def _show_fps(self) -> None:
        fps = self.results.measured_fps
        self.fps_label.setText(f"previews {fps:.0f} fps" if fps > 0 else "")

    # -- errors -----------------------------------------------------------------------------------

    def report_error(self, message: str, detail: str | None = None) -> None:
        """Tell the user (status bar and a non-modal message box) and log it (with ``detail``)."""
        self.last_error = message
        log.error("%s%s", message, f"\n{detail}" if detail else "")
        self.statusBar().showMessage(message, 15000)
        if self.show_error_dialogs:
            box = QMessageBox(QMessageBox.Icon.Warning, "sketchanim", message, QMessageBox.StandardButton.Ok, self)
            box.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
            box.setWindowModality(Qt.WindowModality.NonModal)
            box.show()

    def _guarded(self, slot) -> None:
        try:
            slot()
        except Exception as exc:
            self.report_error(_readable(exc), traceback.format_exc())

    # -- live matching (the query itself is LiveQuery's: it follows self.keyposes) ---------------

    def _sketch_changed(self) -> None:
        self._update_prompt()
        if not self.keyposes.current_model.drawing:
            self._mark_dirty()

    def _runner_busy(self, busy: bool) -> None:
        self.results.hold(busy and self.hold_previews_during_query)
        if not busy:
            self._close_retired()

    # -- results and playback (a chosen result becomes a block: ResultBlocks) ---------------------

    def _selection_changed(self, row: int) -> None:
        # after the previews: the grid's first frame is what the user waits for
        QTimer.singleShot(0, lambda: self.pose_panel.show_result(self.results_model.selected_result))

    def sketch_view(self) -> None:
        if not self.animation.sketch_view():
            self.statusBar().showMessage(self.animation.info.text(), 5000)

    def toggle_play(self) -> None:
        on = not (self.results.playing or self.animation.playing)
        self.results.set_playing(on)
        self.animation.set_playing(on)

    def toggle_slow_motion(self) -> None:
        on = self.results.speed == 1.0
        self.results.set_slow_motion(on)
        self.animation.set_slow_motion(on)
        self.act_slow.setChecked(on)

    # -- undo -------------------------------------------------------------------------------------

    def _timeline_focused(self) -> bool:
        f = QApplication.focusWidget()
        return f is not None and (f is self.sequence_panel or self.sequence_panel.isAncestorOf(f))

    def undo(self) -> None:
        """Undo the timeline's last edit when the sequence panel has the focus, else the sketch's."""
        if self._timeline_focused():
            self.sequence.undo()
        else:
            self.pages.current.undo()

    def redo(self) -> None:
        if self._timeline_focused():
            self.sequence.redo()
        else:
            self.pages.current.redo()

    def _toggle_retrieved_only(self) -> None:
        self.timeline_view.set_retrieved_only(self.act_retrieved_only.isChecked())
        self.act_retrieved_only.setChecked(self.sequence.retrieved_only)  # refused: back as it was

    # -- projects (ProjectController) -------------------------------------------------------------

    def _mark_dirty(self, *_) -> None:
        self.project_ctl.mark_dirty()

    def _view_settings(self) -> dict:
        c = self.animation.camera
        return {"animation": {"azimuth_deg": c.azimuth_deg, "elevation_deg": c.elevation_deg, "zoom": c.zoom},
                "top_k": self.top_k}

    def _apply_view_settings(self, settings: dict) -> None:
        cam = settings.get("animation")
        if isinstance(cam, dict):
            try:
                self.animation.camera = replace(self.animation.camera, azimuth_deg=float(cam["azimuth_deg"]),
                                                elevation_deg=float(cam["elevation_deg"]), zoom=float(cam["zoom"]))
            except (KeyError, TypeError, ValueError):
                pass
        self.timeline_view.fit()

    def new_project(self) -> None:
        """An empty, untitled project (unsaved changes are dropped: :meth:`new_project_dialog` asks)."""
        self.results_model.clear(DRAW_PROMPT)
        self.project_ctl.new()
        self.audit_banner.hide()

    # -- forensic (ForensicController) ------------------------------------------------------------

    def _audit(self, action: str, params: dict | None = None) -> None:
        self.forensic_ctl.record(action, params)

    def _context_changed(self, edited: bool) -> None:
        """Show the calibration and scene in every 3D view and the labels; an edit marks the project."""
        scene = None if self.scene_context.empty else self.scene_context
        self.animation.set_context(self.calibration, scene)
        self.pose_panel.set_context(scene)
        self.results.set_context(scene)
        self._update_units_label()
        self.scene_panel.info.setText(self.forensic_ctl.scene_text())
        if edited:
            self._mark_dirty()

    def _update_units_label(self) -> None:
        self.units_label.setText(self.forensic_ctl.units_text())

    def write_report(self, out, *, render: bool = True) -> Path:
        """The forensic report of the saved project (it must have no unsaved changes)."""
        return self.forensic_ctl.write_report(out, self.project_path, not self.dirty, render=render)

    # -- library (LibraryController) --------------------------------------------------------------

    def set_library(self, library: Library) -> None:
        """Switch to another library (results and the sequence are cleared: clip ids differ).

        A query still running on the old library finishes there (its answer is dropped); the
        old library is closed once the query thread is idle.
        """
        old = self.library
        self.library = library
        self.live.set_library(library)
        self.results_model.clear("Library changed: draw or redraw a stroke to search it.")
        self.sequence.reset()
        for view in (self.thumbnails, self.results, self.pose_panel, self.animation):
            view.set_library(library)
        self._update_library_label()
        if old is not library:
            self._retired.append(old)
            if not self.runner.busy:
                self._close_retired()
        self.request_query()

    def _library_switched(self, library: Library) -> None:
        self.banner.hide()
        self.set_library(library)

    def _library_reloaded(self) -> None:
        """The library shown was read again (after an import): every view uses its new state."""
        self.live.set_library(self.library)
        self.results.set_library(self.library)
        self._update_library_label()
        self.animation.rebuild()
        self.request_query()

    def _close_retired(self) -> None:
        if self.runner.warming:  # the warm-up may still be compiling against a retired library
            return
        retired, self._retired = self._retired, []
        for lib in retired:
            lib.close()
