"""The application window: sketch, results, pose, sequence and animation in dockable panels.

Layout: the sketch canvas is the central widget; *Results*, *Pose*, *Sequence* and
*Animation* are :class:`QDockWidget` panels (moved, tabbed, floated or hidden by the user; the
layout and window geometry are saved with :class:`QSettings` on close and restored on start).

Live matching: after every finished stroke (body strokes give partial poses, curves too) the
window asks its :class:`~sketchanim.app.workers.QueryRunner` for a query of the current 2D pose,
numbered by the :class:`~sketchanim.app.models.results_model.ResultsModel`'s generation
counter; an older query's answer arriving late is dropped. The result previews hold their
animation while a query runs (the CPU goes to the query). :attr:`MainWindow.last_latency_ms`
is the time from the pen-up to the results' previews being on screen, and
:attr:`MainWindow.last_latency_stamps` its ``perf_counter`` stamps.

Imports: the library is reloaded on a worker thread when an import ends
(:class:`~sketchanim.app.workers.LibraryLoader`) and swapped in once complete
(:attr:`MainWindow.library_loading` meanwhile); queries asked in between run on the library
shown until then.

Errors: every failure reaches the user as a status-bar message and a non-modal message box (no
traceback) and is logged with its traceback to ``<data dir>/logs/sketchanim.log``
(:func:`setup_logging`).

Sequence: the *Sequence* dock is the timeline editor (:mod:`sketchanim.app.timeline_view`); the
*Animation* dock plays its composition (:func:`sketchanim.core.compose.compose`: blends,
interpolation, alignment) and the timeline's playhead follows it and scrubs it.

Projects: File > New / Open / Save / Save As project write ``.sketchanim`` files
(:mod:`sketchanim.storage.project`: the sketch, the current query's results, the timeline with
its edit log, the database's identity); an :class:`~sketchanim.storage.project.Autosaver`
runs from a timer while there are unsaved changes, and opening a project whose autosave is
newer offers to recover it (``ask_recovery``, injectable). File > Export writes the composed
animation as BVH or glTF binary (:func:`sketchanim.storage.export.export`). The title shows the
project's name, with ``*`` while it has unsaved changes.

Forensic work (:mod:`sketchanim.app.forensic`): every action is appended to the project's audit
log (:mod:`sketchanim.storage.audit`, ``<project>.audit.jsonl``; buffered until an untitled
project is first saved, then written in order, each entry signed with the user's key); saving
stores the log's anchor (``settings["audit_anchor"]``) and appends a ``project.save`` entry with
the sha256 of the saved file, and opening verifies the log against both (status bar, and a red
banner when it does not verify, is unsigned or is absent). Sequence > Calibrate subject sets the
subject's height / limbs (``settings["calibration"]``), File > Import floor plan / scene mesh and
the *Forensic* dock's placement set the scene (``settings["scene"]``), and its measurement panel
adds ``settings["measurements"]``: the animation, exports and the report use them all.

Shortcuts (all in the menus): Ctrl+Z / Ctrl+Shift+Z undo / redo (the timeline's edits when the
timeline has the focus, else the sketch's), Ctrl+Del clear the sketch,
Ctrl+O / Ctrl+S open / save a sketch, Ctrl+N new project, Ctrl+Shift+O / Ctrl+Shift+S open / save
a project, Ctrl+E export, Ctrl+I import a folder, Space play / stop, Ctrl+M slow
motion, Enter (or A) add the selected result to the sequence, ] / [ (or Alt+Right / Alt+Left) next /
previous result, Ctrl+Q quit.
"""

from __future__ import annotations

import logging
import logging.handlers
import math
import time
import traceback
from pathlib import Path
from typing import Callable

from PyQt6.QtCore import QByteArray, QSettings, Qt, QTimer, pyqtSignal
from PyQt6.QtGui import QAction, QKeySequence
from PyQt6.QtWidgets import (
    QDockWidget,
    QFileDialog,
    QFrame,
    QHBoxLayout,
    QLabel,
    QMainWindow,
    QMessageBox,
    QProgressDialog,
    QPushButton,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from sketchanim.app.animation import AnimationPanel
from sketchanim.app.canvas import SketchCanvas
from sketchanim.app.forensic import AuditBanner, CalibrationDialog, MeasurePanel, ProjectAudit, ScenePanel
from sketchanim.app.models.results_model import ResultsModel
from sketchanim.app.models.sequence_model import SequenceModel
from sketchanim.app.models.sketch_model import SketchModel
from sketchanim.app.results import PosePanel, ResultsPanel
from sketchanim.app.timeline_view import ThumbnailRenderer, TimelinePanel
from sketchanim.app.workers import CommandWorker, ImportWorker, LibraryLoader, QueryRunner
from sketchanim.storage.library import DEFAULT_TOP_K, DatabaseChoice, Library, log_dir
from sketchanim.storage.project import (
    DEFAULT_AUTOSAVE_S,
    MATCHES_FORMAT,
    PROJECT_SUFFIX,
    Autosaver,
    DatabaseRef,
    Project,
    RecordingHistory,
    discard_autosave,
    load_project,
    recover,
    recovery_available,
)

ORGANISATION = "sketchanim"
APPLICATION = "sketchanim"
LOG_FILENAME = "sketchanim.log"
CMU_ACK = ("The data used in this project was obtained from mocap.cs.cmu.edu. "
           "The database was created with funding from NSF EIA-0196217.")

log = logging.getLogger("sketchanim.app")


def setup_logging(folder: str | Path | None = None) -> Path:
    """Log to ``<folder>/sketchanim.log`` (default :func:`sketchanim.storage.library.log_dir`),
    rotating at 1 MB with 3 old files; returns the log file's path. Idempotent per path."""
    folder = Path(log_dir() if folder is None else folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOG_FILENAME
    logger = logging.getLogger("sketchanim")
    for h in logger.handlers:
        if isinstance(h, logging.handlers.RotatingFileHandler) and Path(h.baseFilename) == path.resolve():
            return path
    handler = logging.handlers.RotatingFileHandler(path, maxBytes=1_000_000, backupCount=3, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    return path


class MainWindow(QMainWindow):
    """The sketchanim window.

    Parameters
    ----------
    library : Library
        The open motion library.
    choice : DatabaseChoice, optional
        How the library was chosen (for the first-run banner and where imports go).
    settings : QSettings, optional
        Where window state is kept (default: ``QSettings("sketchanim", "sketchanim")``).
    top_k : int
        Results per query.
    autosave_s : float
        Seconds between an unsaved change and its autosave.
    ask_recovery : callable Path -> bool, optional
        Asked when an opened project has a newer autosave: True recovers it. Default: a
        question box (tests pass a function instead).

    Signals
    -------
    results_shown(int, float)
        ``(generation, latency ms from the pen-up)`` once new results' previews are on screen.
    """

    results_shown = pyqtSignal(int, float)

    def __init__(self, library: Library, *, choice: DatabaseChoice | None = None,
                 settings: QSettings | None = None, top_k: int = DEFAULT_TOP_K,
                 autosave_s: float = DEFAULT_AUTOSAVE_S,
                 ask_recovery: Callable[[Path], bool] | None = None) -> None:
        super().__init__()
        self.library = library
        self.choice = choice
        self.settings = settings if settings is not None else QSettings(ORGANISATION, APPLICATION)
        self.top_k = int(top_k)
        self.last_error: str | None = None
        self.last_latency_ms: float | None = None
        self.last_latency_stamps: dict[str, float] = {}
        self._stamps: dict[int, dict[str, float]] = {}
        self._loader: LibraryLoader | None = None
        self._reload_again = False
        self._retired: list[Library] = []
        self._closing = False
        self._autosave_deferred = False
        self.last_import_message: str | None = None
        self.show_error_dialogs = True
        self.hold_previews_during_query = True  # see the module docstring (bench/ui_latency.py --ab hold)
        self._awaiting_render: int | None = None
        self._pen_up: dict[int, float] = {}
        self._import: ImportWorker | None = None
        self._progress: QProgressDialog | None = None
        self._download: CommandWorker | None = None
        self.setObjectName("MainWindow")

        self.sketch = SketchModel()
        self.canvas = SketchCanvas(self.sketch, self)
        self.results_model = ResultsModel()
        self.sequence = SequenceModel()
        self.runner = QueryRunner(library, self)
        self.results = ResultsPanel(self.results_model, library, self)
        self.pose_panel = PosePanel(library, self)
        self.thumbnails = ThumbnailRenderer(library)
        self.sequence_panel = TimelinePanel(self.sequence, self.thumbnails, self)
        self.timeline_view = self.sequence_panel.view
        self.animation = AnimationPanel(self.sequence, library, self)
        self.animation.composed_changed.connect(lambda: self.timeline_view.set_composed(self.animation.composed))
        self.animation.frame_changed.connect(self.timeline_view.set_playhead)
        self.timeline_view.scrubbed.connect(self.animation.seek)
        self.timeline_view.edit_failed.connect(lambda msg: self.statusBar().showMessage(msg, 10000))
        self.project_path: Path | None = None
        self.dirty = False
        self._loading = False
        self._recovered_from: Path | None = None
        self.ask_recovery = ask_recovery if ask_recovery is not None else self._ask_recovery
        self.autosaver = Autosaver(self.project_snapshot, None, interval_s=autosave_s)
        from sketchanim.storage.scene import Scene

        self.audit = ProjectAudit()
        self.scene_context = Scene()
        self.calibration = None
        self.measurements: list[dict] = []
        self._opened_anchor = None
        self.kept_settings: dict = {}  # settings of an opened project the window does not edit ("camera")
        self._audit_history = self.sequence.history
        self._audit_seen = len(self.sequence.history.edits)
        self._query_params: dict[int, dict] = {}
        self.calibration_dialog: CalibrationDialog | None = None
        self.measure_panel = MeasurePanel(self.measure, self)
        self.scene_panel = ScenePanel(self.place_block, self.import_floor_plan_dialog, self.import_scene_mesh_dialog,
                                      self)
        self.forensic = QTabWidget(self)
        self.forensic.addTab(self.measure_panel, "Measure")
        self.forensic.addTab(self.scene_panel, "Scene")

        central = QWidget(self)
        self.banner = self._make_banner(central)
        self.audit_banner = AuditBanner(central)
        self.warn_tampered: Callable[[str], None] = self.audit_banner.show_message
        cl = QVBoxLayout(central)
        cl.setContentsMargins(0, 0, 0, 0)
        cl.setSpacing(0)
        cl.addWidget(self.audit_banner)
        cl.addWidget(self.banner)
        cl.addWidget(self.canvas, 1)
        self.setCentralWidget(central)
        self.docks: dict[str, QDockWidget] = {}
        for key, title, widget, area in (
            ("results", "Results", self.results, Qt.DockWidgetArea.RightDockWidgetArea),
            ("pose", "Pose", self.pose_panel, Qt.DockWidgetArea.RightDockWidgetArea),
            ("sequence", "Sequence", self.sequence_panel, Qt.DockWidgetArea.BottomDockWidgetArea),
            ("animation", "Animation", self.animation, Qt.DockWidgetArea.BottomDockWidgetArea),
            ("forensic", "Forensic", self.forensic, Qt.DockWidgetArea.RightDockWidgetArea),
        ):
            d = QDockWidget(title, self)
            d.setObjectName(f"dock_{key}")
            d.setWidget(widget)
            self.addDockWidget(area, d)
            self.docks[key] = d
        self.splitDockWidget(self.docks["sequence"], self.docks["animation"], Qt.Orientation.Horizontal)
        self.tabifyDockWidget(self.docks["results"], self.docks["pose"])
        self.tabifyDockWidget(self.docks["pose"], self.docks["forensic"])
        self.docks["results"].raise_()
        self.resize(1500, 980)
        # the timeline's two lanes and the animation need more than the docks' minimum height
        self.resizeDocks([self.docks["sequence"], self.docks["animation"]], [330, 330], Qt.Orientation.Vertical)
        self.resizeDocks([self.docks["sequence"], self.docks["animation"]], [900, 560], Qt.Orientation.Horizontal)

        self.units_label = QLabel(self)
        self.statusBar().addPermanentWidget(self.units_label)
        self.library_label = QLabel(self)
        self.statusBar().addPermanentWidget(self.library_label)
        self.fps_label = QLabel(self)
        self.statusBar().addPermanentWidget(self.fps_label)
        self._make_actions()

        self.sketch.changed.connect(self._sketch_changed)
        self.sketch.mode_changed.connect(self._update_prompt)
        self.runner.finished.connect(self._query_done)
        self.runner.failed.connect(self._query_failed)
        self.runner.warmed.connect(self._engine_ready)
        self.runner.busy_changed.connect(self._runner_busy)
        self.engine_ready_s: float | None = None
        # Compile the matching kernels while the person starts drawing: on a fresh installation
        # that takes about 45 s on 2 cores, later runs load them from numba's cache at once.
        QTimer.singleShot(0, self.runner.warm_up)
        QTimer.singleShot(1500, self._engine_pending)
        self.results_model.selection_changed.connect(self._selection_changed)
        self.results.chosen.connect(self.add_result)
        self.results.rendered.connect(self._previews_rendered)
        self.pose_panel.add_requested.connect(self._add_window)
        self._fps_timer = QTimer(self)
        self._fps_timer.setInterval(1000)
        self._fps_timer.timeout.connect(self._show_fps)
        self._fps_timer.start()
        self.sequence.changed.connect(self._mark_dirty)
        self.sequence.changed.connect(self._audit_timeline)  # a new history: counts start again
        self.sequence.recorded.connect(self._audit_timeline)
        self._update_units_label()
        self._autosave_timer = QTimer(self)
        self._autosave_timer.setInterval(int(min(5.0, autosave_s) * 1000))
        self._autosave_timer.timeout.connect(self._autosave_tick)
        self._autosave_timer.start()
        self._update_library_label()
        self._restore_state()
        self._update_prompt()

    # -- construction -----------------------------------------------------------------------------

    def _make_banner(self, parent: QWidget) -> QFrame:
        f = QFrame(parent)
        f.setObjectName("first_run_banner")
        f.setStyleSheet("#first_run_banner { background: #fff4d6; border-bottom: 1px solid #d9b860; }")
        text = QLabel("Welcome to sketchanim. You are sketching against the bundled starter library "
                      f"({self.library.n_clips} short keyframed motions). Import your own motion capture "
                      "(BVH, ASF/AMC) or download the CMU collection for real results.", f)
        text.setWordWrap(True)
        self.banner_import = QPushButton("Import folder...", f)
        self.banner_download = QPushButton("Download CMU collection", f)
        close = QPushButton("Dismiss", f)
        self.banner_import.clicked.connect(self.import_folder_dialog)
        self.banner_download.clicked.connect(self.download_cmu)
        close.clicked.connect(f.hide)
        lay = QHBoxLayout(f)
        lay.addWidget(text, 1)
        for b in (self.banner_import, self.banner_download, close):
            lay.addWidget(b)
        f.setVisible(bool(self.choice and self.choice.first_run))
        return f

    def _action(self, menu, text: str, slot, shortcuts=(), tip: str = "") -> QAction:
        a = QAction(text, self)
        if shortcuts:
            a.setShortcuts([QKeySequence(s) for s in shortcuts])
            a.setShortcutContext(Qt.ShortcutContext.WindowShortcut)
        if tip:
            a.setStatusTip(tip)
        a.triggered.connect(lambda *_: self._guarded(slot))
        menu.addAction(a)
        self.addAction(a)
        return a

    def _make_actions(self) -> None:
        mb = self.menuBar()
        m = mb.addMenu("&File")
        self.act_new_project = self._action(m, "&New project", self.new_project, ["Ctrl+N"])
        self.act_open_project = self._action(m, "Open &project...", self.open_project_dialog, ["Ctrl+Shift+O"])
        self.act_save_project = self._action(m, "Save p&roject", self.save_project_dialog, ["Ctrl+Shift+S"])
        self.act_save_project_as = self._action(m, "Save project &as...", self.save_project_as_dialog)
        self.act_recover_untitled = self._action(m, "Recover &unsaved project", self.recover_untitled)
        self.act_export = self._action(m, "&Export animation (BVH, glTF)...", self.export_dialog, ["Ctrl+E"])
        self.act_report = self._action(m, "Forensic &report (HTML, JSON, PDF)...", self.report_dialog)
        self.act_import_plan = self._action(m, "Import &floor plan image...", self.import_floor_plan_dialog)
        self.act_import_mesh = self._action(m, "Import scene &mesh...", self.import_scene_mesh_dialog)
        m.addSeparator()
        self.act_open = self._action(m, "&Open sketch...", self.open_sketch_dialog, ["Ctrl+O"])
        self.act_save = self._action(m, "&Save sketch...", self.save_sketch_dialog, ["Ctrl+S"])
        m.addSeparator()
        self.act_import = self._action(m, "&Import folder...", self.import_folder_dialog, ["Ctrl+I"])
        self.act_download = self._action(m, "&Download CMU collection", self.download_cmu)
        m.addSeparator()
        self.act_quit = self._action(m, "&Quit", self.close, ["Ctrl+Q"])
        m = mb.addMenu("&Edit")
        self.act_undo = self._action(m, "&Undo", self.undo, ["Ctrl+Z"])
        self.act_redo = self._action(m, "&Redo", self.redo, ["Ctrl+Shift+Z", "Ctrl+Y"])
        self.act_clear = self._action(m, "&Clear sketch", self.sketch.clear, ["Ctrl+Del", "Ctrl+Backspace"])
        m = mb.addMenu("&Results")
        self.act_next = self._action(m, "&Next result", lambda: self.results_model.select_next(1), ["]", "Alt+Right"])
        self.act_prev = self._action(m, "&Previous result", lambda: self.results_model.select_next(-1),
                                     ["[", "Alt+Left"])
        self.act_add = self._action(m, "&Add selected result to sequence", self.add_selected,
                                    ["Return", "Enter", "A"])
        m = mb.addMenu("&Sequence")
        self.act_timeline_undo = self._action(m, "&Undo timeline edit", self.sequence.undo)
        self.act_timeline_redo = self._action(m, "&Redo timeline edit", self.sequence.redo)
        self.act_rotate = self._action(m, "R&otate selected block...", lambda: self.timeline_view.rotate_dialog())
        self.act_remove_block = self._action(m, "Re&move selected block", self.timeline_view.remove_selected)
        self.act_retrieved_only = self._action(m, "Retrieved frames &only", self._toggle_retrieved_only)
        self.act_retrieved_only.setCheckable(True)
        self.act_clear_sequence = self._action(m, "&Clear sequence", self.sequence.clear)
        self.act_calibrate = self._action(m, "Ca&librate subject...", self.calibration_dialog_show)
        self.sequence.changed.connect(lambda: self.act_retrieved_only.setChecked(self.sequence.retrieved_only))
        self.sequence.changed.connect(lambda: self.animation.set_retrieved_only(self.sequence.retrieved_only))
        m = mb.addMenu("&Playback")
        self.act_play = self._action(m, "&Play / stop", self.toggle_play, ["Space"])
        self.act_slow = self._action(m, "&Slow motion", self.toggle_slow_motion, ["Ctrl+M"])
        self.act_slow.setCheckable(True)
        self.act_sketch_view = self._action(m, "S&ketch view", self.sketch_view, ["V"],
                                            "View the block under the playhead from the camera its sketch was "
                                            "matched with")
        m = mb.addMenu("&View")
        for d in self.docks.values():
            m.addAction(d.toggleViewAction())
        m = mb.addMenu("&Help")
        self._action(m, "&About sketchanim", self.about)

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

    def closeEvent(self, event) -> None:
        self.save_state()
        if self._import is not None and self._import.isRunning():
            self._import.cancel()
            self._import.wait(30000)
        if self._download is not None:
            self._download.stop()
        self._closing = True
        if self._loader is not None:
            self._loader.wait(60000)
        self.runner.stop(30000)
        self._close_retired()
        self.results.close_scene()
        self.pose_panel.close_scene()
        self.animation.close_scene()
        self.thumbnails.close()
        self._autosave_timer.stop()
        if self.dirty and self.autosaver.save_now() is not None:  # unsaved work survives as an autosave
            self._drop_recovered()
        super().closeEvent(event)

    def _update_library_label(self) -> None:
        lib = self.library
        name = self.project_path.stem if self.project_path is not None else "Untitled"
        self.setWindowTitle(f"{name}{'*' if self.dirty else ''} - sketchanim - {lib.title}")
        self.library_label.setText(f"{lib.title}: {lib.n_clips} clips, {lib.n_snapshots:,} snapshots")

    def _update_prompt(self) -> None:
        msg = self.sketch.prompt
        if self.sketch.pose_error:
            msg += f"  ({self.sketch.pose_error})"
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

    # -- live matching ----------------------------------------------------------------------------

    def _sketch_changed(self) -> None:
        self._update_prompt()
        if self.sketch.drawing:
            return
        self._mark_dirty()
        pose = self.sketch.pose
        if not pose:
            self.results_model.clear("Draw the spine first: results appear after every stroke.")
            return
        gen = self.results_model.next_generation()
        self._pen_up[gen] = time.perf_counter()
        self._stamps[gen] = {"submitted": self._pen_up[gen]}
        self._query_params[gen] = {"generation": gen, "top_k": self.top_k, "joints": sorted(pose),
                                   "pose": {k: [round(float(v[0]), 2), round(float(v[1]), 2)] for k, v in pose.items()},
                                   "n_curves": len(self.sketch.curves)}
        self.runner.submit(gen, pose, self.top_k)

    def request_query(self) -> None:
        """Query the current pose now (as after a stroke)."""
        self._sketch_changed()

    def _runner_busy(self, busy: bool) -> None:
        self.results.hold(busy and self.hold_previews_during_query)
        if not busy:
            self._close_retired()

    def _query_done(self, generation: int, outcome) -> None:
        if generation in self._stamps:
            self._stamps[generation]["answered"] = time.perf_counter()
        self._awaiting_render = generation  # the previews render inside set_results
        if not self.results_model.set_results(generation, outcome.results, outcome.elapsed_ms):
            self._awaiting_render = None
        else:
            params = dict(self._query_params.get(generation, {"generation": generation}))
            params.update(n_results=len(outcome.results), elapsed_ms=float(outcome.elapsed_ms),
                          top=outcome.results[0].record() if outcome.results else None)
            self._audit("query.run", params)
        for g in [g for g in self._query_params if g <= generation]:
            self._query_params.pop(g, None)
        for g in [g for g in self._pen_up if g < generation]:
            self._pen_up.pop(g, None)
        for g in [g for g in self._stamps if g < generation]:
            self._stamps.pop(g, None)

    def _previews_rendered(self) -> None:
        gen = self._awaiting_render
        if gen is None:
            return
        self._awaiting_render = None
        t0 = self._pen_up.pop(gen, None)
        if t0 is not None:
            now = time.perf_counter()
            self.last_latency_ms = (now - t0) * 1e3
            self.last_latency_stamps = dict(self._stamps.pop(gen, {}), shown=now)
            self.results_shown.emit(gen, self.last_latency_ms)

    def _query_failed(self, generation: int, message: str, expected: bool) -> None:
        self._pen_up.pop(generation, None)
        self._stamps.pop(generation, None)
        if generation < self.results_model.generation:
            return  # a newer query is on its way
        if expected:
            self.results_model.clear(f"No results yet: {message}")
            self.statusBar().showMessage(message, 8000)
        else:
            self.report_error(message)

    # -- results and sequence -----------------------------------------------------------------------

    def _selection_changed(self, row: int) -> None:
        # after the previews: the grid's first frame is what the user waits for
        QTimer.singleShot(0, lambda: self.pose_panel.show_result(self.results_model.selected_result))

    def add_selected(self) -> None:
        """Add the selected result's window (the pose panel's before / after) to the sequence."""
        r = self.results_model.selected_result
        if r is None:
            self.statusBar().showMessage("No result selected", 5000)
            return
        self.add_result(r)

    def add_result(self, result) -> None:
        if self.pose_panel.result is not None and self.pose_panel.result.clip_id == result.clip_id \
                and self.pose_panel.result.frame == result.frame:
            lo, hi = self.pose_panel.window()
        else:
            lo, hi = result.window()
        self._add_window(result, lo, hi)

    def _add_window(self, result, lo: int, hi: int) -> None:
        self._audit("result.chosen", {"result": result.record(), "from_frame": int(lo), "to_frame": int(hi)})
        camera = self._estimated_camera(result)
        b = self.sequence.append(result.clip_id, result.source, lo, hi, result.fps, result.frame,
                                 n_source_frames=result.n_frames, camera=camera)
        if camera is not None:
            # the project's render camera (storage/report.py: world azimuth about +Y from +Z)
            # is the latest chosen result's view, so the report shows the sketch's viewpoint
            self.kept_settings["camera"] = {
                "azimuth_deg": (camera["azimuth_deg"] + camera["yaw_deg"] + 180.0) % 360.0 - 180.0,
                "elevation_deg": camera["elevation_deg"], "distance_m": 5.0}
        self.statusBar().showMessage(f"Added {Path(b.source).name} frames {lo}..{hi} to the sequence", 5000)
        if not self.animation.playing:
            self.animation.set_playing(True)

    def _estimated_camera(self, result) -> dict | None:
        """The matcher's camera of ``result`` with the heading of its matched frame (the
        convention of the results' previews: :class:`~sketchanim.app.views3d.ViewCamera`)."""
        from sketchanim.app.views3d import heading

        try:
            ref = self.library.clip_positions(result.clip_id)[result.frame]
        except (KeyError, IndexError):
            return None
        return {"azimuth_deg": float(result.azimuth_deg), "elevation_deg": float(result.elevation_deg),
                "yaw_deg": math.degrees(heading(ref))}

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

    # -- sketch files -----------------------------------------------------------------------------

    def open_sketch(self, path) -> None:
        self.sketch.load(path)
        self.statusBar().showMessage(f"Opened {path}", 5000)

    def save_sketch(self, path) -> None:
        self.sketch.save(path)
        self.statusBar().showMessage(f"Saved {path}", 5000)

    def open_sketch_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open sketch", "", "Sketches (*.json);;All files (*)")
        if path:
            self.open_sketch(path)

    def save_sketch_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save sketch", "sketch.json", "Sketches (*.json)")
        if path:
            self.save_sketch(path)

    # -- undo -------------------------------------------------------------------------------------

    def _timeline_focused(self) -> bool:
        from PyQt6.QtWidgets import QApplication

        f = QApplication.focusWidget()
        return f is not None and (f is self.sequence_panel or self.sequence_panel.isAncestorOf(f))

    def undo(self) -> None:
        """Undo the timeline's last edit when the sequence panel has the focus, else the sketch's."""
        if self._timeline_focused():
            self.sequence.undo()
        else:
            self.sketch.undo()

    def redo(self) -> None:
        if self._timeline_focused():
            self.sequence.redo()
        else:
            self.sketch.redo()

    def _toggle_retrieved_only(self) -> None:
        self.timeline_view.set_retrieved_only(self.act_retrieved_only.isChecked())
        self.act_retrieved_only.setChecked(self.sequence.retrieved_only)  # refused: back as it was

    # -- projects ---------------------------------------------------------------------------------

    def _mark_dirty(self, *_) -> None:
        if self._loading:
            return
        self.autosaver.mark_dirty()
        if not self.dirty:
            self.dirty = True
            self._update_library_label()

    def _set_clean(self) -> None:
        self.dirty = False
        self._update_library_label()

    def _drop_recovered(self) -> None:
        old, self._recovered_from = getattr(self, "_recovered_from", None), None
        if old is not None:
            try:
                old.unlink()
            except OSError:
                pass

    def _autosave_tick(self) -> None:
        # not while the person waits for a query's answer (the save runs on this thread): the
        # next tick saves, and a save is never put off twice in a row
        if self.runner.busy and not self._autosave_deferred:
            self._autosave_deferred = True
            return
        self._autosave_deferred = False
        try:
            if self.autosaver.maybe_save() is not None:
                self._drop_recovered()
        except Exception as exc:  # a value that cannot be written: tell once, never crash the timer
            self.report_error(f"Autosave failed: {_readable(exc)}", traceback.format_exc())
            self.autosaver.mark_saved()
        if self.autosaver.last_error is not None:
            self.statusBar().showMessage(f"Autosave failed: {self.autosaver.last_error}", 10000)

    def project_snapshot(self, base_dir=None) -> Project:
        """The window's content as a :class:`~sketchanim.storage.project.Project`: the sketch,
        the shown results (as the query of that sketch), the timeline with its edit log, the
        library's identity and the forensic settings (``scene`` with paths relative to
        ``base_dir``, default the project's folder; ``calibration``, ``measurements``,
        ``audit_anchor`` of the log as it is now; ``camera`` and other keys of an opened
        project kept as they were)."""
        if base_dir is None and self.project_path is not None:
            base_dir = self.project_path.resolve().parent
        sketches = () if self.sketch.is_empty else (self.sketch.to_dict(),)
        queries = ()
        results = self.results_model.results
        if sketches and results:
            matches = {"format": MATCHES_FORMAT, "query_index": 0, "results": [r.record() for r in results]}
            if self.results_model.elapsed_ms is not None:
                matches["elapsed_ms"] = float(self.results_model.elapsed_ms)
            queries = ({"sketches": [0], "matches": matches},)
        try:
            database = DatabaseRef.of(self.library.db())
        except Exception:  # the identity is informative; a project is still worth saving without it
            database = DatabaseRef(Path(self.library.path).resolve())
        a = self.animation
        settings = dict(self.kept_settings)
        settings.update({"animation": {"azimuth_deg": a.camera.azimuth_deg, "elevation_deg": a.camera.elevation_deg,
                                       "zoom": a.camera.zoom}, "top_k": self.top_k})
        if self.measurements:
            settings["measurements"] = [dict(m) for m in self.measurements]
        project = Project(sketches=sketches, queries=queries, database=database, settings=settings).with_timeline(
            self.sequence.timeline, self.sequence.history.edits)
        from sketchanim.storage.audit import with_audit_anchor
        from sketchanim.storage.scene import with_calibration, with_scene

        if not self.scene_context.empty:
            project = with_scene(project, self.scene_context, base_dir)
        project = with_calibration(project, self.calibration)
        if self.audit.log is not None and self.audit.writable:
            project = with_audit_anchor(project, self.audit.log)
        elif self._opened_anchor is not None:  # a log that does not verify: keep what was recorded
            from dataclasses import replace

            project = replace(project, settings={**project.settings, "audit_anchor": self._opened_anchor})
        return project

    def new_project(self) -> None:
        """An empty project (sketch, results and sequence cleared; untitled)."""
        self._loading = True
        try:
            self.sketch.clear()
            self.results_model.clear("Draw the spine first: results appear after every stroke.")
            self.sequence.reset()
            self._set_context(None, None, [], {})
        finally:
            self._loading = False
        self.audit.reset()
        self._opened_anchor = None
        self.audit_banner.hide()
        if self.dirty:
            self.autosaver.discard()
        self.project_path = None
        self.autosaver = Autosaver(self.project_snapshot, None, interval_s=self.autosaver.interval_s)
        self._set_clean()

    def _ask_recovery(self, path: Path) -> bool:
        box = QMessageBox(QMessageBox.Icon.Question, "Recover project",
                          f"{path.name} has unsaved changes from a session that did not end normally. "
                          "Recover them?", QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No, self)
        return box.exec() == QMessageBox.StandardButton.Yes

    def open_project(self, path, recover_autosave: bool | None = None) -> Project:
        """Open a ``.sketchanim`` project; returns what was loaded.

        When the project has a newer autosave (:func:`~sketchanim.storage.project.recovery_available`)
        it is recovered if ``recover_autosave`` is True, discarded if False, and otherwise
        :attr:`ask_recovery` decides. A recovered project is marked as having unsaved changes.
        """
        path = Path(path)
        recovered = False
        if recovery_available(path):
            use = recover_autosave if recover_autosave is not None else bool(self.ask_recovery(path))
            if use:
                project, recovered = recover(path), True
            else:
                discard_autosave(path)
        if not recovered:
            project = load_project(path)
        if project.edits:
            history = project.history(str(path))
            if history.current != project.timeline(str(path)):
                log.warning("%s: the edit log does not end in the saved timeline; the timeline is used", path)
                history = RecordingHistory(project.timeline(str(path)))
        else:
            history = RecordingHistory(project.timeline(str(path)))
        st = dict(project.settings) if isinstance(project.settings, dict) else {}
        self._show_project(project, history, self._context_of(project, path.resolve().parent, path.name))
        verification = self.audit.open(path, st.get("audit_anchor"))
        self._opened_anchor = st.get("audit_anchor")
        cam = project.settings.get("animation") if isinstance(project.settings, dict) else None
        if isinstance(cam, dict):
            from dataclasses import replace

            try:
                self.animation.camera = replace(self.animation.camera, azimuth_deg=float(cam["azimuth_deg"]),
                                                elevation_deg=float(cam["elevation_deg"]), zoom=float(cam["zoom"]))
            except (KeyError, TypeError, ValueError):
                pass
        self.project_path = path
        self.autosaver = Autosaver(self.project_snapshot, path, interval_s=self.autosaver.interval_s)
        self.timeline_view.fit()
        if recovered:
            self.autosaver.mark_dirty()
            self.dirty = True
            self._update_library_label()
        else:
            self._set_clean()
        msg = f"Opened {path}" + (" (recovered unsaved changes)" if recovered else "")
        if verification.ok:
            self.audit_banner.hide()
            msg += f"; audit log {verification.describe()}"
            self._audit("project.open", {"path": str(path), "recovered": recovered,
                                         "audit": verification.describe()})
        else:
            if verification.status == "unsigned":
                warning = (f"The audit log of {path.name} is not signed: {verification.describe()}. "
                           "New entries are signed with your key.")
            elif verification.status == "absent":
                warning = (f"{path.name} has no audit log: its history is not on record. A new log starts "
                           "with this opening.")
            elif self.audit.writable:  # the log is intact, the project is not what it recorded
                warning = (f"The audit log of {path.name} does not verify: {verification.describe()}. "
                           "This finding is recorded in the log.")
            else:
                warning = (f"The audit log of {path.name} does not verify: {verification.describe()}. "
                           "It is not written to any more; new actions are kept in memory only.")
            log.warning("%s", warning)
            self._audit("project.open", {"path": str(path), "recovered": recovered,
                                         "audit": verification.describe()})
            self.warn_tampered(warning)
            msg += f"; AUDIT LOG {verification.describe()}"
        mismatch = project.database.mismatch(self.library.db()) if project.database is not None else None
        if mismatch:
            self.report_error(f"{path.name}: {mismatch}")
        else:
            self.statusBar().showMessage(msg, 5000)
        return project

    def _context_of(self, project, base_dir, name: str):
        """What restores an opened project's forensic context: a callable that sets its scene
        (image paths relative to ``base_dir``), calibration, measurements and the other settings
        kept as they were. A scene or calibration that cannot be used is reported (naming
        ``name``) and left out."""
        from sketchanim.storage.scene import calibration_of, scene_of

        st = dict(project.settings) if isinstance(project.settings, dict) else {}
        try:
            scene = scene_of(project, base_dir)
            calibration = calibration_of(project)
        except ValueError as exc:
            self.report_error(f"{name}: {exc} (scene / calibration not used)")
            scene, calibration = None, None
        kept = {k: v for k, v in st.items() if k not in ("scene", "calibration", "measurements", "audit_anchor",
                                                          "animation", "top_k")}
        return lambda: self._set_context(calibration, scene, list(st.get("measurements") or []), kept)

    def _show_project(self, project, history, then=None) -> None:
        """Put an opened project's first sketch and its timeline ``history`` in the window (and
        run ``then``, e.g. restoring its forensic context) without marking it edited."""
        self._loading = True
        try:
            if project.sketches:
                self.sketch.load_dict(project.sketches[0])
            else:
                self.sketch.clear()
            self.sequence.reset(history)
            if then is not None:
                then()
        finally:
            self._loading = False

    def recover_untitled(self) -> Path | None:
        """Open the newest autosave of a never-saved project (from the recovery folder) as an
        untitled project with unsaved changes; returns the autosave's path (None when none)."""
        from sketchanim.storage.project import untitled_recoveries

        found = untitled_recoveries()
        if not found:
            self.statusBar().showMessage("No unsaved project to recover", 5000)
            return None
        project = load_project(found[0])
        # an untitled project's autosave keeps scene paths absolute (it has no folder yet)
        self._show_project(project, project.history(str(found[0])) if project.edits
                           else RecordingHistory(project.timeline(str(found[0]))),
                           self._context_of(project, None, found[0].name))
        self.project_path = None
        self.autosaver = Autosaver(self.project_snapshot, None, interval_s=self.autosaver.interval_s)
        self.autosaver.mark_dirty()
        self.dirty = True
        self._update_library_label()
        self._recovered_from = found[0]  # removed once this content is saved or autosaved again
        self.statusBar().showMessage(f"Recovered {found[0].name}", 5000)
        return found[0]

    def save_project(self, path=None) -> Path:
        """Save the project (to ``path``: Save As; default the current file); returns the path."""
        path = Path(path) if path is not None else self.project_path
        if path is None:
            raise ValueError("the project has no file yet: use Save project as")
        if path.suffix != PROJECT_SUFFIX:
            path = path.with_name(path.name + PROJECT_SUFFIX)
        self.audit.attach(path)
        # the snapshot's anchor is replaced by the log's before the project.save entry, which
        # records the sha256 of the bytes written (ProjectAudit.save)
        path, unlogged = self.audit.save(path, self.project_snapshot(path.resolve().parent))
        if unlogged:
            self.report_error(f"Audit log: {unlogged}")
        self.autosaver.mark_saved(path)
        self._drop_recovered()
        self.project_path = path
        self._set_clean()
        self.statusBar().showMessage(f"Saved {path}", 5000)
        return path

    def export_animation(self, path, units: str = "m") -> Path:
        """Write the composed animation to ``path`` (``.bvh`` or ``.glb``); returns the path."""
        from sketchanim.storage.export import export

        composed = self.animation.composed
        if composed is None:
            raise ValueError(self.animation.error or "Nothing to export: add results to the sequence first")
        out = export(path, composed, units=units)
        self._audit("export", {"path": str(Path(out).resolve()), "units": units, "n_frames": int(composed.n_frames),
                               "calibration": None if self.calibration is None else self.calibration.to_dict()})
        self.statusBar().showMessage(f"Exported {composed.n_frames} frames to {out}", 8000)
        return Path(out)

    def write_report(self, out, *, render: bool = True) -> Path:
        """The forensic report (:mod:`sketchanim.storage.report`) of the saved project, written to
        ``out`` (``.html``, ``.json`` or ``.pdf``). The report is built from the project file, so
        the project must be saved with no unsaved changes."""
        from sketchanim.storage import report as _report

        if self.project_path is None or self.dirty:
            raise ValueError("Save the project first: the report is built from the project file")
        rep = _report.build_report(self.project_path, self.library.path, render=render)
        path = Path(_report.write_report(rep, out))
        self._audit("report", {"path": str(path.resolve()), "project": str(self.project_path)})
        self.statusBar().showMessage(f"Report written to {path}", 8000)
        return path

    def report_dialog(self) -> None:
        if self.project_path is None:
            self.save_project_as_dialog()
        elif self.dirty:
            self.save_project()
        if self.project_path is None:
            return
        path, _ = QFileDialog.getSaveFileName(self, "Forensic report", f"{self.project_path.stem}-report.html",
                                              "HTML (*.html);;JSON (*.json);;PDF (*.pdf)")
        if path:
            self.write_report(path)

    def open_project_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open project", "", f"Projects (*{PROJECT_SUFFIX});;All files (*)")
        if path:
            self.open_project(path)

    def save_project_dialog(self) -> None:
        if self.project_path is None:
            self.save_project_as_dialog()
        else:
            self.save_project()

    def save_project_as_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save project", f"untitled{PROJECT_SUFFIX}",
                                              f"Projects (*{PROJECT_SUFFIX})")
        if path:
            self.save_project(path)

    def export_dialog(self) -> None:
        path, chosen = QFileDialog.getSaveFileName(self, "Export animation", "animation.bvh",
                                                   "BVH (*.bvh);;glTF binary (*.glb)")
        if path:
            if not Path(path).suffix:
                path += ".glb" if "glb" in chosen else ".bvh"
            self.export_animation(path)

    # -- forensic ---------------------------------------------------------------------------------

    def _audit(self, action: str, params: dict | None = None) -> None:
        """Append to the project's audit log (buffered before the first save); a failure to
        write is reported, never raised into the action."""
        try:
            self.audit.record(action, params)
        except Exception as exc:
            self.report_error(f"Audit log: {_readable(exc)}", traceback.format_exc())

    def _audit_timeline(self) -> None:
        h = self.sequence.history
        if h is not self._audit_history or len(h.edits) < self._audit_seen:
            # a new history (open, new project, library change): its replayed edits are not new
            self._audit_history, self._audit_seen = h, len(h.edits)
            return
        for e in h.edits[self._audit_seen:]:
            params = dict(e.get("params", {}))
            if "label" in e:
                params["label"] = e["label"]
            self._audit(f"timeline.{e['op']}", params)
        self._audit_seen = len(h.edits)

    def _set_context(self, calibration, scene, measurements, kept) -> None:
        from sketchanim.storage.scene import Scene

        self.calibration = calibration
        self.scene_context = scene if scene is not None else Scene()
        self.measurements = list(measurements)
        self.kept_settings = dict(kept)
        self._show_scene()
        self._update_units_label()
        self._update_scene_info()

    def _show_scene(self) -> None:
        """Give the calibration and scene to the animation, the scene to the pose view and the
        result previews (every 3D view shows the scene)."""
        scene = None if self.scene_context.empty else self.scene_context
        self.animation.set_context(self.calibration, scene)
        self.pose_panel.set_context(scene)
        self.results.set_context(scene)

    def _context_changed(self) -> None:
        self._show_scene()
        self._update_units_label()
        self._update_scene_info()
        self._mark_dirty()

    def _update_units_label(self) -> None:
        c = self.calibration
        self.units_label.setText("units: metres; subject " + (f"calibrated to {c.height_m:.3f} m"
                                                               + (f" ({len(c.limbs_m)} limbs stated)" if c.limbs_m else "")
                                                               if c is not None else "uncalibrated"))

    def _update_scene_info(self) -> None:
        sc = self.scene_context
        parts = [f"{i.label or i.path.name} ({i.size_px[0]}x{i.size_px[1]} px at {i.metres_per_pixel:g} m/px)"
                 for i in sc.images] + [f"{m.label or m.path.name} (mesh, x{m.scale:g})" for m in sc.meshes]
        parts += [f"block {p.block} at ({p.position[0]:.2f}, {p.position[1]:.2f}) m facing {p.facing_deg:g} deg"
                  for p in sc.placements]
        self.scene_panel.info.setText("; ".join(parts) if parts else "No scene imported.")

    def set_calibration(self, calibration) -> None:
        """Use ``calibration`` (:class:`~sketchanim.core.calibrate.Calibration`, None removes it)
        for the animation, exports and the report."""
        self.calibration = calibration
        self._audit("calibration.set", {"calibration": None if calibration is None else calibration.to_dict()})
        self._context_changed()
        self.statusBar().showMessage("Calibration removed" if calibration is None
                                     else f"Subject calibrated to {calibration.height_m:.3f} m", 5000)

    def calibration_dialog_show(self) -> CalibrationDialog:
        """Show the (non-modal) calibration dialog; returns it."""
        if self.calibration_dialog is None:
            self.calibration_dialog = CalibrationDialog(lambda c: self._guarded(lambda: self.set_calibration(c)),
                                                        self.calibration, self)
        self.calibration_dialog.show()
        self.calibration_dialog.raise_()
        return self.calibration_dialog

    def import_floor_plan(self, path, metres_per_pixel: float, *, position=(0.0, 0.0), yaw_deg: float = 0.0,
                          origin_px=None, label: str = ""):
        """Lay a floor plan / photo on the ground (:func:`sketchanim.storage.scene.import_image`);
        returns the item."""
        from dataclasses import replace

        from sketchanim.storage.scene import import_image

        item = import_image(path, metres_per_pixel, origin_px=origin_px, position=position, yaw_deg=yaw_deg,
                            label=label)
        self.scene_context = replace(self.scene_context, images=self.scene_context.images + (item,))
        self._audit("scene.import_image", {"path": str(item.path), "sha256": item.sha256,
                                           "metres_per_pixel": item.metres_per_pixel, "size_px": list(item.size_px),
                                           "position": list(item.position), "yaw_deg": item.yaw_deg})
        self._context_changed()
        return item

    def import_scene_mesh(self, path, *, scale: float = 1.0, up_axis: str = "y", position=(0.0, 0.0, 0.0),
                          yaw_deg: float = 0.0, label: str = ""):
        """Add a mesh to the scene (:func:`sketchanim.storage.scene.import_mesh`); returns the item."""
        from dataclasses import replace

        from sketchanim.storage.scene import import_mesh

        item = import_mesh(path, scale=scale, up_axis=up_axis, position=position, yaw_deg=yaw_deg, label=label)
        self.scene_context = replace(self.scene_context, meshes=self.scene_context.meshes + (item,))
        self._audit("scene.import_mesh", {"path": str(item.path), "sha256": item.sha256, "scale": item.scale,
                                          "up_axis": item.up_axis, "position": list(item.position),
                                          "yaw_deg": item.yaw_deg})
        self._context_changed()
        return item

    def place_block(self, block: int, position, facing_deg: float):
        """State where block ``block``'s subject is at its first frame (root ``(x, z)`` metres)
        and where it faces (degrees about +Y, 0 = +Z); replaces that block's placement."""
        from dataclasses import replace

        from sketchanim.storage.scene import Placement, SceneError

        if not 0 <= int(block) < len(self.sequence):
            raise SceneError(f"placement: there is no block {block} (the sequence has {len(self.sequence)})")
        p = Placement(int(block), position, float(facing_deg))
        others = tuple(q for q in self.scene_context.placements if q.block != p.block)
        self.scene_context = replace(self.scene_context, placements=others + (p,))
        self._audit("scene.place", {"block": p.block, "position": list(p.position), "facing_deg": p.facing_deg})
        self._context_changed()
        return p

    def import_floor_plan_dialog(self) -> None:
        from sketchanim.app.forensic import floor_plan_dialog

        got = floor_plan_dialog(self)
        if got:
            self._guarded(lambda: self.import_floor_plan(*got))

    def import_scene_mesh_dialog(self) -> None:
        from sketchanim.app.forensic import mesh_dialog

        got = mesh_dialog(self)
        if got:
            self._guarded(lambda: self.import_scene_mesh(got[0], scale=got[1], up_axis=got[2]))

    def measure(self, a: str, b: str | None = None, label: str = "", *, frame: int | None = None,
                ground_y: float = 0.0):
        """Measure joint ``a`` to ``b`` (or to the ground ``y = ground_y``) at ``frame`` (default
        the animation's) of the composed, calibrated, placed animation
        (:func:`sketchanim.core.measure.measure`), add the request to the project's
        measurements (the report measures it again on its export) and return the Measurement."""
        from sketchanim.core.measure import measure
        from sketchanim.storage.scene import add_measurement

        composed = self.animation.composed
        if composed is None:
            raise ValueError(self.animation.error or "Nothing to measure: add results to the sequence first")
        frame = self.animation.frame if frame is None else int(frame)
        m = measure(composed.motion, frame, a, b, ground_y=ground_y, label=label)
        req = add_measurement(Project(settings={}), frame, a, b, label=label, ground_y=ground_y).settings
        self.measurements.extend(req["measurements"])
        self._audit("measurement.add", {**req["measurements"][0], "distance_m": m.distance_m})
        self._mark_dirty()
        self.statusBar().showMessage(f"{a} to {b or 'ground'} at frame {frame}: {m.distance_m:.4f} m", 8000)
        return m

    # -- library ----------------------------------------------------------------------------------

    @property
    def import_target(self) -> Path:
        """The database imports go to: the user's own (never the starter library's)."""
        if self.choice is not None:
            return self.choice.user_path
        return self.library.path

    def _engine_pending(self) -> None:
        if self.engine_ready_s is None and self.runner.busy:
            self.statusBar().showMessage(
                "Preparing the matching engine (the first run after installation takes under a minute)...")

    def _engine_ready(self, seconds: float) -> None:
        self.engine_ready_s = seconds
        log.info("matching engine ready after %.1f s", seconds)
        from sketchanim.numba_cache import cache_status

        status = cache_status()
        if status is not None:  # no safe cache folder: every run compiles again
            log.warning("%s", status)
            self.statusBar().showMessage(f"Matching engine ready after {seconds:.0f} s; {status}", 15000)
        elif seconds > 1.5:
            self.statusBar().showMessage(f"Matching engine ready (prepared in {seconds:.0f} s, once per installation)", 8000)

    @property
    def library_loading(self) -> bool:
        """A library is being read in the background (after an import) to replace this one."""
        return self._loader is not None

    def set_library(self, library: Library) -> None:
        """Switch to another library (results and the sequence are cleared: clip ids differ).

        A query still running on the old library finishes there (its answer is dropped); the
        old library is closed once the query thread is idle.
        """
        old = self.library
        self.library = library
        self.runner.set_library(library)
        self.results_model.clear("Library changed: draw or redraw a stroke to search it.")
        self.sequence.reset()
        self.thumbnails.set_library(library)
        self.results.set_library(library)
        self.pose_panel.set_library(library)
        self.animation.set_library(library)
        self._update_library_label()
        if old is not library:
            self._retired.append(old)
            if not self.runner.busy:
                self._close_retired()
        self.request_query()

    def _close_retired(self) -> None:
        retired, self._retired = self._retired, []
        for lib in retired:
            lib.close()

    def import_folder_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Import motion capture folder")
        if path:
            self.start_import([path])

    def start_import(self, paths, jobs: int = 1) -> ImportWorker:
        """Import files / folders into :attr:`import_target` in the background, with progress."""
        if self._import is not None and self._import.isRunning():
            raise RuntimeError("an import is already running")
        w = ImportWorker(self.import_target, paths, jobs, self)
        dlg = QProgressDialog("Importing motion files...", "Cancel", 0, 0, self)
        dlg.setWindowTitle("Import")
        dlg.setWindowModality(Qt.WindowModality.WindowModal)
        dlg.setMinimumDuration(0)
        dlg.setAutoClose(False)
        dlg.setAutoReset(False)
        dlg.canceled.connect(w.cancel)
        w.started_files.connect(lambda n: dlg.setMaximum(max(n, 1)))
        w.file_done.connect(lambda k, p, s: (dlg.setValue(k), dlg.setLabelText(f"{s}: {Path(p).name}")))
        w.finished_report.connect(self._import_finished)
        self._import, self._progress = w, dlg
        dlg.show()
        w.start()
        return w

    def _import_finished(self, report, cancelled: bool, error: str) -> None:
        if self._progress is not None:
            self._progress.close()
            self._progress = None
        if error:
            self.report_error(f"Import failed: {error}")
            return
        n_ok = len(report.imported)
        failed = report.failed
        self._audit("library.import", {"target": str(self.import_target), "imported": n_ok,
                                       "present": len(report.present), "failed": len(failed), "cancelled": cancelled})
        msg = f"Imported {n_ok} files" + (f", {len(report.present)} already there" if report.present else "")
        if cancelled:
            msg += " (cancelled: the files imported so far are kept)"
        if failed:
            msg += f"; {len(failed)} failed: " + "; ".join(o.reason for o in failed[:3])
            log.warning("import failures:\n%s", "\n".join(o.reason for o in failed))
        self.last_import_message = msg
        self._switch_to_user_library()
        self.statusBar().showMessage(msg, 15000)
        if failed and self.show_error_dialogs:
            self.report_error(msg)

    def _switch_to_user_library(self) -> None:
        """Reload the library imports went to, on a worker thread (:class:`LibraryLoader`); the
        window keeps running and querying the current library until it is swapped in."""
        if self._closing:
            return
        if self._loader is not None:  # another import ended meanwhile: read once more after this
            self._reload_again = True
            return
        target = self.import_target
        same = self.library.path == target
        loader = LibraryLoader(target, self.library if same else None, self)
        loader.loaded.connect(lambda state, lib, error: self._library_loaded(loader, state, lib, error))
        self._loader = loader
        self.library_label.setText(f"{self.library_label.text()} (reloading...)")
        loader.start()

    def _library_loaded(self, loader: LibraryLoader, state, lib, error: str) -> None:
        loader.wait()
        loader.deleteLater()
        self._loader = None
        target = loader.path
        if self._closing:  # read while the window closed: nobody will use it
            if lib is not None:
                lib.close()
            return
        try:
            if error:
                self._update_library_label()
                self.report_error(f"Cannot open the library {target}: {error}")
            elif state is not None:
                if loader.library is self.library:
                    self.library.apply_state(state)
                    self.runner.set_library(self.library)
                    self.results.set_library(self.library)
                    self._update_library_label()
                    self.animation.rebuild()
                    self.request_query()
                else:  # the window changed libraries meanwhile: read the one it has now
                    self._reload_again = True
            elif lib.n_clips == 0:
                lib.close()
                self._update_library_label()
            else:
                if self.choice is not None:
                    self.choice = DatabaseChoice(target, False, False, target)
                self.banner.hide()
                self.set_library(lib)
        except Exception as exc:
            self.report_error(f"Cannot open the library {target}: {_readable(exc)}", traceback.format_exc())
        if self._reload_again:
            self._reload_again = False
            self._switch_to_user_library()

    def download_cmu(self) -> None:
        """Run ``sketchanim library download-cmu --db <user db>`` in the background."""
        if self._download is not None:
            self.statusBar().showMessage("The CMU download is already running", 5000)
            return
        w = CommandWorker(["library", "download-cmu", "--db", str(self.import_target)], self)
        self._download_last = ""

        def line(s: str) -> None:
            self._download_last = s
            self.statusBar().showMessage(f"CMU: {s}", 10000)
            log.info("download-cmu: %s", s)

        w.line.connect(line)
        w.finished.connect(self._download_finished)
        self._download = w
        w.start()
        self.statusBar().showMessage("Downloading the CMU collection...", 10000)

    def _download_finished(self, code: int) -> None:
        self._download = None
        if code == 0:
            self.statusBar().showMessage("CMU collection downloaded and imported", 10000)
            self._switch_to_user_library()
        else:
            last = getattr(self, "_download_last", "")
            self.report_error(f"The CMU download did not finish (exit code {code})"
                              + (f": {last}" if last else "") + ". Running it again resumes it; details in the log file.")

    def about(self) -> None:
        from sketchanim import __version__

        box = QMessageBox(QMessageBox.Icon.Information, "About sketchanim",
                          f"sketchanim {__version__}\nSketch a stick figure, find the motion.\n\n{CMU_ACK}",
                          QMessageBox.StandardButton.Ok, self)
        box.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        box.show()


def _readable(exc: BaseException) -> str:
    """A one-line message for the user (typed project errors already name the file or item)."""
    text = str(exc) or type(exc).__name__
    if isinstance(exc, (ValueError, OSError, KeyError, LookupError)) or type(exc).__module__.startswith("sketchanim"):
        return text.strip("'\"") if isinstance(exc, KeyError) else text
    return f"{type(exc).__name__}: {text}"
