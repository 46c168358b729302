"""The window's slots that ask the person first: a file dialog, the calibration dialog, a box.

:class:`DialogSlots` is a base of :class:`~sketchanim.app.main_window.MainWindow`: each slot
asks (through the window's :class:`~sketchanim.app.file_dialogs.FileDialogs`, which start in the
project's folder and remember the last folder per kind) and hands the answer to the controller
that does the job; a cancelled dialog does nothing. The menus (:mod:`sketchanim.app.window_menus`)
run them.
"""

from __future__ import annotations

from collections import Counter

from PyQt6.QtCore import Qt, QUrl
from PyQt6.QtGui import QDesktopServices
from PyQt6.QtWidgets import (QAbstractItemView, QDialog, QDialogButtonBox, QHeaderView, QLabel, QMessageBox,
                             QTableWidget, QTableWidgetItem, QVBoxLayout)

from sketchanim import __version__
from sketchanim.app.forensic import CalibrationDialog
from sketchanim.storage.project import PROJECT_SUFFIX

__all__ = ["CANVAS_KEYS", "CMU_ACK", "DialogSlots", "GETTING_STARTED", "about_text", "library_credits",
           "shortcut_rows"]

CMU_ACK = ("The data used in this project was obtained from mocap.cs.cmu.edu. "
           "The database was created with funding from NSF EIA-0196217.")

#: Help > Getting started (the README's "Using the window", short)
GETTING_STARTED = """\
<p><b>Draw</b> six strokes in order: spine, head, arm, arm, leg, leg (which arm or leg comes
first does not matter; keys 1-6 pick one stroke to redraw). Results arrive after every stroke,
ranked; each tile animates its window with the matched frame marked on its time bar.</p>
<p><b>Curves</b>: press M (motion) or R (rotation) and draw near a joint. The curve is attached
to the nearest joint and re-ranks the results; tap another joint to re-attach it.</p>
<p><b>Several key poses</b>: "+ pose" under the canvas adds a pose 1.5 s later on its own page;
drag its marker on the time strip to retime it. Results hold every pose at those times.</p>
<p><b>Compose</b>: Enter (or a double-click) adds the selected result to the sequence; Space
plays it. Ctrl+S saves the project, Ctrl+E exports BVH or glTF.</p>
<p>Help &gt; Keyboard shortcuts lists every key.</p>"""

#: the canvas's own keys (``app/canvas.py`` keyPressEvent; they are not menu actions)
CANVAS_KEYS: tuple[tuple[str, str], ...] = (
    ("M", "draw a motion curve near a joint (again: back to strokes)"),
    ("R", "draw a rotation curve near a joint (again: back to strokes)"),
    ("1 - 6", "select stroke 1-6 to redraw it (again: deselect)"),
    ("Delete", "clear the sketch"),
    ("Esc", "cancel the stroke being drawn, else deselect"),
)

_STARTER_NOTE = "keyframed by hand in the sketchanim project (no third-party data)"


def _plain(text: str) -> str:
    """A menu text without its mnemonic ampersands and trailing dots."""
    return text.replace("&&", "\0").replace("&", "").replace("\0", "&").rstrip(".")


def shortcut_rows(window) -> list[tuple[str, str, str]]:
    """``(menu, action, shortcuts)`` for every menu action of ``window`` that has a shortcut,
    read from the menu bar's QActions (so the table shows what the keys do today).

    Returns
    -------
    list of (str, str, str)
        Menu title, action text (no ``&``), its shortcuts in the platform's native text joined
        with ``" or "``; in menu order.
    """
    from PyQt6.QtGui import QKeySequence

    rows = []
    for top in window.menuBar().actions():
        menu = top.menu()
        if menu is None:
            continue
        for a in menu.actions():
            keys = [k.toString(QKeySequence.SequenceFormat.NativeText) for k in a.shortcuts() if not k.isEmpty()]
            if keys:
                rows.append((_plain(top.text()), _plain(a.text()), " or ".join(keys)))
    return rows


def library_credits(library) -> list[str]:
    """What About says about ``library`` (a :class:`~sketchanim.storage.library.Library`): its
    clips, where they come from and their licence notes; CMU's acknowledgement only when some
    source carries CMU's licence note.

    Returns
    -------
    list of str
        One paragraph each.
    """
    clips = library.clips()
    n_starter = sum(1 for c in clips if c.library == "starter")
    lines = [f"Motion library: {library.title} ({library.path}), {len(clips)} clips."]
    if n_starter:
        lines.append(f"Starter library (bundled): {n_starter} clips, {_STARTER_NOTE}.")
    if len(clips) - n_starter:
        lines.append(f"Imported motion: {len(clips) - n_starter} clips.")
    try:
        sources = library.db().sources()
    except Exception as exc:  # a damaged row: About still opens, and says why nothing is credited
        lines.append(f"The sources' licence notes cannot be read ({exc}).")
        return lines
    starter_ids = {c.source_id for c in clips if c.library == "starter"}
    notes = Counter(str(s["licence"]) for s in sources if s.get("licence") and s.get("id") not in starter_ids)
    for note, n in sorted(notes.items()):
        lines.append(f"{n} source{'s' if n != 1 else ''}: {note}")
    if any(note.startswith("CMU") for note in notes):
        lines.append(CMU_ACK)
    return lines


def about_text(library) -> str:
    """About's text: the version, what the program does, :func:`library_credits` (plain text)."""
    head = f"sketchanim {__version__}\nSketch a stick figure, find the motion."
    return "\n\n".join([head, *library_credits(library)]) if library is not None else head


class DialogSlots:
    """Dialog slots of the window (uses its ``dialogs``, ``pages``, ``project_ctl``,
    ``forensic_ctl``, ``library_ctl``, ``library``, ``menuBar()``, ``statusBar()``,
    ``settle_unsaved()`` and ``_guarded``)."""

    calibration_dialog: CalibrationDialog | None = None

    # -- sketch files -----------------------------------------------------------------------------

    def open_sketch(self, path) -> None:
        """Load a ``sketchanim.sketch/1`` file onto the page drawn on."""
        self.pages.current.load(path)
        self.statusBar().showMessage(f"Opened {path}", 5000)

    def save_sketch(self, path) -> None:
        """Save the page drawn on as a ``sketchanim.sketch/1`` file."""
        self.pages.current.save(path)
        self.statusBar().showMessage(f"Saved {path}", 5000)

    def open_sketch_dialog(self) -> None:
        path = self.dialogs.open_file("sketch", "Open sketch", "Sketches (*.json);;All files (*)")
        if path:
            self.open_sketch(path)

    def save_sketch_dialog(self) -> None:
        got = self.dialogs.save_file("sketch", "Save sketch", "sketch.json", "Sketches (*.json)")
        if got:
            self.save_sketch(got[0])

    # -- projects ---------------------------------------------------------------------------------

    def new_project_dialog(self) -> None:
        if self.settle_unsaved():
            self.new_project()

    def open_project_dialog(self) -> None:
        if not self.settle_unsaved():
            return
        path = self.dialogs.open_file("project", "Open project", f"Projects (*{PROJECT_SUFFIX});;All files (*)")
        if path:
            self.project_ctl.open(path)

    def save_project_dialog(self) -> None:
        """Save the project where it is; Save As while it is untitled."""
        if self.project_ctl.path is None:
            self.save_project_as_dialog()
        else:
            self.project_ctl.save()

    def save_project_as_dialog(self) -> None:
        got = self.dialogs.save_file("project", "Save project", f"{self.project_ctl.name.lower()}{PROJECT_SUFFIX}",
                                     f"Projects (*{PROJECT_SUFFIX})")
        if got:
            self.project_ctl.save(got[0])

    # -- forensic ---------------------------------------------------------------------------------

    def calibration_dialog_show(self) -> CalibrationDialog:
        """Show the (non-modal) calibration dialog; returns it."""
        if self.calibration_dialog is None:
            ctl = self.forensic_ctl
            self.calibration_dialog = CalibrationDialog(lambda c: self._guarded(lambda: ctl.set_calibration(c)),
                                                        ctl.calibration, self)
        self.calibration_dialog.show()
        self.calibration_dialog.raise_()
        return self.calibration_dialog

    def import_floor_plan_dialog(self) -> None:
        got = self.dialogs.floor_plan()
        if got:
            self.forensic_ctl.import_floor_plan(*got)

    def import_scene_mesh_dialog(self) -> None:
        got = self.dialogs.scene_mesh()
        if got:
            self.forensic_ctl.import_scene_mesh(got[0], scale=got[1], up_axis=got[2])

    def export_dialog(self) -> None:
        got = self.dialogs.save_file("export", "Export animation", f"{self.project_ctl.name.lower()}.bvh",
                                     "BVH (*.bvh);;glTF binary (*.glb)")
        if got:
            path, chosen = got
            if not path.suffix:
                path = path.with_name(path.name + (".glb" if "glb" in chosen else ".bvh"))
            self.forensic_ctl.export_animation(path)

    def report_dialog(self) -> None:
        """The forensic report of the saved project (an unsaved one is saved first)."""
        ctl = self.project_ctl
        if ctl.path is None or ctl.dirty:
            self.save_project_dialog()
        if ctl.path is None or ctl.dirty:
            return
        got = self.dialogs.save_file("report", "Forensic report", f"{ctl.path.stem}-report.html",
                                     "HTML (*.html);;JSON (*.json);;PDF (*.pdf)")
        if got:
            self.write_report(got[0])

    # -- library ----------------------------------------------------------------------------------

    def import_folder_dialog(self) -> None:
        path = self.dialogs.folder("import", "Import motion capture folder")
        if path:
            self.library_ctl.start_import([str(path)])

    # -- help -------------------------------------------------------------------------------------

    def about(self) -> QMessageBox:
        """About: the version and the libraries loaded with their credits (non-modal); returns it."""
        box = QMessageBox(QMessageBox.Icon.Information, "About sketchanim", about_text(self.library),
                          QMessageBox.StandardButton.Ok, self)
        box.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        box.show()
        return box

    def getting_started(self) -> QMessageBox:
        """Help > Getting started: :data:`GETTING_STARTED` (non-modal); returns the box."""
        box = QMessageBox(QMessageBox.Icon.NoIcon, "Getting started", GETTING_STARTED,
                          QMessageBox.StandardButton.Ok, self)
        box.setTextFormat(Qt.TextFormat.RichText)
        box.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        box.show()
        return box

    def keyboard_shortcuts(self) -> QDialog:
        """Help > Keyboard shortcuts: a table of :func:`shortcut_rows` and :data:`CANVAS_KEYS`
        (non-modal); returns the dialog (its table is ``dialog.table``)."""
        rows = shortcut_rows(self) + [("Canvas", what, key) for key, what in CANVAS_KEYS]
        dlg = QDialog(self)
        dlg.setWindowTitle("Keyboard shortcuts")
        dlg.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        table = QTableWidget(len(rows), 3, dlg)
        table.setHorizontalHeaderLabels(["Menu", "Action", "Keys"])
        for r, row in enumerate(rows):
            for c, text in enumerate(row):
                table.setItem(r, c, QTableWidgetItem(text))
        table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        table.verticalHeader().setVisible(False)
        table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        table.horizontalHeader().setStretchLastSection(True)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Close, dlg)
        buttons.rejected.connect(dlg.close)
        layout = QVBoxLayout(dlg)
        layout.addWidget(QLabel("Menu shortcuts work anywhere in the window; the canvas keys while it has the focus."))
        layout.addWidget(table)
        layout.addWidget(buttons)
        dlg.table = table
        dlg.resize(640, 520)
        dlg.show()
        return dlg

    def open_data_folder(self) -> bool:
        """Help > Open data folder: the user's data folder (databases, logs) in the file manager;
        False (and a status message) when the desktop cannot open it."""
        from sketchanim.storage.paths import data_dir

        folder = data_dir()
        folder.mkdir(parents=True, exist_ok=True)
        ok = QDesktopServices.openUrl(QUrl.fromLocalFile(str(folder)))
        if not ok:
            self.statusBar().showMessage(f"Cannot open the data folder: {folder}", 10000)
        return bool(ok)

    def show_log_file(self) -> bool:
        """Help > Show log file: the application log in the desktop's viewer; False (and a
        status message naming it) when there is none yet or it cannot be opened."""
        from sketchanim.app.errors import LOG_FILENAME
        from sketchanim.storage.library import log_dir

        path = log_dir() / LOG_FILENAME
        if not path.is_file():
            self.statusBar().showMessage(f"No log file yet ({path})", 10000)
            return False
        ok = QDesktopServices.openUrl(QUrl.fromLocalFile(str(path)))
        if not ok:
            self.statusBar().showMessage(f"Cannot open the log file: {path}", 10000)
        return bool(ok)
