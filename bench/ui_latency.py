"""UI latency of the application window on a 200k-snapshot library, and the preview frame rate.

Figures printed:

- **pen-up -> results shown**: from the TabletRelease of a sketch's last stroke on the canvas
  to the results' previews being on screen (query in the worker thread, results model, first
  render of the previews in view), median / 90th percentile over ``--n`` sketches (default 50).
  Goal <= 100 ms. Its breakdown (medians): pen-up -> query asked (the key poses' SketchQuery
  built on the UI thread: the strokes' reconstruction), asked -> started on the query thread,
  the library query
  (``QueryOutcome.elapsed_ms``; numba threads used; clips read from the database during the
  measured queries), query done -> answer on the UI thread, answer -> previews shown (results
  model, first render: tiles drawn and render time). CPU seconds of the process and the load
  average are printed beside the wall times.
- **motion curve pen-up -> results shown**: the same, for a motion curve drawn (M, then the pen)
  on each completed figure: the trajectory of a hand or foot over the second around the drawn
  frame, as the sketch's camera sees it, which the window's query answers with the curve
  re-ranking (Eq. 5). Goal <= 120 ms.
- ``--ab threads|hold|cache|switch``: the same, alternating sketch by sketch between two variants in
  one process (A: as the window runs; B: ``threads`` the other thread count (1 where the
  window's rule chose more, else all cores), ``hold`` previews keep animating during queries,
  ``cache`` the clip cache emptied before each query, as on a library too big for it,
  ``switch`` a 1 ms GIL switch interval), each variant's figures printed.
- Before the sketches the bench waits, as a person opening the window would, for the kernels'
  warm-up and the clip prefetch (both on the query thread), and prints how long they took.
- **preview frame rate** with 12 animated results: frames of the grid rendered per second while
  playing (``ResultsPanel.measured_fps``) and the median time of one render + read-back (one
  render for the previews in view). Goal >= 30 fps.

The library: every CMU take of the shared mocap folder (``cmu-asfamc`` ASF/AMC and
``cmu-iclone`` BVH, about 77k frames) is imported with the project's importer, then turned into
a big database through the database API: each take is written in up to four variants
(as captured; mirrored left/right; both with a smooth +-2 cm per-joint wobble), positions-only,
and with snapshot thresholds so low (``--thresholds``) that nearly every frame is a snapshot,
until ``--snapshots`` (default 200,000) is reached. That is denser than the 15/45 degree rule
would give from this much motion, but every snapshot is a real (or lightly varied) human pose,
which is what the matcher's cost depends on. The database is cached in ``bench/out/``.

Sketches: random frames of the library, projected by random cameras and drawn as hand-made
strokes (``core.sketchgen``), sent to the canvas as QTabletEvents. Both cases go the window's
one way: the canvas, the key poses' :class:`~sketchanim.core.sketchquery.SketchQuery`, the
:class:`~sketchanim.app.controllers.live_query.LiveQuery`'s query thread, ``Library.query``.

Usage: python bench/ui_latency.py [--n 50] [--short] [--ab threads|hold|cache|switch] [--threads N]
[--snapshots 200000] [--rebuild] [--data ../shared/mocap]
Runs on Qt's offscreen platform unless QT_QPA_PLATFORM says otherwise.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "out"


def build_library(path: Path, data: Path, target: int, thresholds: float, jobs: int) -> None:
    from sketchanim.core.clip import CanonicalClip
    from sketchanim.core.skeleton import MIRROR_INDEX
    from sketchanim.storage.db import Database, prepare_clip
    from sketchanim.storage.importer import import_paths

    real = path.with_name(path.stem + "-real.sqlite")
    t0 = time.perf_counter()
    with Database.open(real) as db:
        rep = import_paths(db, [data / "cmu-asfamc", data / "cmu-iclone"], jobs=jobs, progress=True)
        print(f"imported {len(rep.imported)} takes ({len(rep.present)} already there, {len(rep.failed)} failed) "
              f"in {time.perf_counter() - t0:.0f} s", flush=True)
        clips = [db.clip_motion(c.id) for c in db.clips()]
    for p in (path, Path(str(path) + "-wal"), Path(str(path) + "-shm")):
        p.unlink(missing_ok=True)
    rng = np.random.default_rng(0)
    total = 0
    t0 = time.perf_counter()
    with Database.open(path) as db:
        for variant in range(4):
            for k, clip in enumerate(clips):
                if total >= target:
                    break
                pos = np.asarray(clip.positions, np.float64)
                if variant % 2 == 1:  # mirrored: left <-> right, x negated
                    pos = pos[:, MIRROR_INDEX] * np.array([-1.0, 1.0, 1.0])
                if variant >= 2:  # smooth per-joint wobble, +-2 cm
                    n = len(pos)
                    tt = np.linspace(0, 1, n)[:, None, None]
                    ph = rng.uniform(0, 2 * np.pi, (1, 18, 3))
                    fr = rng.uniform(0.5, 3.0, (1, 18, 3)) * max(1.0, n / clip.fps / 4)
                    pos = pos + 0.02 * np.sin(2 * np.pi * fr * tt + ph)
                c = CanonicalClip(positions=pos.astype(np.float32), fps=clip.fps, source=f"{clip.source}#v{variant}",
                                  kind=clip.kind, motion=None, mapping=clip.mapping, units=clip.units,
                                  scale_to_m=clip.scale_to_m, up_axis=clip.up_axis, warnings=())
                sha = hashlib.sha256(f"bench:{variant}:{clip.source}".encode()).hexdigest()
                prep = prepare_clip(c, sha256=sha, mean_deg=thresholds, max_deg=thresholds)
                room = target - total
                if prep.n_snapshots > room:  # cut the last clip's snapshots to land on the target
                    keep = slice(0, room)
                    prep = replace(prep, snap_frames=prep.snap_frames[keep], snap_positions=prep.snap_positions[keep],
                                   snap_yaw=prep.snap_yaw[keep], snap_pelvis=prep.snap_pelvis[keep],
                                   clip=dict(prep.clip, n_snapshots=room))
                db.add_prepared(prep)
                total += prep.n_snapshots
            print(f"variant {variant}: {total:,} snapshots so far ({time.perf_counter() - t0:.0f} s)", flush=True)
        print(f"bench library: {db.info()['clips']} clips, {db.info()['snapshots']:,} snapshots", flush=True)


def bench_window(lib):
    """The application window on ``lib``, shown at 1500 x 1000 with its settings in the data
    folder's ``bench.ini`` and no error dialogs (a bench has nobody to click them)."""
    from PyQt6.QtCore import QSettings

    from sketchanim.app.main_window import MainWindow

    settings = QSettings(str(Path(os.environ["SKETCHANIM_DATA_DIR"]) / "bench.ini"), QSettings.Format.IniFormat)
    w = MainWindow(lib, settings=settings)
    w.show_error_dialogs = False
    w.resize(1500, 1000)
    w.show()
    return w


def pen_sender(canvas):
    """``send(kind, xy, pressure)``: one real QTabletEvent of a stylus to ``canvas``."""
    from PyQt6.QtCore import QEvent, QPointF, Qt
    from PyQt6.QtGui import QInputDevice, QPointingDevice, QTabletEvent
    from PyQt6.QtWidgets import QApplication

    caps = QInputDevice.Capability.Position | QInputDevice.Capability.Pressure
    pen = QPointingDevice("bench pen", 77, QInputDevice.DeviceType.Stylus, QPointingDevice.PointerType.Pen, caps, 1, 3)

    def send(kind, xy, p):
        buttons = Qt.MouseButton.NoButton if kind == QEvent.Type.TabletRelease else Qt.MouseButton.LeftButton
        pt = QPointF(float(xy[0]), float(xy[1]))
        QApplication.sendEvent(canvas, QTabletEvent(kind, pen, pt, QPointF(canvas.mapToGlobal(pt)), float(p), 0.0, 0.0,
                                                    0.0, 0.0, 0.0, Qt.KeyboardModifier.NoModifier,
                                                    Qt.MouseButton.LeftButton, buttons))

    return send


def wait(app, cond, timeout=30.0) -> bool:
    """Run the window's event loop until ``cond()`` holds (checked every 5 ms) or ``timeout`` s.

    The loop sleeps between events, as it does for a person: a polling loop that spins on
    ``processEvents`` keeps a core busy and takes the GIL thousands of times a second, which
    slowed the 2-thread query it was timing by about a quarter. The latency itself is the
    window's own measurement (pen-up to the first render of the answer), not this loop's.
    """
    from PyQt6.QtCore import QEventLoop, QTimer

    if cond():
        return True
    loop = QEventLoop()
    poll, deadline = QTimer(), QTimer()
    poll.setInterval(5)
    poll.timeout.connect(lambda: loop.quit() if cond() else None)
    deadline.setSingleShot(True)
    deadline.timeout.connect(loop.quit)
    poll.start()
    deadline.start(int(timeout * 1000))
    loop.exec()
    poll.stop()
    deadline.stop()
    return bool(cond())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=50, help="sketches")
    ap.add_argument("--snapshots", type=int, default=200_000)
    ap.add_argument("--thresholds", type=float, default=0.5, help="snapshot mean/max degrees for the big library")
    ap.add_argument("--db", type=Path, default=OUT / "ui_latency.sqlite")
    ap.add_argument("--rebuild", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--threads", type=int, default=None, help="numba threads per query (default: the library's rule)")
    ap.add_argument("--seconds", type=float, default=5.0, help="preview playing time measured")
    ap.add_argument("--short", action="store_true", help="quick run: 12 sketches, 2 s of preview playing")
    ap.add_argument("--ab", choices=("threads", "hold", "cache", "switch"), default=None,
                    help="alternate sketch by sketch between the window's way (A) and a variant (B)")
    ap.add_argument("--data", type=Path, default=Path(os.environ.get(
        "SKETCHANIM_TEST_DATA", str(REPO.parent / "shared" / "mocap"))))
    args = ap.parse_args(argv)
    if args.short:
        args.n, args.seconds = min(args.n, 12), min(args.seconds, 2.0)
    OUT.mkdir(parents=True, exist_ok=True)
    if args.rebuild or not args.db.exists():
        build_library(args.db, args.data, args.snapshots, args.thresholds, args.jobs)

    os.environ.setdefault("SKETCHANIM_DATA_DIR", tempfile.mkdtemp(prefix="sketchanim-bench-"))
    from PyQt6.QtCore import QEvent
    from PyQt6.QtWidgets import QApplication

    from sketchanim.core.sketchgen import generate_sketch
    from sketchanim.core.skeleton import CANONICAL_INDEX
    from sketchanim.storage.library import Library

    app = QApplication.instance() or QApplication(sys.argv[:1])
    t0 = time.perf_counter()
    lib = Library(args.db)
    print(f"library {args.db.name}: {lib.n_clips} clips, {lib.n_snapshots:,} snapshots "
          f"(loaded and indexed in {time.perf_counter() - t0:.1f} s)")
    w = bench_window(lib)
    app.processEvents()
    canvas = w.canvas
    ticks = iter(range(10**9))
    canvas.clock = lambda: 1000.0 + 0.008 * next(ticks)
    send = pen_sender(canvas)

    # time stamps of the library query inside the worker, to split the latency
    stamps: list[tuple[float, float, float, int]] = []
    real_query = lib.query
    variant = {"b": False, "a_threads": 1}

    def timed_query(*a, **kw):
        if args.threads is not None:
            kw.setdefault("threads", args.threads)
        if variant["b"] and args.ab == "threads":  # the other choice than the rule's last one
            import numba

            kw["threads"] = 1 if variant["a_threads"] > 1 else numba.config.NUMBA_NUM_THREADS
        t, c = time.perf_counter(), time.thread_time()
        try:
            return real_query(*a, **kw)
        finally:
            stamps.append((t, time.perf_counter(), (time.thread_time() - c) * 1e3, lib.last_threads))
            if not variant["b"]:
                variant["a_threads"] = lib.last_threads

    lib.query = timed_query
    # a person opens the window and takes seconds to draw: the kernels' warm-up and the clip
    # prefetch run meanwhile (both on the query thread); wait for them as a person would
    t0 = time.perf_counter()
    wait(app, lambda: w.engine_ready_s is not None, timeout=120)
    t_engine = time.perf_counter() - t0
    wait(app, lambda: not w.runner._prefetch, timeout=60)
    print(f"window open: matching engine ready after {t_engine:.1f} s, clip cache filled after "
          f"{time.perf_counter() - t0:.1f} s ({lib.cache_bytes / 1e6:.0f} MB, {lib.n_clip_loads} clips read)")
    shown: list[tuple[int, float]] = []
    w.results_shown.connect(lambda g, ms: shown.append((g, time.perf_counter())))
    rng = np.random.default_rng(1)
    clips = lib.clips()
    rows = {False: [], True: []}  # the body stroke's pen-up, by variant (B: True)
    curve_rows = {False: [], True: []}  # the motion curve's pen-up
    warm = 3
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cpu0, wall0 = time.process_time(), time.perf_counter()
    prefetch_done_at = None

    def pen_up(pts, k: int) -> dict | None:
        """Draw ``pts`` on the canvas, time its pen-up to the results shown; the row of figures."""
        send(QEvent.Type.TabletPress, pts[0, :2], pts[0, 3])
        for p in pts[1:-1]:
            send(QEvent.Type.TabletMove, p[:2], p[3])
        if args.ab == "cache":
            if variant["b"]:
                lib.clear_cache()
            else:  # A: the cache as the window's prefetch leaves it (refilled after a B query)
                while lib.prefetch(1.0):
                    pass
        shown.clear()
        stamps.clear()
        loads0 = lib.n_clip_loads
        c_up = time.process_time()
        t_up = time.perf_counter()
        send(QEvent.Type.TabletRelease, pts[-1, :2], pts[-1, 3])
        gen = w.results_model.generation
        ok = wait(app, lambda: any(gg == gen for gg, _ in shown), timeout=30)
        if not ok:
            print(f"sketch {k}: no results ({w.results_model.message or w.last_error})")
            return None
        t_shown = next(t for gg, t in shown if gg == gen)
        q0, q1, q_cpu, q_threads = stamps[-1]
        st = w.last_latency_stamps
        return dict(
            total=(t_shown - t_up) * 1e3, cpu=(time.process_time() - c_up) * 1e3,
            up_to_submit=(st["submitted"] - t_up) * 1e3, submit_to_start=(q0 - st["submitted"]) * 1e3,
            query=w.results_model.elapsed_ms, query_cpu=q_cpu, threads=q_threads,
            to_answer=(st["answered"] - q1) * 1e3, answer_to_shown=(t_shown - st["answered"]) * 1e3,
            render=w.results.render_ms[-1], tiles=len(w.results._drawn), n_results=len(w.results_model),
            loads=lib.n_clip_loads - loads0)

    for k in range(args.n + warm):
        variant["b"] = args.ab is not None and k % 2 == 1
        w.hold_previews_during_query = not (variant["b"] and args.ab == "hold")
        if args.ab == "switch":
            sys.setswitchinterval(0.001 if variant["b"] else 0.005)
        c = clips[int(rng.integers(len(clips)))]
        world = lib.clip_positions(c.id)
        half = int(round(0.5 * c.fps))  # the curve covers the second around the drawn frame
        f = int(rng.integers(half, max(half + 1, len(world) - half)))
        g = generate_sketch(world[f], rng, canvas=(canvas.width(), canvas.height()))
        w.keyposes.clear()
        w.sketch.set_curve_mode(None)
        for s in g.sketch.strokes[:-1]:  # the first five strokes, then wait as a user would
            w.sketch.add_stroke(s.points)
        wait(app, lambda: not w.runner.busy)
        if prefetch_done_at is None and not w.runner._prefetch:
            prefetch_done_at = k
        row = pen_up(g.sketch.strokes[-1].points, k)
        if row is None:
            continue
        if k >= warm:
            rows[variant["b"]].append(row)
        # the motion curve: the hand or foot that travels furthest, drawn at a person's pace
        frames = world[max(0, f - half):f + half + 1]
        trails = [g.camera.project(frames[:, CANONICAL_INDEX[j]]) for j in ("l_hand", "r_hand", "l_foot", "r_foot")]
        xy = max(trails, key=lambda t: float(np.linalg.norm(np.diff(t, axis=0), axis=1).sum()))
        t = np.linspace(0.0, 0.6, len(xy))
        w.sketch.set_curve_mode("motion")
        wait(app, lambda: not w.runner.busy)
        row = pen_up(np.c_[xy, t, np.full(len(t), 0.6)], k)
        if row is not None and k >= warm:
            if w.live.outcome is None or w.live.outcome.query is None or w.live.outcome.query.n_curves != 1:
                print(f"sketch {k}: the curve was not part of the query")
                continue
            curve_rows[variant["b"]].append(row)
    cpu_s, wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
    load1 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")

    def report(label, rs, goal=100):
        if not rs:
            return
        col = {key: np.array([r[key] for r in rs], float) for key in rs[0]}
        lat, q = col["total"], col["query"]
        med = {key: float(np.median(v)) for key, v in col.items()}
        print(f"\n{label}pen-up -> results shown, {len(lat)} sketches on {lib.n_snapshots:,} snapshots: "
              f"median {med['total']:.0f} ms, p90 {np.percentile(lat, 90):.0f} ms, max {lat.max():.0f} ms "
              f"(goal <= {goal} ms); process CPU median {med['cpu']:.0f} ms")
        print(f"  breakdown (medians): pen-up -> query asked (SketchQuery built: the strokes' reconstruction)"
              f" {med['up_to_submit']:.1f} ms"
              f" | asked -> started on the query thread {med['submit_to_start']:.1f} ms"
              f" | library query {med['query']:.1f} ms (p90 {np.percentile(q, 90):.0f}; its thread's CPU "
              f"{med['query_cpu']:.0f} ms, {med['threads']:.0f} numba thread(s), clips read per query: mean "
              f"{col['loads'].mean():.1f})"
              f" | query done -> answer on the UI thread {med['to_answer']:.1f} ms"
              f" | answer -> shown {med['answer_to_shown']:.1f} ms"
              f" (p90 {np.percentile(col['answer_to_shown'], 90):.0f};"
              f" first render {med['render']:.1f} ms for {med['tiles']:.0f} previews in view)")
        print(f"  results per query: {int(med['n_results'])}")

    names = {"threads": "the other numba thread count", "hold": "previews animating during queries",
             "switch": "GIL switch interval 1 ms", "cache": "clip cache emptied before each query"}
    if args.ab:
        report("A (the window's way): ", rows[False])
        report(f"B ({names[args.ab]}): ", rows[True])
        report("A (the window's way), motion curve: ", curve_rows[False], goal=120)
        report(f"B ({names[args.ab]}), motion curve: ", curve_rows[True], goal=120)
    else:
        report("", rows[False])
        report("motion curve: ", curve_rows[False], goal=120)
    print(f"\nmeasured loop: {wall_s:.1f} s wall, {cpu_s:.1f} s process CPU; load average {load0:.1f} at the start, "
          f"{load1:.1f} at the end, {os.cpu_count()} cores; clip prefetch "
          + (f"done before sketch {prefetch_done_at}" if prefetch_done_at is not None else "not done")
          + f" ({lib.cache_bytes / 1e6:.0f} MB cached)")
    if not rows[False]:
        return 1
    w.results.scroll.verticalScrollBar().setValue(0)

    # preview frame rate with 12 animated results
    assert len(w.results_model) == 12, len(w.results_model)
    w.results.set_playing(True)
    w.results.render_ms.clear()
    n0, t0 = w.results.n_renders, time.perf_counter()
    fps_samples = []
    while time.perf_counter() - t0 < args.seconds:
        app.processEvents()
        time.sleep(0.001)
        if time.perf_counter() - t0 > 1.0 and len(fps_samples) < 1000:
            fps_samples.append(w.results.measured_fps)
    dt = time.perf_counter() - t0
    frames = w.results.n_renders - n0
    rms = np.median(w.results.render_ms)
    print(f"preview frame rate, 12 animated results ({len(w.results._drawn)} in view, drawn in one render of "
          f"{w.results.scene.cols * w.results.scene.tile_w}x{w.results.scene.rows * w.results.scene.tile_h} px): "
          f"{frames / dt:.1f} fps over {dt:.1f} s (goal >= 30); one render + read-back: median {rms:.1f} ms "
          f"(= {1000 / rms:.0f} fps if rendering alone)")
    try:
        print(f"machine load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    except OSError:
        pass
    w.close()
    lib.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
