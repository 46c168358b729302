"""The window's slots that ask the person first: a file dialog, the calibration dialog, a box.

:class:`DialogSlots` is a base of :class:`~sketchanim.app.main_window.MainWindow`: each slot
asks (through the window's :class:`~sketchanim.app.file_dialogs.FileDialogs`, which start in the
project's folder and remember the last folder per kind) and hands the answer to the controller
that does the job; a cancelled dialog does nothing. The menus (:mod:`sketchanim.app.window_menus`)
run them.
"""

from __future__ import annotations

from PyQt6.QtCore import Qt
from PyQt6.QtWidgets import QMessageBox

from sketchanim import __version__
from sketchanim.app.forensic import CalibrationDialog
from sketchanim.storage.project import PROJECT_SUFFIX

__all__ = ["CMU_ACK", "DialogSlots"]

CMU_ACK = ("The data used in this project was obtained from mocap.cs.cmu.edu. "
           "The database was created with funding from NSF EIA-0196217.")


class DialogSlots:
    """Dialog slots of the window (uses its ``dialogs``, ``pages``, ``project_ctl``,
    ``forensic_ctl``, ``library_ctl``, ``statusBar()``, ``settle_unsaved()`` and ``_guarded``)."""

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

    def about(self) -> None:
        box = QMessageBox(QMessageBox.Icon.Information, "About sketchanim",
                          f"sketchanim {__version__}\nSketch a stick figure, find the motion.\n\n{CMU_ACK}",
                          QMessageBox.StandardButton.Ok, self)
        box.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        box.show()
