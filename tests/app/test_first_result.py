"""Results from the first stroke after installing: while the kernels' warm-up runs (held here by a
gate, as a 40 s compile would hold it), the window's queries are answered by the numpy
reference on the real starter library, the status line says so, and says when the fast path
takes over; a library too big for the reference says that its results wait for the kernels.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from sketchanim.app.models.keypose_model import KeyPoseSet
from sketchanim.app.models.query_log import QueryLog
from sketchanim.app.models.results_model import ResultsModel
from sketchanim.app.models.sketch_model import SketchModel
from sketchanim.core import match as M
from sketchanim.storage.library import Library, build_starter_database


class SlowWarmUp:
    """The real library, whose warm-up waits for ``gate`` (a compile that takes its time)."""

    def __init__(self, lib: Library, n_snapshots: int | None = None):
        self.lib = lib
        self.gate = threading.Event()
        self.warm_started = threading.Event()
        self.n_snapshots = lib.n_snapshots if n_snapshots is None else n_snapshots
        self.engines: list[str] = []

    def warm_up(self) -> float:
        self.warm_started.set()
        self.gate.wait(30)
        return 41.0

    def query(self, query):
        out = self.lib.query(query)
        self.engines.append(out.engine)
        return out


@pytest.fixture(scope="module")
def starter(tmp_path_factory):
    lib = Library(build_starter_database(tmp_path_factory.mktemp("first") / "starter.sqlite"))
    yield lib
    lib.close()


def _strokes(lib):
    from sketchanim.core.sketchgen import generate_sketch

    c = next(c for c in lib.clips() if c.name == "reach_up")
    g = generate_sketch(lib.clip_positions(c.id)[49], np.random.default_rng(1), canvas=(800, 600))
    return c, [s.points for s in g.sketch.strokes]


def _live(lib):
    from sketchanim.app.controllers.live_query import LiveQuery

    keyposes = KeyPoseSet(SketchModel((800, 600)))
    lq = LiveQuery(lib, keyposes, ResultsModel(), QueryLog(), lambda a, p: None, top_k=5)
    lq.results_model.results_changed.connect(lq.previews_rendered)
    statuses: list[str] = []
    lq.engine_status.connect(lambda msg, ms: statuses.append(msg))
    return lq, statuses


def test_strokes_during_the_warm_up_are_answered_by_the_reference(qtbot, starter, monkeypatch):
    from sketchanim.app.controllers.live_query import REFERENCE_NOTE

    monkeypatch.setattr(M, "kernel_cache_warm", lambda: False)  # a fresh installation's cache
    lib = SlowWarmUp(starter)
    lq, statuses = _live(lib)
    try:
        lq.warm_up()
        qtbot.waitUntil(lib.warm_started.is_set, timeout=5000)
        _, strokes = _strokes(starter)
        for pts in strokes:
            lq.keyposes.current_model.add_stroke(pts)
        gen = lq.results_model.generation
        # answered while the warm-up still holds: the query did not wait behind it
        qtbot.waitUntil(lambda: lq.results_model.shown_generation == gen and not lq.runner.busy, timeout=10000)
        assert lq.runner.warming and lq.engine_ready_s is None
        assert lq.outcome.engine == "reference" and lq.engine == "reference"
        assert set(lib.engines) == {"reference"}
        # the fast path's clips for the same query (tests/storage/test_reference_engine.py: frames too)
        fast = starter.query(lq.outcome.query, engine="fast")
        assert [r.clip_id for r in lq.outcome.results] == [r.clip_id for r in fast.results]
        assert statuses.count(REFERENCE_NOTE) == 1  # said once, not per stroke
        assert REFERENCE_NOTE == ("Answered by the numpy reference while the fast kernels compile "
                                  "(about 40 s, once per installation)")
        lib.gate.set()
        qtbot.waitUntil(lambda: lq.engine_ready_s is not None, timeout=10000)
        assert statuses[-1] == ("Fast matching kernels ready (compiled in 41 s, once per installation); "
                                "it answers from the next stroke on")
        assert not lq.runner.warming
    finally:
        lib.gate.set()
        lq.stop()


def test_a_big_library_says_its_first_results_wait_for_the_kernels(qtbot, starter, monkeypatch):
    from sketchanim.app.controllers import live_query

    monkeypatch.setattr(live_query, "ENGINE_PENDING_MS", 50)
    lib = SlowWarmUp(starter, n_snapshots=250_000)
    lq, statuses = _live(lib)
    try:
        lq.warm_up()
        qtbot.waitUntil(lambda: bool(statuses), timeout=5000)
        assert statuses == [("Compiling the fast matching kernels (about 40 s, once per installation); with 250000 "
                             "snapshots the first results wait for them...")]
    finally:
        lib.gate.set()
        lq.stop()


def test_a_small_library_says_the_reference_answers_meanwhile(qtbot, starter, monkeypatch):
    from sketchanim.app.controllers import live_query

    monkeypatch.setattr(live_query, "ENGINE_PENDING_MS", 50)
    lib = SlowWarmUp(starter)
    lq, statuses = _live(lib)
    try:
        lq.warm_up()
        qtbot.waitUntil(lambda: bool(statuses), timeout=5000)
        assert statuses == [("Compiling the fast matching kernels (about 40 s, once per installation); the numpy "
                             "reference answers meanwhile")]
    finally:
        lib.gate.set()
        lq.stop()
