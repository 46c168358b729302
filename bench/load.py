"""Load: many queries in a row without growing memory, and a responsive window during a big import.

Figures printed:

- **queries** (``--queries N``, default 10,000): ``sketchanim query --db DB --poses F.jsonl --json``
  in a child process over N real poses (frames of the database's clips projected by random
  cameras, 1.5% jitter, one in ten with an arm or a leg left out). Its stdout is read line by
  line while it runs and its resident memory (``VmRSS`` from ``/proc/PID/status``) sampled every
  200 answers: the RSS curve, the growth from the warm-up point (query 1,000) to the end, and
  queries per second. The database: the starter library plus ``--files`` real takes of the shared
  mocap folder (``--files 0``: the starter library only).
- **import responsiveness**: :meth:`sketchanim.app.main_window.MainWindow.start_import` (the real
  :class:`~sketchanim.app.workers.ImportWorker` thread) imports the CMU BVH takes of the shared
  mocap folder, repeated as renamed copies in a temp folder with their first motion row nudged
  (new content for the importer), until ``--import-frames`` frames (default 400,000); meanwhile a
  10 ms QTimer records the actual intervals between its ticks (the event-loop gaps: max, p99,
  median), the progress dialog's value is followed, and a sketch stroke is drawn on the canvas
  with QTabletEvents every ~2 s and checked to be recorded.

Memory: numba's TBB threading layer leaked ~7 KB per parallel kernel launch (RSS +75 MB per
1,000 queries); ``sketchanim/core/__init__.py`` now prefers OpenMP. ``NUMBA_THREADING_LAYER=tbb
python bench/load.py --skip-import --queries 2000`` shows the leak again.

  The gaps are split into those while the worker imports, the one gap that holds the end of
  the import on the UI thread (the window's ``LibraryController._import_finished``) and the
  longest one from then until the window shows the imported library (read in the background
  and swapped in), with the longest gaps and when they happened, the load average and the CPU the process got, and
  the per-frame costs extrapolated to ``--extrapolate`` frames (default 4,000,000: the issue's
  case, ~12 GB of BVH and ~2 GB of database, for when running it is not feasible).

Usage: python bench/load.py [--queries 10000] [--files 8] [--import-frames 400000] [--skip-queries]
       [--skip-import] [--data ../shared/mocap] [--extrapolate 4000000] [--keep]
The scratch folder (import set, databases) is deleted at the end unless ``--keep``.
Runs on Qt's offscreen platform unless QT_QPA_PLATFORM says otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

REPO = Path(__file__).resolve().parents[1]
MATCHES_FORMAT = "sketchanim.matches/1"

# Real takes to add to the starter library for the query load (a walk, a run, a jump, a dance, ...).
QUERY_FILES = [
    "cmu-asfamc/02/02_01.amc",
    "cmu-asfamc/09/09_06.amc",
    "cmu-asfamc/05/05_03.amc",
    "cmu-asfamc/16/16_15.amc",
    "cmu-asfamc/07/07_05.amc",
    "cmu-iclone/001_01.bvh",
    "cmu-asfamc/renamed-unknown-subject/gsimchoni/charleston1.amc",
    "cmu-asfamc/05/05_16.amc",
]


# --------------------------------------------------------------------------- building blocks


def rss_kb(pid: int) -> int:
    """Resident set size of process ``pid`` in KiB (``VmRSS`` of ``/proc/PID/status``); 0 once gone."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def build_query_db(path: Path, data: Path | None, files: list[str]) -> Path:
    """The starter library written into ``path`` plus ``files`` (relative to ``data``) imported."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths
    from sketchanim.storage.library import build_starter_database

    build_starter_database(path, force=True)
    if files:
        with Database.open(path) as db:
            rep = import_paths(db, [str(data / f) for f in files], jobs=1)
            if rep.failed:
                raise RuntimeError("; ".join(o.reason for o in rep.failed))
    return path


def make_queries(db_path: Path, n: int, seed: int = 0, partial_every: int = 10,
                 jitter: float = 0.015) -> list[dict]:
    """``n`` ``sketchanim.pose2d/1`` documents from the database's own clips.

    Random frames of random clips (world positions, metres) are projected by
    :func:`sketchanim.core.sketchgen.random_camera`; every joint is moved by Gaussian noise of
    ``jitter`` times the figure's height in pixels; every ``partial_every``-th pose leaves out
    one arm (elbow and hand) or one leg (knee and foot).
    """
    from sketchanim.core.skeleton import CANONICAL_NAMES
    from sketchanim.core.sketchgen import figure_height, random_camera
    from sketchanim.storage.db import Database

    rng = np.random.default_rng(seed)
    with Database.open(db_path, create=False) as db:
        clips = [db.clip_positions(c.id) for c in db.clips()]
    skip = {"spine_lower", "spine_upper"}
    limbs = (("l_elbow", "l_hand"), ("r_elbow", "r_hand"), ("l_knee", "l_foot"), ("r_knee", "r_foot"))
    docs = []
    for i in range(n):
        world = clips[rng.integers(len(clips))]
        p = world[rng.integers(len(world))]
        cam = random_camera(rng, p)
        xy = cam.project(p)
        xy = xy + rng.normal(0.0, jitter * figure_height(p) * cam.scale, xy.shape)
        drop = set(limbs[rng.integers(4)]) if partial_every and i % partial_every == partial_every - 1 else set()
        joints = {nm: [round(float(xy[j, 0]), 2), round(float(xy[j, 1]), 2)]
                  for j, nm in enumerate(CANONICAL_NAMES) if nm not in skip and nm not in drop}
        docs.append({"format": "sketchanim.pose2d/1", "joints": joints, "lr_known": False})
    return docs


def check_matches(line: str, index: int, top: int) -> dict:
    """Parse one output line; raise AssertionError unless it is a valid matches/1 document."""
    doc = json.loads(line)
    assert doc["format"] == MATCHES_FORMAT, doc
    assert doc["query_index"] == index, (doc["query_index"], index)
    assert isinstance(doc["elapsed_ms"], (int, float)) and doc["elapsed_ms"] >= 0
    res = doc["results"]
    assert 1 <= len(res) <= top, len(res)
    scores = [r["score"] for r in res]
    assert all(0.0 <= s <= 1.0 for s in scores) and scores == sorted(scores, reverse=True), scores
    for r in res:
        assert isinstance(r["clip_id"], int) and isinstance(r["frame"], int) and r["frame"] >= 0
        assert r["swap"] in ("none", "arms", "legs", "both") and isinstance(r["source"], str)
        assert set(r["camera"]) == {"azimuth_deg", "elevation_deg"}
    return doc


def run_query_stream(db: Path, poses: Path, n: int, top: int = 5, sample_every: int = 200,
                     timeout: float = 3600.0) -> dict:
    """Run ``sketchanim query --poses`` in a child process, checking each line and sampling RSS.

    Returns ``{"rss": [(answers so far, KiB), ...], "seconds": wall time from the first answer
    to the last, "startup_s": start to the first answer, "elapsed_ms": per-query times,
    "returncode", "stderr"}``.
    """
    cmd = [sys.executable, "-m", "sketchanim", "query", "--db", str(db), "--poses", str(poses),
           "--top", str(top), "--json"]
    env = dict(os.environ, SKETCHANIM_DB="/nonexistent/never-used.sqlite")
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    rss: list[tuple[int, int]] = []
    elapsed = []
    k = 0
    t_first = None
    try:
        for line in proc.stdout:
            doc = check_matches(line, k, top)
            elapsed.append(doc["elapsed_ms"])
            k += 1
            if k == 1:
                t_first = time.perf_counter()
            if k % sample_every == 0:
                rss.append((k, rss_kb(proc.pid)))
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError(f"{k} answers after {timeout} s")
        stderr = proc.stderr.read()
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    t_end = time.perf_counter()
    return {"rss": rss, "answers": k, "seconds": t_end - (t_first or t_end),
            "startup_s": (t_first or t_end) - t0, "elapsed_ms": elapsed,
            "returncode": proc.returncode, "stderr": stderr}


def rss_growth_kb(rss: list[tuple[int, int]], warm: int) -> tuple[int, int, int]:
    """``(RSS at the first sample at or after ``warm`` answers, RSS at the end, growth)`` in KiB."""
    base = next(v for k, v in rss if k >= warm)
    end = rss[-1][1]
    return base, end, end - base


# --------------------------------------------------------------------------- import load


def write_import_set(folder: Path, data: Path, frames_wanted: int, seed: int = 0) -> tuple[list[Path], int]:
    """Copies of the shared mocap's CMU BVH takes in ``folder`` until ``frames_wanted`` frames.

    Each copy has its first motion row's numbers nudged (a different file hash, so it is new
    content for the importer). Returns (files, total frames).
    """
    srcs = sorted((data / "cmu-iclone").glob("*.bvh"))
    folder.mkdir(parents=True, exist_ok=True)
    files, total, rep = [], 0, 0
    while total < frames_wanted:
        for src in srcs:
            text = src.read_text()
            head, _, motion = text.partition("MOTION")
            lines = motion.split("\n")
            n = int(next(ln for ln in lines if ln.startswith("Frames:")).split()[1])
            i = next(j for j, ln in enumerate(lines) if ln.startswith("Frame Time:")) + 1
            vals = lines[i].split()
            vals[0] = f"{float(vals[0]) + 0.001 * (rep + 1):.4f}"
            lines[i] = " ".join(vals)
            out = folder / f"r{rep:03d}_{src.name}"
            out.write_text(head + "MOTION" + "\n".join(lines))
            files.append(out)
            total += n
            if total >= frames_wanted:
                break
        rep += 1
    return files, total


def import_responsiveness(db_path: Path, paths: list, *, jobs: int = 1, stroke_every_s: float = 2.0,
                          timeout_s: float = 3600.0, settings_path: Path | None = None) -> dict:
    """Import ``paths`` through a :class:`MainWindow` while measuring the event loop.

    The window opens the starter library (``SKETCHANIM_DATA_DIR`` must point at a scratch
    folder) with ``db_path`` as its import target. Returns ``{"gaps_ms": array of the intervals
    between 10 ms timer ticks during the import, "progress": [(seconds, dialog value), ...],
    "strokes": [(sent, recorded)...], "report": ImportReport, "seconds", "paint_count"}``.
    """
    from PyQt6.QtCore import QEvent, QPointF, QSettings, Qt, QTimer
    from PyQt6.QtGui import QInputDevice, QPointingDevice, QTabletEvent
    from PyQt6.QtWidgets import QApplication

    from sketchanim.app.main_window import MainWindow
    from sketchanim.storage.library import DatabaseChoice, Library, build_starter_database

    app = QApplication.instance() or QApplication(sys.argv[:1])
    starter = build_starter_database()
    lib = Library(starter)
    settings = QSettings(str(settings_path or (Path(tempfile.mkdtemp()) / "load.ini")), QSettings.Format.IniFormat)
    w = MainWindow(lib, choice=DatabaseChoice(starter, True, True, Path(db_path)), settings=settings)
    w.show_error_dialogs = False
    w.show()
    app.processEvents()
    canvas = w.canvas
    paints = [0]
    real_paint = canvas.paintEvent

    def counting_paint(ev):
        paints[0] += 1
        return real_paint(ev)

    canvas.paintEvent = counting_paint
    caps = QInputDevice.Capability.Position | QInputDevice.Capability.Pressure
    pen = QPointingDevice("load pen", 78, QInputDevice.DeviceType.Stylus, QPointingDevice.PointerType.Pen, caps, 1, 3)

    def send(kind, x, y):
        buttons = Qt.MouseButton.NoButton if kind == QEvent.Type.TabletRelease else Qt.MouseButton.LeftButton
        pt = QPointF(float(x), float(y))
        ev = QTabletEvent(kind, pen, pt, QPointF(canvas.mapToGlobal(pt)), 0.6, 0.0, 0.0, 0.0, 0.0, 0.0,
                          Qt.KeyboardModifier.NoModifier, Qt.MouseButton.LeftButton, buttons)
        QApplication.sendEvent(canvas, ev)
        return ev.isAccepted()

    strokes: list[tuple[int, int]] = []

    def stroke():
        # a spine-like vertical stroke; the model records it as the next body stroke
        before = len(w.sketch.strokes)
        cx = 300 + 40 * (len(strokes) % 8)
        send(QEvent.Type.TabletPress, cx, 200)
        for k in range(1, 20):
            send(QEvent.Type.TabletMove, cx + 0.5 * k, 200 + 12 * k)
        send(QEvent.Type.TabletRelease, cx + 10, 440)
        strokes.append((before, len(w.sketch.strokes)))
        if len(w.sketch.strokes) >= 5:  # stay below a full figure: no query runs meanwhile
            w.sketch.clear()

    ticks: list[float] = []
    t_done: list[float] = []
    timer = QTimer()
    timer.setTimerType(Qt.TimerType.PreciseTimer)
    timer.setInterval(10)
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    progress: list[tuple[float, int]] = []
    done = {}
    t0 = time.perf_counter()
    worker = w.start_import(paths, jobs=jobs)
    # connected after the window's LibraryController: this runs once its _import_finished has returned
    worker.finished_report.connect(lambda rep, cancelled, err: (t_done.append(time.perf_counter()),
                                                                done.update(report=rep, cancelled=cancelled, error=err)))
    cpu0, main0 = time.process_time(), time.thread_time()
    timer.start()
    last_stroke = time.perf_counter()
    while not done and time.perf_counter() - t0 < timeout_s:
        app.processEvents()
        dlg = w.library_ctl._progress  # the import's progress dialog
        if dlg is not None and (not progress or progress[-1][1] != dlg.value()):
            progress.append((time.perf_counter() - t0, dlg.value()))
        if time.perf_counter() - last_stroke > stroke_every_s:
            stroke()
            last_stroke = time.perf_counter()
        time.sleep(0.001)
    seconds = time.perf_counter() - t0
    # the window switches to the imported library after the import: on the UI thread in the
    # finish handler, or (read in the background) whenever its signal arrives; wait for it
    t_swap = None
    while done and not done.get("error") and time.perf_counter() - t0 < timeout_s + 300:
        lib_path = getattr(w.library, "path", None)
        if lib_path is not None and Path(lib_path) == Path(db_path):
            t_swap = time.perf_counter()
            break
        app.processEvents()
        time.sleep(0.001)
    t_tail = time.perf_counter()
    while time.perf_counter() - t_tail < 0.5:  # the tick after the last handler closes its gap
        app.processEvents()
        time.sleep(0.001)
    timer.stop()
    cpu, main_cpu = time.process_time() - cpu0, time.thread_time() - main0
    worker.wait(60000)
    app.processEvents()
    tk = np.array(ticks)
    gaps = np.diff(tk) * 1e3 if len(ticks) > 1 else np.zeros(0)
    # gaps that ended before the finish signal was handled: the import itself; the gap that
    # spans it holds _import_finished (progress dialog closed, library reloaded on the UI thread)
    td = t_done[0] if t_done else np.inf
    ends = tk[1:] if len(tk) > 1 else np.zeros(0)
    during = gaps[ends < td]
    spans = np.nonzero((tk[:-1] < td) & (ends >= td))[0] if len(tk) > 1 else []
    finish = float(gaps[spans[0]]) if len(spans) else float("nan")
    after = gaps[ends >= td]  # from the finish signal to the library swap and 0.5 s on
    after_max = float(after.max()) if len(after) else float("nan")
    order = np.argsort(gaps)[::-1][:5]
    top = [(float(gaps[i]), float(tk[i] - t0)) for i in order]
    out = {"gaps_ms": gaps, "gaps_during_ms": during, "finish_gap_ms": finish, "after_max_ms": after_max,
           "swap_s": None if t_swap is None or not t_done else t_swap - t_done[0], "top_gaps": top,
           "progress": progress, "strokes": strokes, "seconds": seconds, "cpu_s": cpu, "main_cpu_s": main_cpu,
           "paint_count": paints[0], "window": w, "library": lib, **done}
    return out


def gap_stats(gaps: np.ndarray) -> dict:
    return {"n": int(len(gaps)), "max": float(gaps.max()), "p99": float(np.percentile(gaps, 99)),
            "p50": float(np.median(gaps))}


# --------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--queries", type=int, default=10_000)
    ap.add_argument("--files", type=int, default=len(QUERY_FILES), help="real takes added to the starter library")
    ap.add_argument("--import-frames", type=int, default=400_000)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--skip-queries", action="store_true")
    ap.add_argument("--skip-import", action="store_true")
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "mocap")
    ap.add_argument("--extrapolate", type=int, default=4_000_000, help="frames to extrapolate the import figures to")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder (import set, databases)")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="sketchanim-load-"))
    try:
        return _main(args, tmp)
    finally:
        if args.keep:
            print(f"scratch folder kept: {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


def _commit() -> str:
    try:
        return subprocess.run(["git", "-C", str(REPO), "describe", "--always", "--dirty"], capture_output=True,
                              text=True, timeout=10).stdout.strip() or "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


def _main(args, tmp: Path) -> int:
    print(f"commit {_commit()}; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"nice {os.nice(0)}; {os.cpu_count()} CPUs")
    os.environ["SKETCHANIM_DATA_DIR"] = str(tmp / "data")
    os.environ["SKETCHANIM_DB"] = str(tmp / "never-used.sqlite")

    if not args.skip_queries:
        t = time.perf_counter()
        db = build_query_db(tmp / "query.sqlite", args.data, QUERY_FILES[: args.files])
        from sketchanim.storage.db import Database

        with Database.open(db, create=False) as d:
            n_snap, n_clips = d.count("snapshots"), d.count("clips")
        print(f"query db: {n_clips} clips, {n_snap:,} snapshots (built in {time.perf_counter() - t:.0f} s)")
        docs = make_queries(db, args.queries)
        poses = tmp / "poses.jsonl"
        poses.write_text("".join(json.dumps(d) + "\n" for d in docs))
        r = run_query_stream(db, poses, args.queries)
        assert r["returncode"] == 0 and r["answers"] == args.queries, (r["returncode"], r["answers"], r["stderr"][-2000:])
        el = np.array(r["elapsed_ms"])
        print(f"{r['answers']:,} queries: start-up {r['startup_s']:.1f} s, then {r['answers'] / r['seconds']:.1f} "
              f"queries/s; per query median {np.median(el):.2f} ms, p99 {np.percentile(el, 99):.2f} ms")
        print("RSS curve (answers: MiB): " + ", ".join(f"{k}: {v / 1024:.1f}" for k, v in r["rss"][::5] + r["rss"][-1:]))
        warm = min(1000, args.queries // 2)
        base, end, g = rss_growth_kb(r["rss"], warm)
        print(f"RSS at {warm}: {base / 1024:.1f} MiB, at {r['rss'][-1][0]}: {end / 1024:.1f} MiB, "
              f"growth {g / 1024:+.2f} MiB ({100 * g / base:+.2f}%)")

    if not args.skip_import:
        t = time.perf_counter()
        files, frames = write_import_set(tmp / "import", args.data, args.import_frames)
        print(f"import set: {len(files)} BVH files, {frames:,} frames (written in {time.perf_counter() - t:.0f} s)")
        r = import_responsiveness(tmp / "imported.sqlite", [tmp / "import"], jobs=args.jobs)
        st = gap_stats(r["gaps_ms"])
        rep = r.get("report")
        print(f"import through MainWindow.start_import: {r['seconds']:.0f} s, {frames / r['seconds']:,.0f} frames/s, "
              f"{len(rep.imported) if rep else '?'} imported, error {r.get('error')!r}")
        print(f"CPU: process {r['cpu_s']:.0f} s ({100 * r['cpu_s'] / r['seconds']:.0f}% of one core), main thread "
              f"{r['main_cpu_s']:.1f} s; load average now {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print(f"event loop (10 ms timer, {st['n']:,} ticks): max gap {st['max']:.1f} ms, p99 {st['p99']:.1f} ms, "
              f"median {st['p50']:.1f} ms; gaps > 100 ms: {int((r['gaps_ms'] > 100).sum())}")
        d = r["gaps_during_ms"]
        if len(d):
            sd = gap_stats(d)
            print(f"  while importing ({sd['n']:,} ticks): max {sd['max']:.1f} ms, p99 {sd['p99']:.1f} ms, median "
                  f"{sd['p50']:.1f} ms; > 100 ms: {int((d > 100).sum())}, > 500 ms: {int((d > 500).sum())}")
        print(f"  the gap holding the end of the import (LibraryController._import_finished): "
              f"{r['finish_gap_ms']:.1f} ms; "
              f"the window showed the imported library {r['swap_s'] if r['swap_s'] is None else round(r['swap_s'], 2)} s "
              f"later, longest gap from the finish to 0.5 s after that: {r['after_max_ms']:.1f} ms")
        print("  longest gaps (ms at s): " + ", ".join(f"{g:.0f} at {t:.1f}" for g, t in r["top_gaps"]))
        n = args.extrapolate
        k = n / frames
        print(f"per frame: {1e6 * r['seconds'] / frames:.0f} us wall, {1e6 * r['cpu_s'] / frames:.0f} us CPU; "
              f"at this rate {n:,} frames would take {k * r['seconds'] / 60:.0f} min of import "
              f"(~{k * len(files):,.0f} files), the finish gap (linear in the library's snapshots) "
              f"~{k * r['finish_gap_ms'] / 1e3:.1f} s (compare two sizes to see whether the gaps while "
              f"importing grow with the database)")
        print(f"progress dialog updates: {len(r['progress'])} (last value {r['progress'][-1][1] if r['progress'] else None}); "
              f"strokes recorded mid-import: {sum(b == a + 1 for a, b in r['strokes'])}/{len(r['strokes'])}; "
              f"canvas paints: {r['paint_count']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
