"""The first result on a fresh installation: the window and ``sketchanim query``, with the numba
kernels' cache empty, before (the fast path forced: the first query waits for the kernels'
compile) and after (the numpy reference answers while they compile), measured in one run.

Every case is a child process of its own with an empty ``NUMBA_CACHE_DIR`` (numba's on-disk
cache, :mod:`sketchanim.numba_cache`), so each starts as the first run after an installation:

* ``window``: the window opens offscreen on the starter library and a person draws the six body
  strokes of a starter frame at once (QTabletEvents, as bench/ui_latency.py sends them); the
  figure is the time from the window shown to the first results on screen (its previews
  rendered), then the time until the fast kernels are ready in the background (the warm-up).
* ``cli``: ``sketchanim.cli.main(["query", "--db", starter, "--sketch", F, "--json"])`` in a
  child process; the figure is the process's wall time and which path answered.

"before" forces ``Library.query(..., engine="fast")`` in the child (what every query did before
the reference path); "after" is the code as it is. Usage::

    python bench/first_result.py            # all four cases, about 3 minutes on 2 cores
    python bench/first_result.py --only after
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GOAL_S = 2.0

_FORCE_FAST = """
import functools
from sketchanim.storage import library as _l
_q = _l.Library.query
@functools.wraps(_q)
def query(self, *a, **kw):
    kw["engine"] = "fast"
    return _q(self, *a, **kw)
_l.Library.query = query
"""


def _sketch_doc(db: str, path: Path) -> None:
    """A ``sketchanim.sketch/1`` file of a starter frame (the strokes the window case draws)."""
    sys.path.insert(0, str(REPO / "tests"))
    from _sketch_docs import strokes_doc
    from sketchanim.storage.library import Library

    lib = Library(db)
    try:
        c = next(c for c in lib.clips() if c.name == "reach_up")
        path.write_text(json.dumps(strokes_doc(lib.clip_positions(c.id), 49, c.fps)))
    finally:
        lib.close()


def window_child(db: str, force_fast: bool) -> dict:
    """The window case, in this (child) process; returns its figures."""
    if force_fast:
        exec(_FORCE_FAST, {})  # noqa: S102 (the bench's own code: the "before" case)
    t_process = time.perf_counter()
    import numpy as np
    from PyQt6.QtCore import QEvent
    from PyQt6.QtWidgets import QApplication

    sys.path.insert(0, str(REPO / "bench"))
    from sketchanim.core import match as M
    from sketchanim.core.sketchgen import generate_sketch
    from sketchanim.storage.library import Library
    from ui_latency import bench_window, pen_sender, wait

    app = QApplication.instance() or QApplication(sys.argv[:1])
    lib = Library(db)
    w = bench_window(lib)
    t_open = time.perf_counter()
    shown: list[float] = []
    shown_gen: dict[int, float] = {}
    w.results_shown.connect(lambda g, ms: (shown.append(time.perf_counter()), shown_gen.setdefault(g, ms)))
    statuses: list[tuple[float, str]] = []
    w.live.engine_status.connect(lambda msg, ms: statuses.append((time.perf_counter() - t_open, msg)))
    app.processEvents()
    canvas = w.canvas
    send = pen_sender(canvas)

    c = next(c for c in lib.clips() if c.name == "reach_up")
    g = generate_sketch(lib.clip_positions(c.id)[49], np.random.default_rng(1), canvas=(canvas.width(),
                                                                                       canvas.height()))
    for s in g.sketch.strokes:  # drawn at once: the worst case for the first result
        pts = s.points
        send(QEvent.Type.TabletPress, pts[0, :2], pts[0, 3])
        for p in pts[1:-1]:
            send(QEvent.Type.TabletMove, p[:2], p[3])
        send(QEvent.Type.TabletRelease, pts[-1, :2], pts[-1, 3])
        app.processEvents()
    t_drawn = time.perf_counter()
    last = w.results_model.generation  # the query of the whole figure (the last pen-up)
    ok = wait(app, lambda: bool(shown) and last in shown_gen, timeout=400)
    first = (shown[0] - t_open) if shown else float("nan")
    last_ms = shown_gen.get(last, float("nan"))
    outcome = w.live.outcome
    engine = getattr(outcome, "engine", None)
    top = outcome.results[0].record() if outcome is not None and outcome.results else None
    wait(app, lambda: w.engine_ready_s is not None, timeout=400)
    ready = time.perf_counter() - t_open
    w.live.stop()
    return {"case": "window", "first_result_s": round(first, 3), "drawn_s": round(t_drawn - t_open, 3),
            "last_pen_up_to_results_ms": round(last_ms, 1), "complete": ok,
            "engine": engine, "fast_ready_s": round(ready, 1), "warm_up_s": w.engine_ready_s,
            "imports_and_open_s": round(t_open - t_process, 2), "kernels_ready": M.kernels_ready(),
            "top": None if top is None else [top["clip_id"], top["frame"], round(top["score"], 4)],
            "statuses": [(round(t, 2), m) for t, m in statuses]}


def run_child(args: list[str], cache: str, data: str) -> tuple[dict | None, float, str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, SKETCHANIM_DATA_DIR=data, QT_QPA_PLATFORM="offscreen")
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, cwd=str(REPO),
                       timeout=600, check=False)
    wall = time.perf_counter() - t0
    doc = None
    for line in reversed(p.stdout.splitlines()):
        if line.startswith("{"):
            doc = json.loads(line)
            break
    if p.returncode != 0:
        print(f"  child failed (exit {p.returncode}): {p.stderr.strip()[-800:]}")
    return doc, wall, p.stderr


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", choices=("before", "after"), default=None)
    ap.add_argument("--child", choices=("window",), default=None, help=argparse.SUPPRESS)
    ap.add_argument("--db", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--force-fast", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child == "window":
        print(json.dumps(window_child(args.db, args.force_fast)), flush=True)
        return 0

    from sketchanim.storage.library import build_starter_database

    tmp = Path(tempfile.mkdtemp(prefix="sketchanim-first-result-"))
    db = str(build_starter_database(tmp / "starter.sqlite"))
    sketch = tmp / "reach_up_49.sketch.json"
    _sketch_doc(db, sketch)
    print(f"fresh installation: empty numba cache per case (NUMBA_CACHE_DIR under {tmp}); starter library; "
          + (f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else ""))
    rows = []
    for label in ("before", "after"):
        if args.only not in (None, label):
            continue
        fast = label == "before"
        for case in ("window", "cli"):
            cache = tmp / f"numba-{label}-{case}"
            cache.mkdir(mode=0o700)
            data = tmp / f"data-{label}-{case}"
            data.mkdir(mode=0o700)
            if case == "window":
                cmd = [str(Path(__file__).resolve()), "--child", "window", "--db", db] + (["--force-fast"] if fast
                                                                                          else [])
                doc, wall, _ = run_child(cmd, str(cache), str(data))
                if doc is None:
                    continue
                row = dict(doc, label=label, wall_s=round(wall, 1))
                print(f"{label:6s} window: first result {doc['first_result_s']:.2f} s after the window opened "
                      f"(six strokes sent by {doc['drawn_s']:.2f} s; the last pen-up to its results "
                      f"{doc['last_pen_up_to_results_ms']:.0f} ms; answered by {doc['engine']}; fast kernels ready "
                      f"after {doc['fast_ready_s']:.1f} s (warm-up {doc['warm_up_s']} s); imports and library open "
                      f"{doc['imports_and_open_s']:.2f} s before the window), top {doc['top']}")
                for t, m in doc["statuses"]:
                    print(f"         status at {t:6.2f} s: {m}")
            else:
                code = ((_FORCE_FAST if fast else "") + "import sys\nfrom sketchanim import cli\n"
                        f"sys.exit(cli.main(['query', '--db', {db!r}, '--sketch', {str(sketch)!r}, '--json']))")
                t0 = time.perf_counter()
                env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), SKETCHANIM_DATA_DIR=str(data))
                p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                                   cwd=str(REPO), timeout=600, check=False)
                wall = time.perf_counter() - t0
                res = json.loads(p.stdout.splitlines()[-1])["results"] if p.returncode == 0 else []
                top = [res[0]["clip_id"], res[0]["frame"], round(res[0]["score"], 4)] if res else None
                engine = "reference" if "numpy reference" in p.stderr else "fast"
                row = {"case": "cli", "label": label, "first_result_s": round(wall, 2), "engine": engine,
                       "exit": p.returncode, "top": top, "stderr": p.stderr.strip()}
                print(f"{label:6s} cli:    `sketchanim query --sketch` took {wall:.2f} s (process wall time, "
                      f"exit {p.returncode}, answered by {engine}), top {top}")
                if p.stderr.strip():
                    print(f"         stderr: {p.stderr.strip()}")
            rows.append(row)
    after = [r for r in rows if r["label"] == "after" and r["case"] == "window"]
    if after:
        ok = after[0]["first_result_s"] <= GOAL_S
        print(f"goal: first result <= {GOAL_S:.0f} s after the window opens: {'met' if ok else 'NOT met'} "
              f"({after[0]['first_result_s']:.2f} s)")
    (REPO / "bench" / "out").mkdir(exist_ok=True)
    (REPO / "bench" / "out" / "first_result.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
