"""File dialogs that start where the person expects: the project's folder, or the last one used.

Each kind of file (:data:`KINDS`: project, sketch, export, import, scene, report) remembers the
folder it was last chosen in, across runs, in the window's :class:`QSettings`
(``dialogs/<kind>``, with ``dialogs/<kind>_project`` naming the project that was open then).

Where a dialog starts (:meth:`FileDialogs.start_dir`):

- ``project`` and ``import`` files are not tied to one project: the last folder of that kind;
- the other kinds belong to the open project: the last folder of that kind if it was chosen
  while this same project was open, else the project's folder;
- an untitled project: the last folder of that kind;
- otherwise (nothing remembered, or the folder is gone) the home folder.

The two questions a document application asks before work could be lost are here too:
:func:`ask_unsaved` (Save / Discard / Cancel) and :func:`ask_recovery`.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Callable

from PyQt6.QtCore import QSettings, QThread
from PyQt6.QtWidgets import QFileDialog, QInputDialog, QMessageBox, QWidget

KINDS = ("project", "sketch", "export", "import", "scene", "report")
UNBOUND_KINDS = ("project", "import")  # kinds whose last folder is used whatever project is open

log = logging.getLogger("sketchanim.app")

__all__ = ["KINDS", "FileDialogs", "ask_recovery", "ask_unsaved"]


def ask_unsaved(parent: QWidget | None, name: str) -> str:
    """Ask whether to keep the unsaved changes of project ``name`` before they would be lost:
    ``"save"``, ``"discard"`` or ``"cancel"`` (a closed box is Cancel).

    With no event loop running nobody can answer (the window is closed by a script, a bench or
    a test, not by a person using the application): then ``"keep"``, without a box: the
    changes stay as the project's autosave, recoverable as after a crash.
    """
    if QThread.currentThread().loopLevel() == 0:
        log.warning("%s: closed with unsaved changes and nobody to ask; they are kept as its autosave", name)
        return "keep"
    b = QMessageBox.StandardButton
    box = QMessageBox(QMessageBox.Icon.Warning, "Unsaved changes", f"{name} has unsaved changes. Save them?",
                      b.Save | b.Discard | b.Cancel, parent)
    box.setDefaultButton(b.Save)
    return {b.Save: "save", b.Discard: "discard"}.get(b(box.exec()), "cancel")


def ask_recovery(parent: QWidget | None, path: Path) -> bool:
    """Ask whether to recover the autosave of project ``path`` (left by a session that did not
    end normally: a normal close leaves none)."""
    box = QMessageBox(QMessageBox.Icon.Question, "Recover project",
                      f"{path.name} has unsaved changes from a session that did not end normally. "
                      "Recover them?", QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No, parent)
    return box.exec() == QMessageBox.StandardButton.Yes


class FileDialogs:
    """Open / save / folder dialogs with a remembered start folder per kind.

    Parameters
    ----------
    settings : QSettings
        Where the folders are kept (the window's state settings).
    project_path : callable () -> Path or None
        The open project's file (None: untitled).
    parent : QWidget, optional
        The dialogs' parent window.
    """

    def __init__(self, settings: QSettings, project_path: Callable[[], Path | None],
                 parent: QWidget | None = None) -> None:
        self.settings = settings
        self.project_path = project_path
        self.parent = parent

    @staticmethod
    def _check(kind: str) -> str:
        if kind not in KINDS:
            raise ValueError(f"unknown file kind {kind!r} (one of {', '.join(KINDS)})")
        return kind

    def _current_project(self) -> Path | None:
        p = self.project_path()
        return None if p is None else Path(p).resolve()

    def start_dir(self, kind: str) -> Path:
        """The folder a ``kind`` dialog starts in (see the module docstring)."""
        self._check(kind)
        last = str(self.settings.value(f"dialogs/{kind}", "") or "")
        chosen_for = str(self.settings.value(f"dialogs/{kind}_project", "") or "")
        project = self._current_project()
        last_ok = bool(last) and Path(last).is_dir()
        if last_ok and (kind in UNBOUND_KINDS or project is None or chosen_for == str(project)):
            return Path(last)
        if project is not None and project.parent.is_dir():
            return project.parent
        return Path(last) if last_ok else Path.home()

    def remember(self, kind: str, path) -> None:
        """Record the folder of ``path`` (a file, or a folder for ``import``) for ``kind``."""
        self._check(kind)
        p = Path(path)
        folder = p if p.is_dir() else p.parent
        project = self._current_project()
        self.settings.setValue(f"dialogs/{kind}", str(folder.resolve()))
        self.settings.setValue(f"dialogs/{kind}_project", "" if project is None else str(project))
        self.settings.sync()

    def open_file(self, kind: str, title: str, filters: str) -> Path | None:
        """Ask for an existing file; None when cancelled."""
        path, _ = QFileDialog.getOpenFileName(self.parent, title, str(self.start_dir(kind)), filters)
        if not path:
            return None
        self.remember(kind, path)
        return Path(path)

    def save_file(self, kind: str, title: str, name: str, filters: str) -> tuple[Path, str] | None:
        """Ask where to write a file, offering ``name`` in the start folder; returns the path
        and the chosen filter, None when cancelled."""
        path, chosen = QFileDialog.getSaveFileName(self.parent, title, str(self.start_dir(kind) / name), filters)
        if not path:
            return None
        self.remember(kind, path)
        return Path(path), chosen

    def folder(self, kind: str, title: str) -> Path | None:
        """Ask for a folder; None when cancelled."""
        path = QFileDialog.getExistingDirectory(self.parent, title, str(self.start_dir(kind)))
        if not path:
            return None
        self.remember(kind, path)
        return Path(path)

    def floor_plan(self) -> tuple[Path, float] | None:
        """Ask for a floor plan image (kind ``scene``) and its metres per pixel; None when cancelled."""
        path = self.open_file("scene", "Import floor plan / photo",
                              "Images (*.png *.jpg *.jpeg *.bmp *.tif *.tiff);;All files (*)")
        if path is None:
            return None
        m, ok = QInputDialog.getDouble(self.parent, "Floor plan scale", f"Metres per pixel of {path.name}:",
                                       0.01, 1e-6, 100.0, 6)
        return (path, float(m)) if ok else None

    def scene_mesh(self) -> tuple[Path, float, str] | None:
        """Ask for a mesh file (kind ``scene``), its scale to metres and up axis; None when cancelled."""
        path = self.open_file("scene", "Import scene mesh",
                              "Meshes (*.obj *.ply *.stl *.vtk *.vtp *.glb *.gltf);;All files (*)")
        if path is None:
            return None
        scale, ok = QInputDialog.getDouble(self.parent, "Mesh scale", "Metres per mesh unit:", 1.0, 1e-9, 1e6, 6)
        if not ok:
            return None
        up, ok = QInputDialog.getItem(self.parent, "Mesh up axis", "Up axis of the file:", ["y", "z"], 0, False)
        return (path, float(scale), str(up)) if ok else None
