"""The motion library behind the window: imports, the CMU download, reloads, the user library.

:class:`LibraryController` runs imports (:class:`~sketchanim.app.workers.ImportWorker`, with a
progress dialog) and the CMU download (``sketchanim library download-cmu`` as a child process,
:class:`~sketchanim.app.workers.CommandWorker`) into :attr:`LibraryController.import_target`
(the user's own database, never the starter library's). When one ends, the library imports went
to is read again on a worker thread (:class:`~sketchanim.app.workers.LibraryLoader`); the window
keeps querying the library it shows until :attr:`LibraryController.reloaded` (the same library,
new state applied) or :attr:`LibraryController.switched` (another library to show) fires.

An import's message lists every failure (:func:`failure_lines`). Files that failed because their
skeleton could not be mapped are imported again (:class:`MappedImportWorker`) with the mapping
saved for their skeleton (:mod:`sketchanim.storage.mappings_store`); for a skeleton with none the
mapping dialog (:class:`~sketchanim.app.mapping_dialog.MappingDialog`) opens, and its OK saves the
mapping and imports that skeleton's files with it.
"""

from __future__ import annotations

import logging
import traceback
from pathlib import Path
from typing import Callable

import numpy as np
from PyQt6.QtCore import QObject, Qt, QThread, pyqtSignal
from PyQt6.QtWidgets import QProgressDialog, QWidget

from sketchanim.app.errors import readable
from sketchanim.app.models.mapping_model import is_mapping_failure
from sketchanim.app.workers import CommandWorker, ImportWorker, LibraryLoader
from sketchanim.storage.library import DatabaseChoice

log = logging.getLogger("sketchanim.app")

__all__ = ["MAX_LISTED_FAILURES", "LibraryController", "MappedImportWorker", "failure_lines"]

MAX_LISTED_FAILURES = 25  # beyond this many, the message counts the rest (all are in the log file)


def failure_lines(reasons: list[str]) -> str:
    """Every failure of an import, one indented line each (at most :data:`MAX_LISTED_FAILURES`,
    then how many more the log file holds)."""
    shown = [f"  {r}" for r in reasons[:MAX_LISTED_FAILURES]]
    if len(reasons) > MAX_LISTED_FAILURES:
        shown.append(f"  ... and {len(reasons) - MAX_LISTED_FAILURES} more (all in the log file)")
    return "\n".join(shown)


class MappedImportWorker(QThread):
    """Files whose skeleton the heuristics could not map, imported again with a joint mapping.

    For each file: the ``mapping`` given, else the one saved for its skeleton
    (:func:`sketchanim.storage.mappings_store.find_mapping`); a file with one is imported with it,
    a file with none is handed back, read, for the mapping dialog.

    Signals
    -------
    done(object, object, object)
        ``(outcomes: [FileOutcome], unmapped: [(path, Skeleton, positions [F, J, 3])],
        notes: [str])``; notes are one-line problems (an unreadable mapping store).
    """

    done = pyqtSignal(object, object, object)

    def __init__(self, db_path, paths, mapping: dict | None = None, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.db_path, self.paths, self.mapping = db_path, [str(p) for p in paths], mapping

    def run(self) -> None:
        from sketchanim.core.skeleton import world_positions
        from sketchanim.storage.db import Database
        from sketchanim.storage.importer import import_paths
        from sketchanim.storage.loader import read_source
        from sketchanim.storage.mappings_store import MappingStoreError, find_mapping

        outcomes, unmapped, notes = [], [], []
        try:
            for path in self.paths:
                mapping = self.mapping
                if mapping is None:
                    try:
                        src = read_source(path)
                        mapping = find_mapping(src.skeleton.names)
                    except MappingStoreError as exc:
                        notes.append(f"{exc} (the saved mappings are not used)")
                        mapping = None
                    except (ValueError, OSError) as exc:  # it failed to import for this reason too
                        notes.append(str(exc))
                        continue
                    if mapping is None:
                        world = world_positions(src.motion)
                        if len(world) > 240:  # the heuristics measure a sample of the take
                            world = world[np.linspace(0, len(world) - 1, 240).round().astype(int)]
                        unmapped.append((path, src.skeleton, world))
                        continue
                with Database.open(self.db_path) as db:
                    outcomes.extend(import_paths(db, [path], mapping=dict(mapping)).outcomes)
        except Exception as exc:  # noqa: BLE001 - the window reports it; the files imported so far stay
            log.error("mapped import failed:\n%s", traceback.format_exc())
            notes.append(f"the import with a joint mapping failed: {type(exc).__name__}: {exc}")
        self.done.emit(outcomes, unmapped, notes)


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
        self.ask_mappings = True  # a file that cannot be mapped opens the mapping dialog
        self.mapping_dialog = None  # the MappingDialog shown, if any
        self.last_import_message: str | None = None
        self._mapped: list[MappedImportWorker] = []  # running
        self._to_ask: list = []  # (key, [(path, Skeleton, positions)]) waiting for the dialog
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
        status = msg
        if failed:
            msg += f"; {len(failed)} failed:\n" + failure_lines([o.reason for o in failed])
            status += f"; {len(failed)} failed (each listed in the import message and the log file)"
            log.warning("import failures:\n%s", "\n".join(o.reason for o in failed))
        self.last_import_message = msg
        self.switch_to_user_library()
        self.message.emit(status, 15000)
        if failed and self.show_error_dialogs:
            self.error.emit(msg, "")
        unmapped = [o.path for o in failed if is_mapping_failure(o.reason)]
        if unmapped and self.ask_mappings and not cancelled:
            self.map_files(unmapped)

    # -- files that cannot be mapped -----------------------------------------------------------

    def map_files(self, paths, mapping: dict | None = None) -> MappedImportWorker:
        """Import ``paths`` again with a joint mapping, in the background: ``mapping`` when given,
        else the one saved for each file's skeleton; files with none open the mapping dialog
        (one per skeleton), whose OK saves the mapping and imports them with it."""
        w = MappedImportWorker(self.import_target, paths, mapping, self)
        w.done.connect(lambda outcomes, unmapped, notes: self._mapped_done(w, outcomes, unmapped, notes))
        self._mapped.append(w)
        w.start()
        return w

    def _mapped_done(self, worker: MappedImportWorker, outcomes, unmapped, notes) -> None:
        worker.wait()
        worker.deleteLater()
        if worker in self._mapped:
            self._mapped.remove(worker)
        if self.closing:
            return
        from sketchanim.storage.mappings_store import skeleton_key

        ok = [o for o in outcomes if o.status == "imported"]
        failed = [o.reason for o in outcomes if o.status == "failed"] + list(notes)
        if ok:
            self.message.emit(f"Imported {len(ok)} files with a joint mapping", 15000)
            self.switch_to_user_library()
        if failed:
            self.error.emit(f"{len(failed)} files did not import with a joint mapping:\n" + failure_lines(failed), "")
        groups: dict[str, list] = {}
        for item in unmapped:
            groups.setdefault(skeleton_key(item[1].names), []).append(item)
        self._to_ask.extend(groups.items())
        if self.mapping_dialog is None:
            self._ask_next()

    def _ask_next(self) -> None:
        from sketchanim.app.mapping_dialog import MappingDialog
        from sketchanim.app.models.mapping_model import MappingModel

        if not self._to_ask or self.closing:
            return
        _, files = self._to_ask.pop(0)
        path, skeleton, world = files[0]
        dlg = MappingDialog(MappingModel(skeleton, world, source=path), len(files), self.parent())
        dlg.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        dlg.setWindowModality(Qt.WindowModality.WindowModal)
        dlg.accepted.connect(lambda: self._mapping_accepted(dlg, [f[0] for f in files]))
        dlg.finished.connect(lambda _: self._dialog_closed(dlg))
        self.mapping_dialog = dlg
        dlg.open()

    def _mapping_accepted(self, dlg, paths: list[str]) -> None:
        from sketchanim.storage.mappings_store import MappingStoreError, save_mapping

        mapping = dlg.model.mapping()
        try:
            where = save_mapping(dlg.model.names, mapping, source=dlg.model.source)
        except (MappingStoreError, OSError) as exc:  # the files are imported with it all the same
            self.error.emit(f"The joint mapping is used but not saved: {exc}", "")
        else:
            log.info("joint mapping saved in %s for %s", where, dlg.model.source)
        self.map_files(paths, mapping)

    def _dialog_closed(self, dlg) -> None:
        if self.mapping_dialog is dlg:
            self.mapping_dialog = None
        self._ask_next()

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
        for w in list(self._mapped):
            w.wait(30000)
        self.closing = True
        if self._loader is not None:
            self._loader.wait(60000)
