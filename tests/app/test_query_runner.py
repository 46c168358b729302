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

    def query(self, pose, top_k):
        self.calls.append(f"query {pose['n']}")
        return f"outcome {pose['n']}"


def test_warm_up_runs_first_is_not_a_result_and_queries_wait_for_it(qtbot):
    from sketchanim.app.workers import QueryRunner

    lib = FakeLibrary()
    runner = QueryRunner(lib)
    finished, warmed = [], []
    runner.finished.connect(lambda g, o: finished.append((g, o)))
    runner.warmed.connect(warmed.append)

    runner.warm_up()
    assert runner.busy
    runner.submit(1, {"n": 1}, 5)  # waits behind the warm-up...
    runner.submit(2, {"n": 2}, 5)  # ...and is superseded by the newer pose
    runner.warm_up()  # already busy: not run twice
    lib.gate.set()
    qtbot.waitUntil(lambda: bool(finished) and not runner.busy, timeout=10000)
    assert warmed == [12.5]
    assert finished == [(2, "outcome 2")]
    assert lib.calls == ["warm_up", "query 2"]
    assert runner.n_superseded == 1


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
        qtbot.waitUntil(lambda: not runner.busy, timeout=10000)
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
