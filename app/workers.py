"""Background work for the window: queries, imports and the CMU download.

Queries (:class:`QueryRunner`)
    One :class:`~sketchanim.core.sketchquery.SketchQuery` at a time is answered by
    :meth:`Library.query <sketchanim.storage.library.Library.query>` (the one query path of the
    window, the command line and the benches) on a :class:`QThreadPool` thread; a query asked
    for while one is running replaces any query still waiting (only the newest sketch matters),
    and the window's :class:`~sketchanim.app.models.results_model.ResultsModel` drops answers
    of older generations. The UI keeps running during a query (the kernels release the GIL).
    The warm-up that compiles the matching kernels (:meth:`QueryRunner.warm_up`) runs on a thread
    of its own, so that queries asked for meanwhile are answered at once (by the numpy reference
    until the kernels are ready: :meth:`Library.query <sketchanim.storage.library.Library.query>`
    with ``engine=None``) instead of waiting about 40 s on a fresh installation. While it
    has nothing to do, the query thread fills the library's clip cache in short steps
    (:meth:`Library.prefetch <sketchanim.storage.library.Library.prefetch>`, about 5 ms each),
    so that the frame refinement of the person's queries finds the clips in memory; a query
    asked for meanwhile waits for the step in progress only.

Library reloads (:class:`LibraryLoader`)
    Reads a library's new state (clips, snapshots, matcher index) after an import on a
    :class:`QThread`; the window swaps it in when it is complete.

Imports (:class:`ImportWorker`)
    A :class:`QThread` that runs :func:`sketchanim.storage.importer.import_paths` on its own
    database connection (SQLite connections belong to one thread), reporting every file's
    outcome. Cancelling stops after the file being committed: each file is its own
    transaction, so what was imported stays.

Download (:class:`CommandWorker`)
    Runs a ``sketchanim`` subcommand (``library download-cmu``) as a child process
    (:class:`QProcess`), streaming its output lines.
"""

from __future__ import annotations

import logging
import sys
import traceback
from dataclasses import dataclass

from PyQt6.QtCore import QObject, QProcess, QRunnable, QThread, QThreadPool, pyqtSignal
from sketchanim.core.match import MatchError
from sketchanim.core.pose2d import Pose2DError

log = logging.getLogger("sketchanim.app")


WARM_UP = -1  # the generation of the runner's warm-up request (never shown)
PREFETCH = -2  # the generation of a cache prefetch step (never shown)
PREFETCH_STEP_S = 0.005


@dataclass(frozen=True)
class QueryRequest:
    """One job for the query thread: ``query`` is None for the warm-up and prefetch steps."""

    generation: int
    query: object = None  # SketchQuery


class _QuerySignals(QObject):
    done = pyqtSignal(int, object)  # generation, QueryOutcome
    failed = pyqtSignal(int, str, bool)  # generation, message, expected (a MatchError)


class _QueryTask(QRunnable):
    def __init__(self, library, request: QueryRequest, signals: _QuerySignals) -> None:
        super().__init__()
        self.library, self.request, self.signals = library, request, signals
        self.setAutoDelete(True)

    def run(self) -> None:
        r = self.request
        try:
            if r.generation == WARM_UP:
                outcome = self.library.warm_up()
            elif r.generation == PREFETCH:
                outcome = bool(self.library.prefetch(PREFETCH_STEP_S))
            else:
                outcome = self.library.query(r.query)
        except (MatchError, Pose2DError) as exc:
            self._emit("failed", r.generation, str(exc), True)
        except Exception as exc:  # reported to the user by the window, with the traceback logged
            log.error("query failed:\n%s", traceback.format_exc())
            self._emit("failed", r.generation, f"the query failed: {type(exc).__name__}: {exc}", False)
        else:
            self._emit("done", r.generation, outcome)

    def _emit(self, name: str, *args) -> None:
        # The window may have been closed (and its runner's signal object deleted) while this
        # query ran: the answer has no one to go to, which is not an error worth a crash.
        try:
            getattr(self.signals, name).emit(*args)
        except RuntimeError:
            log.debug("query answer dropped: its receiver was deleted")


class QueryRunner(QObject):
    """Runs library queries off the UI thread, newest request first.

    Signals
    -------
    finished(int, object)
        ``(generation, QueryOutcome)``.
    failed(int, str, bool)
        ``(generation, message, expected)``; ``expected`` for sketches that cannot be matched
        yet (too few bones) rather than errors.
    busy_changed(bool)
        :attr:`busy` changed: True when a query (or the warm-up) is asked for with none
        running or waiting, False when the last one has answered.
    warmed(float)
        The warm-up (:meth:`warm_up`) finished after so many seconds.
    prefetched()
        The library's clip cache is as full as it gets (no more prefetch steps).
    """

    finished = pyqtSignal(int, object)
    warmed = pyqtSignal(float)
    failed = pyqtSignal(int, str, bool)
    busy_changed = pyqtSignal(bool)
    prefetched = pyqtSignal()

    def __init__(self, library, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.library = library
        self.pool = QThreadPool(self)
        self.pool.setMaxThreadCount(1)
        # one thread for the window's life: its database connection remembers which clips passed
        # the motion check (storage.db_reads), and prefetch checks ahead only once
        self.pool.setExpiryTimeout(-1)
        self.warm_pool = QThreadPool(self)  # the warm-up's own thread: queries never wait for it
        self.warm_pool.setMaxThreadCount(1)
        self._warming = False
        self._running: QueryRequest | None = None  # a query, on the pool thread
        self._pending: QueryRequest | None = None  # the newest request waiting
        self._stepping = False  # a prefetch step is on the pool thread
        self._step_library = None  # the library that step runs on
        self._prefetch = False  # more prefetch steps wanted
        self._busy = False
        self._stopped = False
        self._signals = _QuerySignals()
        self._signals.done.connect(self._on_done)
        self._signals.failed.connect(self._on_failed)
        self.n_started = 0
        self.n_superseded = 0
        self.n_prefetch_steps = 0

    @property
    def busy(self) -> bool:
        """A query is running or waiting; the warm-up and prefetch steps do not count."""
        return self._running is not None or self._pending is not None

    @property
    def warming(self) -> bool:
        """The warm-up (:meth:`warm_up`) is running."""
        return self._warming

    def _update_busy(self) -> None:
        if self.busy != self._busy:
            self._busy = self.busy
            self.busy_changed.emit(self._busy)

    def submit(self, generation: int, query) -> None:
        """Ask for ``library.query(query)`` (a :class:`~sketchanim.core.sketchquery.SketchQuery`,
        immutable, so the query thread reads it safely); supersedes a request still waiting.
        Its answer comes as :attr:`finished` ``(generation, QueryOutcome)``."""
        self._ask(QueryRequest(int(generation), query))

    def warm_up(self) -> None:
        """Compile the matching kernels now (:meth:`Library.warm_up`), on the warm-up's own thread.

        Queries asked for meanwhile run on the query thread beside it (the library answers them
        by the numpy reference while the kernels compile); its answer is not a result and goes
        to :attr:`warmed`, never to :attr:`finished`. Once it is done the runner starts
        prefetching (:meth:`start_prefetch`). Asked again while it runs: nothing more.
        """
        if self._warming or self._stopped:
            return
        self._warming = True
        self.warm_pool.start(_QueryTask(self.library, QueryRequest(WARM_UP), self._signals))

    def set_library(self, library) -> None:
        """Run the next queries on ``library`` (one running keeps its own); prefetching restarts."""
        self.library = library
        self.start_prefetch()

    def start_prefetch(self) -> None:
        """Fill the library's clip cache in steps whenever no query runs or waits (see the module
        docstring); a library without a ``prefetch`` method is left alone."""
        self._prefetch = callable(getattr(self.library, "prefetch", None))
        self._dispatch()

    def _ask(self, req: QueryRequest) -> None:
        if self._pending is not None:
            self.n_superseded += 1
        self._pending = req
        self._dispatch()
        self._update_busy()

    def _dispatch(self) -> None:
        # the pool has one thread: start something only when nothing is on it
        if self._running is not None or self._stepping or self._stopped:
            return
        if self._pending is not None:
            req, self._pending = self._pending, None
            self._running = req
            self.n_started += 1
            self.pool.start(_QueryTask(self.library, req, self._signals))
        elif self._prefetch:
            self._stepping = True
            self._step_library = self.library
            self.n_prefetch_steps += 1
            self.pool.start(_QueryTask(self.library, QueryRequest(PREFETCH), self._signals))

    def _finish(self) -> None:
        self._dispatch()
        self._update_busy()

    def _on_done(self, generation: int, outcome) -> None:
        if generation == PREFETCH:
            self._stepping = False
            # "nothing more" from a step on a library replaced meanwhile says nothing of this one
            if not outcome and self._prefetch and self._step_library is self.library:
                self._prefetch = False
                self.prefetched.emit()
            self._finish()
            return
        if generation == WARM_UP:
            self._warming = False
            self.warmed.emit(float(outcome))
            self.start_prefetch()
            return
        self._running = None
        self._finish()
        self.finished.emit(generation, outcome)

    def _on_failed(self, generation: int, message: str, expected: bool) -> None:
        if generation == PREFETCH:  # e.g. the database went away: stop; queries will say why
            log.warning("clip prefetch stopped: %s", message)
            if self._step_library is self.library:
                self._prefetch = False
            self._stepping = False
            self._finish()
            return
        if generation == WARM_UP:  # logged by the task; the person's own queries will report it
            self._warming = False
            log.warning("matching warm-up failed: %s", message)
            self.start_prefetch()
            return
        self._running = None
        self._finish()
        self.failed.emit(generation, message, expected)

    def wait(self, msecs: int = 30000) -> bool:
        """Block until the query thread and the warm-up are idle (for shutdown and tests);
        prefetching stops."""
        self._prefetch = False
        done = self.pool.waitForDone(msecs)
        return self.warm_pool.waitForDone(msecs) and done

    def stop(self, msecs: int = 30000) -> bool:
        """Start nothing more (the window is closing) and wait for what runs (:meth:`wait`)."""
        self._stopped = True
        self._pending = None
        return self.wait(msecs)


class LibraryLoader(QThread):
    """Reads a library's state in the background: the window's reload after an import.

    Parameters
    ----------
    path : path
        The database.
    library : Library, optional
        When given (the window's library is this database), only its new state is read
        (:meth:`Library.load_state`) and handed over for :meth:`Library.apply_state`;
        otherwise a new :class:`Library` of ``path`` is opened.

    Signals
    -------
    loaded(object, object, str)
        ``(LibraryState or None, Library or None, error message or "")``, exactly one of the
        three given; a state or library is complete (never half-built).
    """

    loaded = pyqtSignal(object, object, str)

    def __init__(self, path, library=None, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.path = path
        self.library = library

    def run(self) -> None:
        from sketchanim.storage.library import Library, LibraryError

        try:
            if self.library is not None:
                self.loaded.emit(self.library.load_state(), None, "")
            else:
                self.loaded.emit(None, Library(self.path), "")
        except LibraryError as exc:
            self.loaded.emit(None, None, str(exc))
        except Exception as exc:
            log.error("library reload failed:\n%s", traceback.format_exc())
            self.loaded.emit(None, None, f"{type(exc).__name__}: {exc}")


class ImportCancelled(Exception):
    """Raised inside the import's outcome callback to stop it after the current file."""


class ImportWorker(QThread):
    """Imports files and folders into a database in a background thread.

    Parameters
    ----------
    db_path : path
        The database to write (opened in the worker thread).
    paths : list of paths
        Files and folders.
    jobs : int
        Loader processes.

    Signals
    -------
    started_files(int)
        The number of files found (after discovery).
    file_done(int, str, str)
        ``(files done so far, path, status)`` per file (``imported``, ``present``, ``failed``).
    finished_report(object, bool, str)
        ``(ImportReport or None, cancelled, error message or "")``.
    """

    started_files = pyqtSignal(int)
    file_done = pyqtSignal(int, str, str)
    finished_report = pyqtSignal(object, bool, str)

    def __init__(self, db_path, paths, jobs: int = 1, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.db_path = db_path
        self.paths = [str(p) for p in paths]
        self.jobs = int(jobs)
        self._cancel = False
        self.report = None

    def cancel(self) -> None:
        """Stop after the file being committed (what is imported stays)."""
        self._cancel = True

    def run(self) -> None:
        from sketchanim.storage.db import Database, DatabaseError
        from sketchanim.storage.importer import ImportReport, ImportUsageError, discover, import_paths

        done = 0
        report = ImportReport()

        def on_outcome(o) -> None:
            nonlocal done
            done += 1
            report.outcomes.append(o)
            self.file_done.emit(done, o.path, o.status)
            if self._cancel:
                raise ImportCancelled()

        try:
            items, _ = discover(self.paths)
            self.started_files.emit(len(items))
            with Database.open(self.db_path) as db:
                try:
                    r = import_paths(db, self.paths, jobs=self.jobs, on_outcome=on_outcome)
                    report = r
                except ImportCancelled:
                    self.report = report
                    self.finished_report.emit(report, True, "")
                    return
        except (ImportUsageError, DatabaseError, OSError) as exc:
            self.finished_report.emit(None, False, str(exc))
            return
        except Exception as exc:
            log.error("import failed:\n%s", traceback.format_exc())
            self.finished_report.emit(None, False, f"the import failed: {type(exc).__name__}: {exc}")
            return
        self.report = report
        self.finished_report.emit(report, False, "")


class CommandWorker(QObject):
    """Runs ``sketchanim ARGS...`` as a child process (the same Python), streaming its output.

    Signals
    -------
    line(str)
        Each line of output (stdout and stderr merged).
    finished(int)
        The exit code (-1 when it could not start or crashed).
    """

    line = pyqtSignal(str)
    finished = pyqtSignal(int)

    def __init__(self, args: list[str], parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.args = list(args)
        self.proc = QProcess(self)
        self.proc.setProcessChannelMode(QProcess.ProcessChannelMode.MergedChannels)
        self.proc.readyReadStandardOutput.connect(self._read)
        self.proc.finished.connect(self._finished)
        self.proc.errorOccurred.connect(self._error)
        self._buf = b""
        self._done = False

    def start(self) -> None:
        self.proc.start(sys.executable, ["-m", "sketchanim", *self.args])

    def stop(self) -> None:
        if self.proc.state() != QProcess.ProcessState.NotRunning:
            self.proc.terminate()

    def _read(self) -> None:
        self._buf += bytes(self.proc.readAllStandardOutput())
        *lines, self._buf = self._buf.replace(b"\r", b"\n").split(b"\n")
        for ln in lines:
            if ln.strip():
                self.line.emit(ln.decode("utf-8", "replace"))

    def _finished(self, code: int, status) -> None:
        if self._done:
            return
        self._done = True
        if self._buf.strip():
            self.line.emit(self._buf.decode("utf-8", "replace"))
        crashed = status == QProcess.ExitStatus.CrashExit
        self.finished.emit(-1 if crashed else int(code))

    def _error(self, err) -> None:
        if err == QProcess.ProcessError.FailedToStart and not self._done:
            self._done = True
            self.line.emit(f"could not start {sys.executable} -m sketchanim {' '.join(self.args)}")
            self.finished.emit(-1)
