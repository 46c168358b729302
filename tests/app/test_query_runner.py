"""QueryRunner: newest request wins, and the warm-up compiles the kernels without showing a result."""

from __future__ import annotations

import threading

import pytest

pytest.importorskip("pytestqt")


class FakeLibrary:
    """Records calls; ``gate`` holds the warm-up until the test lets it go."""

    def __init__(self):
        self.calls: list[str] = []
        self.gate = threading.Event()

    def warm_up(self) -> float:
        self.calls.append("warm_up")
        self.gate.wait(10)
        return 12.5

    def query(self, query):
        self.calls.append(f"query {query.top_k}")
        return f"outcome {query.top_k}"


class Q:
    """A stand-in SketchQuery: the runner hands it to ``library.query`` untouched."""

    def __init__(self, n: int):
        self.top_k = n


def test_warm_up_runs_beside_queries_and_is_not_a_result(qtbot):
    # the warm-up compiles the fast kernels on its own thread: queries (answered meanwhile by
    # the numpy reference, storage/query_engine.choose_engine) do not wait behind it
    from sketchanim.app.workers import QueryRunner

    lib = FakeLibrary()
    runner = QueryRunner(lib)
    finished, warmed = [], []
    runner.finished.connect(lambda g, o: finished.append((g, o)))
    runner.warmed.connect(warmed.append)

    runner.warm_up()
    assert runner.warming and not runner.busy
    runner.submit(1, Q(1))
    qtbot.waitUntil(lambda: bool(finished), timeout=10000)
    assert finished == [(1, "outcome 1")] and runner.warming  # answered while the warm-up still runs
    runner.warm_up()  # already warming: not run twice
    lib.gate.set()
    qtbot.waitUntil(lambda: bool(warmed) and not runner.warming, timeout=10000)
    assert warmed == [12.5]
    assert lib.calls.count("warm_up") == 1 and finished == [(1, "outcome 1")]


def test_warm_up_failure_is_logged_not_reported(qtbot, caplog):
    from sketchanim.app.workers import QueryRunner

    class Broken(FakeLibrary):
        def warm_up(self):
            raise OSError("cache folder not writable")

    runner = QueryRunner(Broken())
    failed = []
    runner.failed.connect(lambda *a: failed.append(a))
    with caplog.at_level("WARNING", logger="sketchanim.app"):
        runner.warm_up()
        qtbot.waitUntil(lambda: not runner.warming, timeout=10000)
    assert failed == []
    assert "warm-up failed" in caplog.text and "cache folder not writable" in caplog.text


def test_library_warm_up_prepares_the_real_kernels(mocap_db):
    from sketchanim.storage.library import Library

    lib = Library(mocap_db)
    try:
        assert lib.warm_up() > 0.0
        out = lib.query({"pelvis": [0, 0], "collar": [0, -50], "head": [0, -80],
                         "l_shoulder": [-10, -50], "l_hand": [-40, -20], "r_shoulder": [10, -50],
                         "r_hand": [40, -20]}, top_k=3)
        assert len(out.results) == 3 and out.results[0].score > 0.5
    finally:
        lib.close()


class PrefetchingLibrary(FakeLibrary):
    """A library whose cache takes three prefetch steps to fill."""

    def __init__(self):
        super().__init__()
        self.gate.set()
        self.first_step = threading.Event()  # holds the first step until the test lets it go
        self.steps = 0

    def prefetch(self, max_s):
        self.calls.append("prefetch")
        self.steps += 1
        if self.steps == 1:
            self.first_step.wait(10)
        return self.steps < 3


def test_prefetch_steps_run_while_idle_and_queries_go_first(qtbot):
    from sketchanim.app.workers import QueryRunner

    lib = PrefetchingLibrary()
    runner = QueryRunner(lib)
    finished, busy = [], []
    runner.finished.connect(lambda g, o: finished.append((g, o)))
    runner.busy_changed.connect(busy.append)
    with qtbot.waitSignal(runner.prefetched, timeout=10000):
        runner.warm_up()  # prefetching starts once the kernels are ready
        qtbot.waitUntil(lambda: "prefetch" in lib.calls, timeout=10000)
        runner.submit(1, Q(1))  # asked during a step: runs before the next one
        assert runner.busy
        lib.first_step.set()
    qtbot.waitUntil(lambda: bool(finished) and not runner.busy, timeout=10000)
    assert finished == [(1, "outcome 1")]
    assert lib.calls == ["warm_up", "prefetch", "query 1", "prefetch", "prefetch"]
    assert busy == [True, False]  # the query alone: the warm-up and prefetch steps never count as busy
    runner.start_prefetch()  # nothing more to fetch: one step finds that out and stops
    qtbot.waitUntil(lambda: lib.calls.count("prefetch") == 4 and not runner._stepping, timeout=10000)
    runner.stop()
    runner.submit(2, Q(2))  # a stopped runner (window closed) starts nothing
    assert lib.calls.count("query 2") == 0


def test_library_prefetch_fills_the_cache_and_queries_read_nothing(mocap_db):
    from sketchanim.storage.library import Library

    lib = Library(mocap_db)
    try:
        assert lib.n_clip_loads == 0 and lib.cache_bytes == 0
        while lib.prefetch(0.001):
            pass
        assert lib.n_clip_loads == lib.n_clips
        frames = sum(c.n_frames for c in lib.clips())
        assert lib.cache_bytes == 2 * frames * 18 * 3 * 4  # world and body-frame positions, float32
        lib.warm_up()
        out = lib.query({"pelvis": [0, 0], "collar": [0, -50], "head": [0, -80], "l_hand": [-40, -20],
                         "r_hand": [40, -20], "l_foot": [-20, 90], "r_foot": [20, 90]}, top_k=5)
        assert len(out.results) == 5 and lib.n_clip_loads == lib.n_clips  # refinement: all from memory
        assert lib.last_threads == 1  # a small library queries on one thread
        # a reload empties the cache; the next prefetch starts again
        lib.reload()
        assert lib.cache_bytes == 0 and lib.prefetch(0.0)
    finally:
        lib.close()


def test_library_cache_keeps_to_its_budget(mocap_db):
    from sketchanim.storage.library import Library

    lib = Library(mocap_db, cache_mb=0.5)
    try:
        sizes = {c.id: 2 * c.n_frames * 18 * 3 * 4 for c in lib.clips()}
        assert sum(sizes.values()) > 2 * lib._cache_budget  # the test needs clips over the budget
        for cid in sizes:
            assert lib.clip_positions(cid).shape == (lib.clip(cid).n_frames, 18, 3)
            assert lib.cache_bytes <= max(lib._cache_budget, sizes[cid])  # one clip over it stays alone
        last = list(sizes)[-1]
        n = lib.n_clip_loads
        lib.body_positions(last)  # the most recent clip is still in memory
        assert lib.n_clip_loads == n
        # prefetching stops at the budget instead of evicting what queries used
        lib.reload()
        while lib.prefetch(0.01):
            pass
        assert 0 < lib.cache_bytes <= lib._cache_budget
    finally:
        lib.close()


def test_load_state_builds_aside_and_apply_state_swaps_it_in(mocap_db, tmp_path):
    import shutil
    import threading

    from sketchanim.storage.db import Database
    from sketchanim.storage import starter
    from sketchanim.storage.library import Library

    p = tmp_path / "lib.sqlite"
    shutil.copy(mocap_db, p)
    lib = Library(p)
    try:
        n0, s0 = lib.n_clips, lib.n_snapshots
        with Database.open(p) as db:
            db.add_clip(starter.starter_clip("jump"), sha256="c" * 64, library="user")
        got = []
        t = threading.Thread(target=lambda: got.append(lib.load_state()))
        t.start()
        t.join(60)
        assert lib.n_clips == n0 and lib.n_snapshots == s0  # nothing changed yet
        assert lib._connections == []  # the worker read through its own connection, closed
        state = got[0]
        assert len(state.clips) == n0 + 1 and state.index.n > s0
        lib.apply_state(state)
        assert lib.n_clips == n0 + 1 and lib.n_snapshots == state.index.n
    finally:
        lib.close()


def test_query_threads_follow_the_free_cores(monkeypatch):
    from sketchanim.storage import library

    monkeypatch.setattr(library, "_runnable_elsewhere", lambda: 0)
    assert library._auto_threads(200_000, 2) == 2  # a quiet machine: both cores
    assert library._auto_threads(10_000, 2) == 1  # small work: never parallel
    monkeypatch.setattr(library, "_runnable_elsewhere", lambda: 1)  # the event loop passing: tolerated
    assert library._auto_threads(200_000, 2) == 2 and library._auto_threads(200_000, 8) == 8
    monkeypatch.setattr(library, "_runnable_elsewhere", lambda: 2)
    assert library._auto_threads(200_000, 2) == 1 and library._auto_threads(200_000, 8) == 7
    monkeypatch.setattr(library, "_runnable_elsewhere", lambda: 12)
    assert library._auto_threads(200_000, 8) == 1
    monkeypatch.setattr(library, "_runnable_elsewhere", lambda: None)  # no /proc: all cores
    assert library._auto_threads(200_000, 2) == 2 and library._auto_threads(200_000, 8) == 8
