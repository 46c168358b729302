"""Load: a long ``sketchanim query --poses`` stream keeps its memory flat, and the window stays
responsive while an import runs in its worker thread (and while the library is reloaded after it).

Bad lines in a ``--poses`` stream are answered line by line and the stream goes on
(``tests/hardening/test_hardening_query_stream.py``, with the command's contract since 55c3a6a).

The full-size figures (10,000 queries on a starter + real-takes database, an import of a few
hundred thousand frames) come from ``bench/load.py``; these are bounded versions of the same
measurements (the starter library only; a 60k-frame import) so that the suite stays fast.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

if not os.environ.get("QT_QPA_PLATFORM") and not os.environ.get("DISPLAY"):
    os.environ["QT_QPA_PLATFORM"] = "offscreen"  # as tests/app/conftest.py, before any QApplication

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import load  # noqa: E402  (bench/load.py: the same helpers the benchmark uses)

N_QUERIES = 2000  # ~3-10 ms each on the starter library (OpenMP layer; see core/__init__.py)
WARM = 500
IMPORT_FRAMES = 60_000  # renamed, nudged copies of the CMU BVH takes: ~5-20 s of import


@pytest.fixture(scope="module")
def starter_db(tmp_path_factory) -> Path:
    return load.build_query_db(tmp_path_factory.mktemp("load") / "starter.sqlite", None, [])


def test_query_stream_memory_stays_flat(starter_db, tmp_path):
    docs = load.make_queries(starter_db, N_QUERIES, seed=3)
    assert sum(len(d["joints"]) < 16 for d in docs) == N_QUERIES // 10  # one in ten is partial
    poses = tmp_path / "poses.jsonl"
    poses.write_text("".join(json.dumps(d) + "\n" for d in docs))
    r = load.run_query_stream(starter_db, poses, N_QUERIES, top=5, sample_every=100, timeout=300)
    assert r["returncode"] == 0, r["stderr"][-2000:]
    assert r["answers"] == N_QUERIES  # every line a valid matches/1 doc, in order (checked as read)
    assert len(r["rss"]) == N_QUERIES // 100 and all(v > 0 for _, v in r["rss"])
    base, end, growth = load.rss_growth_kb(r["rss"], WARM)
    assert growth < max(8 * 1024, 0.04 * base), (base, end, r["rss"])


def _ticks_until(done, timeout_s: float) -> list[float]:
    """Turn the event loop until ``done()`` (or ``timeout_s``), with a 10 ms timer; its tick times."""
    import time

    from PyQt6.QtCore import Qt, QTimer
    from PyQt6.QtWidgets import QApplication

    app = QApplication.instance()
    assert app is not None
    ticks: list[float] = [time.perf_counter()]
    timer = QTimer()
    timer.setTimerType(Qt.TimerType.PreciseTimer)
    timer.setInterval(10)
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    timer.start()
    end = time.perf_counter() + timeout_s
    while not done() and time.perf_counter() < end:
        app.processEvents()
        time.sleep(0.001)
    # a few more ticks after the swap: the slots that ran with it are inside the measured gaps
    stop = time.perf_counter() + 0.1
    while time.perf_counter() < stop:
        app.processEvents()
        time.sleep(0.001)
    timer.stop()
    ticks.append(time.perf_counter())
    return ticks


def test_window_responsive_during_import(mocap, tmp_path, monkeypatch):
    pytest.importorskip("PyQt6")
    from PyQt6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication([])  # kept alive past import_responsiveness

    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("SKETCHANIM_DB", str(tmp_path / "never-used.sqlite"))
    files, frames = load.write_import_set(tmp_path / "import", mocap, IMPORT_FRAMES)
    assert frames >= IMPORT_FRAMES
    paths = [tmp_path / "import"]
    target = tmp_path / "imported.sqlite"
    # time the UI thread's share of the import's end: the import's report, and the swap of the
    # library read in the background (whenever its signal is delivered)
    import time

    # both slots are the window's LibraryController's; the swap the window does on
    # ``switched`` (results cleared, panels pointed at the new library) runs inside
    # _library_loaded, so its time is counted there
    from sketchanim.app.controllers.library_controller import LibraryController

    ui_ms: dict[str, list[float]] = {"_import_finished": [], "_library_loaded": []}
    for name in ui_ms:
        def timed(self, *a, _real=getattr(LibraryController, name), _name=name):
            t = time.perf_counter()
            try:
                return _real(self, *a)
            finally:
                ui_ms[_name].append((time.perf_counter() - t) * 1e3)
        monkeypatch.setattr(LibraryController, name, timed)
    r = load.import_responsiveness(target, paths, stroke_every_s=0.4, timeout_s=240,
                                   settings_path=tmp_path / "settings.ini")
    w = r["window"]
    try:
        assert r.get("error") == "" and r.get("cancelled") is False, r.get("error")
        # The import is over; the window reloads the library on a worker thread and swaps it in
        # when it is ready (LibraryController.switch_to_user_library). Keep measuring the event loop
        # until then: that reload used to run on the UI thread (a 181-307 ms stall).
        reload_ticks = _ticks_until(lambda: not w.library_loading and w.library.path == target, timeout_s=60)
        assert w.library.path == target, "the imported library was not swapped in within 60 s"
        rep = r["report"]
        assert len(rep.imported) == len(files), [o.reason for o in rep.failed]
        # the event loop kept turning: a 10 ms timer saw p99 under 150 ms and no freeze, during the
        # import and while the library was read after it. The longest gaps left (300-480 ms at
        # load 5.7-7.7 on 2 cores) are preview renders and query answers starved of CPU by the
        # import and the machine's other work, hence the loose bound on the single longest one.
        st = load.gap_stats(r["gaps_ms"])
        assert st["n"] >= 0.3 * r["seconds"] * 100, st  # at least a third of the ticks due
        assert st["max"] < 1000 and st["p99"] < 150, st  # measured p99 51-118 ms on 2 cores
        reload_gaps = np.diff(np.array(reload_ticks)) * 1e3
        assert len(reload_gaps) >= 1 and reload_gaps.max() < 1000, load.gap_stats(reload_gaps)
        # The end of the import costs the UI thread next to nothing now: the report's handler
        # starts the background read (0.5-0.6 ms measured) and the swap of the complete library
        # (LibraryController._library_loaded: results cleared, panels pointed at it) took 7-16 ms, where
        # the reload on the UI thread was a 181-307 ms stall.
        assert len(ui_ms["_import_finished"]) == 1 and len(ui_ms["_library_loaded"]) == 1, ui_ms
        assert max(ui_ms["_import_finished"]) < 50 and max(ui_ms["_library_loaded"]) < 100, ui_ms
        assert app is QApplication.instance()
        # the progress dialog followed the files, one value per file up to the count
        values = [v for _, v in r["progress"]]
        assert values == sorted(values) and values[-1] >= len(files) - 1, values
        # strokes drawn mid-import were recorded, and the canvas repainted
        assert len(r["strokes"]) >= 3 and all(b == a + 1 for a, b in r["strokes"]), r["strokes"]
        assert r["paint_count"] >= len(r["strokes"])
        # the window switched to the imported library: complete, with its index
        assert w.library.n_clips == len(files) and w.library.n_snapshots > 0
    finally:
        try:  # see the report: the runner's pool / signals object can already be deleted here
            w.runner.wait(30000)
            w.close()
            w.deleteLater()
        except RuntimeError:
            pass
