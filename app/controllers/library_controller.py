"""The motion library behind the window: imports, the CMU download, reloads, the user library.

:class:`LibraryController` runs imports (:class:`~sketchanim.app.workers.ImportWorker`, with a
progress dialog) and the CMU download (``sketchanim library download-cmu`` as a child process,
:class:`~sketchanim.app.workers.CommandWorker`) into :attr:`LibraryController.import_target`
(the user's own database, never the starter library's). When one ends, the library imports went
to is read again on a worker thread (:class:`~sketchanim.app.workers.LibraryLoader`); the window
keeps querying the library it shows until :attr:`LibraryController.reloaded` (the same library,
new state applied) or :attr:`LibraryController.switched` (another library to show) fires.
"""

from __future__ import annotations

import logging
import traceback
from pathlib import Path
from typing import Callable

from PyQt6.QtCore import QObject, Qt, pyqtSignal
from PyQt6.QtWidgets import QProgressDialog, QWidget

from sketchanim.app.errors import readable
from sketchanim.app.workers import CommandWorker, ImportWorker, LibraryLoader
from sketchanim.storage.library import DatabaseChoice

log = logging.getLogger("sketchanim.app")

__all__ = ["LibraryController"]


class LibraryController(QObject):
    """Imports, downloads and background reloads of the window's library.

    Parameters
    ----------
    current : callable () -> Library
        The library the window shows now.
    choice : DatabaseChoice, optional
        How the library was chosen (where imports go).
    audit : callable (action: str, params: dict) -> None
        Receives ``library.import`` when an import ends.
    parent : QWidget, optional
        The window (parent of the progress dialog).

    Attributes
    ----------
    last_import_message : str or None
        The summary of the last import.
    closing : bool
        Set by :meth:`shutdown`: a library read after it is closed at once.

    Signals
    -------
    reloaded()
        The current library was read again and its new state applied.
    switched(object)
        Another library (the user's, after the first import) is ready to be shown.
    loading(str)
        A background read started (the library's path).
    read_done()
        A background read ended (whatever it gave).
    message(str, int)
        A status line and how long to show it (ms).
    error(str, str)
        A failure for the person, and its detail for the log.
    """

    reloaded = pyqtSignal()
    switched = pyqtSignal(object)
    loading = pyqtSignal(str)
    read_done = pyqtSignal()
    message = pyqtSignal(str, int)
    error = pyqtSignal(str, str)

    def __init__(self, current: Callable[[], object], choice: DatabaseChoice | None,
                 audit: Callable[[str, dict], None], parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.current = current
        self.choice = choice
        self.audit = audit
        self.show_error_dialogs = True
        self.last_import_message: str | None = None
        self.closing = False
        self._loader: LibraryLoader | None = None
        self._reload_again = False
        self._import: ImportWorker | None = None
        self._progress: QProgressDialog | None = None
        self._download: CommandWorker | None = None
        self._download_last = ""

    @property
    def import_target(self) -> Path:
        """The database imports go to: the user's own (never the starter library's)."""
        if self.choice is not None:
            return self.choice.user_path
        return self.current().path

    @property
    def is_loading(self) -> bool:
        """A library is being read in the background to replace or refresh the one shown."""
        return self._loader is not None

    # -- imports ----------------------------------------------------------------------------------

    def start_import(self, paths, jobs: int = 1) -> ImportWorker:
        """Import files / folders into :attr:`import_target` in the background, with progress."""
        if self._import is not None and self._import.isRunning():
            raise RuntimeError("an import is already running")
        w = ImportWorker(self.import_target, paths, jobs, self)
        dlg = QProgressDialog("Importing motion files...", "Cancel", 0, 0, self.parent())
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
            self.error.emit(f"Import failed: {error}", "")
            return
        n_ok, failed = len(report.imported), report.failed
        self.audit("library.import", {"target": str(self.import_target), "imported": n_ok,
                                      "present": len(report.present), "failed": len(failed), "cancelled": cancelled})
        msg = f"Imported {n_ok} files" + (f", {len(report.present)} already there" if report.present else "")
        if cancelled:
            msg += " (cancelled: the files imported so far are kept)"
        if failed:
            msg += f"; {len(failed)} failed: " + "; ".join(o.reason for o in failed[:3])
            log.warning("import failures:\n%s", "\n".join(o.reason for o in failed))
        self.last_import_message = msg
        self.switch_to_user_library()
        self.message.emit(msg, 15000)
        if failed and self.show_error_dialogs:
            self.error.emit(msg, "")

    # -- background reads -----------------------------------------------------------------------

    def switch_to_user_library(self) -> None:
        """Read the library imports went to, on a worker thread; the window keeps running and
        querying the current library until it is swapped in."""
        if self.closing:
            return
        if self._loader is not None:  # another import ended meanwhile: read once more after this
            self._reload_again = True
            return
        target = self.import_target
        lib = self.current()
        loader = LibraryLoader(target, lib if lib.path == target else None, self)
        loader.loaded.connect(lambda state, new, error: self._library_loaded(loader, state, new, error))
        self._loader = loader
        self.loading.emit(str(target))
        loader.start()

    def _library_loaded(self, loader: LibraryLoader, state, lib, error: str) -> None:
        loader.wait()
        loader.deleteLater()
        self._loader = None
        target = loader.path
        if self.closing:  # read while the window closed: nobody will use it
            if lib is not None:
                lib.close()
            return
        try:
            if error:
                self.error.emit(f"Cannot open the library {target}: {error}", "")
            elif state is not None:
                if loader.library is self.current():
                    loader.library.apply_state(state)
                    self.reloaded.emit()
                else:  # the window changed libraries meanwhile: read the one it has now
                    self._reload_again = True
            elif lib.n_clips == 0:
                lib.close()
            else:
                if self.choice is not None:
                    self.choice = DatabaseChoice(target, False, False, target)
                self.switched.emit(lib)
        except Exception as exc:
            self.error.emit(f"Cannot open the library {target}: {readable(exc)}", traceback.format_exc())
        self.read_done.emit()
        if self._reload_again:
            self._reload_again = False
            self.switch_to_user_library()

    # -- the CMU download -------------------------------------------------------------------------

    def download_cmu(self) -> None:
        """Run ``sketchanim library download-cmu --db <user db>`` in the background."""
        if self._download is not None:
            self.message.emit("The CMU download is already running", 5000)
            return
        w = CommandWorker(["library", "download-cmu", "--db", str(self.import_target)], self)
        self._download_last = ""
        w.line.connect(self._download_line)
        w.finished.connect(self._download_finished)
        self._download = w
        w.start()
        self.message.emit("Downloading the CMU collection...", 10000)

    def _download_line(self, s: str) -> None:
        self._download_last = s
        self.message.emit(f"CMU: {s}", 10000)
        log.info("download-cmu: %s", s)

    def _download_finished(self, code: int) -> None:
        self._download = None
        if code == 0:
            self.message.emit("CMU collection downloaded and imported", 10000)
            self.switch_to_user_library()
        else:
            last = self._download_last
            self.error.emit(f"The CMU download did not finish (exit code {code})"
                            + (f": {last}" if last else "") + ". Running it again resumes it; details in the log file.",
                            "")

    @property
    def downloading(self) -> bool:
        return self._download is not None

    # -- closing ----------------------------------------------------------------------------------

    def shutdown(self) -> None:
        """The window closes: cancel the import, stop the download, wait for a read."""
        if self._import is not None and self._import.isRunning():
            self._import.cancel()
            self._import.wait(30000)
        if self._download is not None:
            self._download.stop()
        self.closing = True
        if self._loader is not None:
            self._loader.wait(60000)
