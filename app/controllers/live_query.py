"""The live query: every finished stroke of the key poses asks the library, and the answer is shown.

:class:`LiveQuery` follows a :class:`~sketchanim.app.models.keypose_model.KeyPoseSet` (the
window's key-pose pages). After every change that is not a stroke being drawn (a body stroke, a
motion or rotation curve, a curve re-attached, a key pose added, moved or removed) it builds
the :class:`~sketchanim.core.sketchquery.SketchQuery` of all pages (``KeyPoseSet.query``) and
hands it to its :class:`~sketchanim.app.workers.QueryRunner`, numbered by the
:class:`~sketchanim.app.models.results_model.ResultsModel`'s generation counter. The answer
(the library's :class:`~sketchanim.storage.results.QueryOutcome`, as it is) goes to the
results model; an older generation's answer arriving late is dropped there. Each answer shown
is recorded in the project's :class:`~sketchanim.app.models.query_log.QueryLog` and in the
audit log (``query.run``), so a block added from one of its results can name it
(:meth:`LiveQuery.link`).

Latency: :attr:`LiveQuery.last_latency_ms` is the time from the change (the pen-up) to the
results' previews being on screen (the window calls :meth:`LiveQuery.previews_rendered` when
they are), :attr:`LiveQuery.last_latency_stamps` its ``perf_counter`` stamps: ``pen_up`` (the
change arrived), ``submitted`` (the query built and asked for), ``answered`` (the answer back
on this thread) and ``shown``.

The matching engine's kernels are compiled (or loaded from numba's cache) on a thread of their
own by :meth:`LiveQuery.warm_up`, while the person starts drawing; until they are ready the
library answers by the numpy reference (same results, no compile: about 0.1 s on the starter
library; a library over ``REFERENCE_MAX_SNAPSHOTS`` snapshots waits for the kernels).
:attr:`LiveQuery.engine_ready_s` says when the kernels were ready, :attr:`LiveQuery.engine` which
path gave the answer shown, and ``engine_status`` tells the person which path answered and when
the fast one takes over.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from PyQt6.QtCore import QObject, QTimer, pyqtSignal
from sketchanim.app.workers import QueryRunner
from sketchanim.storage.query_engine import COMPILE_NOTE, REFERENCE_MAX_SNAPSHOTS

from sketchanim.numba_cache import cache_status

__all__ = ["DRAW_PROMPT", "N_OUTCOMES_KEPT", "LiveQuery"]

DRAW_PROMPT = "Draw the spine first: results appear after every stroke."
N_OUTCOMES_KEPT = 8  # recent answers a chosen result is looked up in (the pose panel may lag one)
ENGINE_PENDING_MS = 1500  # a warm-up still running after this tells the person why results wait
#: the status line while the numpy reference answers
REFERENCE_NOTE = f"Answered by the numpy reference while the fast kernels compile ({COMPILE_NOTE})"

log = logging.getLogger("sketchanim.app")


def _pose_params(pose) -> dict:
    """The audit's record of a 2D pose: its joints, rounded to 0.01 px."""
    joints = pose.to_dict()["joints"]
    return {"joints": sorted(joints), "pose": {k: [round(float(v[0]), 2), round(float(v[1]), 2)]
                                                for k, v in joints.items()}}


class LiveQuery(QObject):
    """Queries the library after every stroke and shows the newest answer.

    Parameters
    ----------
    library : Library
        What is searched (:meth:`set_library` switches).
    keyposes : KeyPoseSet
        The key poses drawn; its ``changed`` starts a query.
    results_model : ResultsModel
        Where answers go (``set_outcome``: the outcome as it is).
    log : QueryLog
        Every answer shown is recorded there.
    audit : callable (action: str, params: dict) -> None
        Receives ``query.run`` with the query's parameters and its answer.
    parent : QObject, optional
    top_k : int
        Results per query.

    Attributes
    ----------
    runner : QueryRunner
        The query thread (its ``busy_changed`` / ``warmed`` are the window's to follow).
    outcome : QueryOutcome or None
        The answer shown, None before the first or after the results were cleared.
    last_latency_ms : float or None
    last_latency_stamps : dict of str to float
    engine_ready_s : float or None
        Seconds the engine's warm-up took, None until it is done.
    engine : str or None
        Which implementation answered the answer shown last (``QueryOutcome.engine``: ``"fast"``
        or ``"reference"``), None before the first.

    Signals
    -------
    results_shown(int, float)
        ``(generation, latency ms from the pen-up)`` once new results' previews are on screen.
    message(str)
        A line for the status bar: why there are no results yet (too few bones...).
    error(str)
        A query failed unexpectedly (the traceback is logged by the runner).
    engine_status(str, int)
        A status line about the engine (its warm-up, which path answered, when the fast one
        takes over) and how long to show it (ms, 0: until replaced).
    """

    results_shown = pyqtSignal(int, float)
    message = pyqtSignal(str)
    error = pyqtSignal(str)
    engine_status = pyqtSignal(str, int)

    def __init__(self, library, keyposes, results_model, log, audit: Callable[[str, dict], None],
                 parent: QObject | None = None, *, top_k: int = 10) -> None:
        super().__init__(parent)
        self.keyposes = keyposes
        self.results_model = results_model
        self.log = log
        self.audit = audit
        self.top_k = int(top_k)
        self.clip_ids: tuple[int, ...] | None = None
        self.runner = QueryRunner(library, self)
        self.runner.finished.connect(self._done)
        self.runner.failed.connect(self._failed)
        self.runner.warmed.connect(self._engine_ready)
        self.engine_ready_s: float | None = None
        self.engine: str | None = None
        self.outcome = None
        self.last_latency_ms: float | None = None
        self.last_latency_stamps: dict[str, float] = {}
        self._stamps: dict[int, dict[str, float]] = {}  # generation -> stamps so far
        self._queries: dict[int, object] = {}  # generation -> the SketchQuery asked
        self._recent: list = []  # outcomes shown, newest last (for link)
        self._awaiting_render: int | None = None
        keyposes.changed.connect(self._changed)

    @property
    def library(self):
        return self.runner.library

    def set_library(self, library) -> None:
        """Answer the next queries from ``library`` (the caller clears what was shown and asks
        :meth:`request` again: clip ids differ between libraries)."""
        self.runner.set_library(library)
        self.outcome = None
        self._recent.clear()

    # -- the engine -----------------------------------------------------------------------------

    def warm_up(self) -> None:
        """Prepare the matching kernels on the query thread once the event loop runs: on a fresh
        installation compiling them takes about 45 s on 2 cores, later runs load them from
        numba's cache at once."""
        QTimer.singleShot(0, self.runner.warm_up)
        QTimer.singleShot(ENGINE_PENDING_MS, self._engine_pending)

    def _engine_pending(self) -> None:
        if self.engine_ready_s is not None or not self.runner.warming or self.engine == "reference":
            return  # ready, or the reference's own line says it already
        n = getattr(self.library, "n_snapshots", 0)
        if n > REFERENCE_MAX_SNAPSHOTS:
            self.engine_status.emit(f"Compiling the fast matching kernels ({COMPILE_NOTE}); with {n} snapshots "
                                    "the first results wait for them...", 0)
        else:
            self.engine_status.emit(f"Compiling the fast matching kernels ({COMPILE_NOTE}); the numpy reference "
                                    "answers meanwhile", 0)

    def _engine_ready(self, seconds: float) -> None:
        self.engine_ready_s = seconds
        log.info("matching engine ready after %.1f s", seconds)
        status = cache_status()
        takes_over = "; it answers from the next stroke on" if self.engine == "reference" else ""
        if status is not None:  # no safe cache folder: every run compiles again
            log.warning("%s", status)
            self.engine_status.emit(f"Fast matching kernels ready after {seconds:.0f} s{takes_over}; {status}",
                                    15000)
        elif seconds > 1.5 or takes_over:
            self.engine_status.emit(f"Fast matching kernels ready (compiled in {seconds:.0f} s, once per "
                                    f"installation){takes_over}", 8000)

    # -- asking ---------------------------------------------------------------------------------

    def _changed(self, *_) -> None:
        if not self.keyposes.current_model.drawing:
            self.request()

    def request(self) -> int | None:
        """Query the key poses now (as after a stroke); returns the generation asked, or None
        when there is nothing to ask (the results are cleared with the prompt) or a stroke is
        being drawn."""
        if self.keyposes.current_model.drawing:
            return None
        t0 = time.perf_counter()
        try:
            query = self.keyposes.query(self.top_k, self.clip_ids)
        except ValueError as exc:  # SketchQueryError: a page that cannot be read as a pose
            self.results_model.clear(f"No results yet: {exc}")
            self.message.emit(str(exc))
            return None
        if query is None:
            self.results_model.clear(DRAW_PROMPT)
            return None
        gen = self.results_model.next_generation()
        self._queries[gen] = query
        self._stamps[gen] = {"pen_up": t0, "submitted": time.perf_counter()}
        self.runner.submit(gen, query)
        return gen

    # -- answers --------------------------------------------------------------------------------

    def _done(self, generation: int, outcome) -> None:
        if generation in self._stamps:
            self._stamps[generation]["answered"] = time.perf_counter()
        query = self._queries.get(generation)
        self._awaiting_render = generation  # the previews render inside the results model's signal
        if not self.results_model.set_outcome(generation, outcome):
            self._awaiting_render = None
        else:
            self.outcome = outcome
            self._note_engine(getattr(outcome, "engine", "fast"))
            self._recent = (self._recent + [outcome])[-N_OUTCOMES_KEPT:]
            if query is None:  # asked by someone else than request(): the answer says what it was
                query = getattr(outcome, "query", None)
            index = self.log.record(query, outcome) if query is not None else None
            self.audit("query.run", self._params(generation, query, outcome, index))
        self._forget(generation)

    def _note_engine(self, engine: str) -> None:
        """Say which path answered when it is the reference (the first such answer, and again
        after a fast one: the status line is replaced meanwhile)."""
        if engine == "reference" and self.engine != "reference":
            log.info("answered by the numpy reference: the fast kernels are not ready yet")
            self.engine_status.emit(REFERENCE_NOTE, 0)
        self.engine = engine

    def _forget(self, generation: int) -> None:
        # answers of older generations can no longer be shown: drop what waits for them
        for g in [g for g in self._queries if g <= generation]:
            del self._queries[g]
        for g in [g for g in self._stamps if g < generation]:
            del self._stamps[g]

    def _params(self, generation: int, query, outcome, index: int | None) -> dict:
        p: dict = {"generation": generation, "top_k": self.top_k}
        poses = tuple(getattr(query, "poses", ()))
        if poses:
            p.update(_pose_params(poses[0].pose))
            p["n_curves"] = int(query.n_curves)
            if len(poses) > 1:
                p["poses"] = [dict(_pose_params(k.pose), time=float(k.time),
                                   curves=len(k.motion) + len(k.rotation)) for k in poses]
        if index is not None:
            p["query"] = index
        p.update(n_results=len(outcome.results), elapsed_ms=float(outcome.elapsed_ms),
                 top=outcome.results[0].record() if outcome.results else None)
        return p

    def previews_rendered(self) -> None:
        """The results' previews are on screen: stamps the latency of the answer shown."""
        gen, self._awaiting_render = self._awaiting_render, None
        if gen is None:
            return
        stamps = self._stamps.pop(gen, None)
        if stamps is not None:
            now = time.perf_counter()
            self.last_latency_ms = (now - stamps["pen_up"]) * 1e3
            self.last_latency_stamps = dict(stamps, shown=now)
            self.results_shown.emit(gen, self.last_latency_ms)

    def _failed(self, generation: int, message: str, expected: bool) -> None:
        self._stamps.pop(generation, None)
        self._queries.pop(generation, None)
        if generation < self.results_model.generation:
            return  # a newer query is on its way
        if expected:
            self.results_model.clear(f"No results yet: {message}")
            self.message.emit(message)
        else:
            self.error.emit(message)

    # -- provenance -----------------------------------------------------------------------------

    def link(self, result) -> dict | None:
        """``{"query": i, "result": rank}`` for a block made from ``result`` (a result of an
        answer recorded in the log, looked up newest first: the same object, else an equal
        result), or None when it is of none of them."""
        recorded = [o for o in reversed(self._recent) if self.log.query_index(o) is not None]
        for same in (lambda r: r is result, lambda r: r == result):
            for outcome in recorded:
                for rank, r in enumerate(outcome.results):
                    if same(r):
                        return self.log.link(outcome, rank)
        return None

    def stop(self, msecs: int = 30000) -> bool:
        """Start no more queries (the window closes) and wait for the one running."""
        return self.runner.stop(msecs)
