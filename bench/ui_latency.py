"""UI latency of the application window on a 200k-snapshot library, and the preview frame rate.

Figures printed:

- **pen-up -> results shown**: from the TabletRelease of a sketch's last stroke on the canvas
  to the results' previews being on screen (query in the worker thread, results model, first
  render of the 12 previews), median / 90th percentile over ``--n`` sketches (default 50). Goal
  <= 100 ms. The library query's own time (``QueryOutcome.elapsed_ms``) is printed beside it.
- **preview frame rate** with 12 animated results: frames of the whole grid rendered per second
  while playing (``ResultsPanel.measured_fps``) and the median time of one render + read-back
  (one render for all 12 previews). Goal >= 30 fps.

The library: every CMU take of the shared mocap folder (``cmu-asfamc`` ASF/AMC and
``cmu-iclone`` BVH, about 77k frames) is imported with the project's importer, then turned into
a big database through the database API: each take is written in up to four variants
(as captured; mirrored left/right; both with a smooth +-2 cm per-joint wobble), positions-only,
and with snapshot thresholds so low (``--thresholds``) that nearly every frame is a snapshot,
until ``--snapshots`` (default 200,000) is reached. That is denser than the 15/45 degree rule
would give from this much motion, but every snapshot is a real (or lightly varied) human pose,
which is what the matcher's cost depends on. The database is cached in ``bench/out/``.

Sketches: random frames of the library, projected by random cameras and drawn as hand-made
strokes (``core.sketchgen``), sent to the canvas as QTabletEvents.

Usage: python bench/ui_latency.py [--n 50] [--snapshots 200000] [--rebuild] [--data ../shared/mocap]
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


def wait(app, cond, timeout=30.0) -> bool:
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        app.processEvents()
        if cond():
            return True
        time.sleep(0.0005)
    return False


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
    ap.add_argument("--data", type=Path, default=Path(os.environ.get(
        "SKETCHANIM_TEST_DATA", str(REPO.parent / "shared" / "mocap"))))
    args = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    if args.rebuild or not args.db.exists():
        build_library(args.db, args.data, args.snapshots, args.thresholds, args.jobs)

    os.environ.setdefault("SKETCHANIM_DATA_DIR", tempfile.mkdtemp(prefix="sketchanim-bench-"))
    from PyQt6.QtCore import QEvent, QPointF, QSettings, Qt
    from PyQt6.QtGui import QInputDevice, QPointingDevice, QTabletEvent
    from PyQt6.QtWidgets import QApplication

    from sketchanim.app.main_window import MainWindow
    from sketchanim.core.sketchgen import generate_sketch
    from sketchanim.storage.library import Library

    app = QApplication.instance() or QApplication(sys.argv[:1])
    t0 = time.perf_counter()
    lib = Library(args.db)
    print(f"library {args.db.name}: {lib.n_clips} clips, {lib.n_snapshots:,} snapshots "
          f"(loaded and indexed in {time.perf_counter() - t0:.1f} s)")
    settings = QSettings(str(Path(os.environ["SKETCHANIM_DATA_DIR"]) / "bench.ini"), QSettings.Format.IniFormat)
    w = MainWindow(lib, settings=settings)
    w.show_error_dialogs = False
    w.resize(1500, 1000)
    w.show()
    app.processEvents()
    canvas = w.canvas
    ticks = iter(range(10**9))
    canvas.clock = lambda: 1000.0 + 0.008 * next(ticks)
    caps = QInputDevice.Capability.Position | QInputDevice.Capability.Pressure
    pen = QPointingDevice("bench pen", 77, QInputDevice.DeviceType.Stylus, QPointingDevice.PointerType.Pen, caps, 1, 3)

    def send(kind, xy, p):
        buttons = Qt.MouseButton.NoButton if kind == QEvent.Type.TabletRelease else Qt.MouseButton.LeftButton
        pt = QPointF(float(xy[0]), float(xy[1]))
        QApplication.sendEvent(canvas, QTabletEvent(kind, pen, pt, QPointF(canvas.mapToGlobal(pt)), float(p), 0.0, 0.0,
                                                    0.0, 0.0, 0.0, Qt.KeyboardModifier.NoModifier,
                                                    Qt.MouseButton.LeftButton, buttons))

    # time stamps of the library query inside the worker, to split the latency
    stamps: list[tuple[float, float]] = []
    real_query = lib.query

    def timed_query(*a, **kw):
        t = time.perf_counter()
        if args.threads is not None:
            kw.setdefault("threads", args.threads)
        try:
            return real_query(*a, **kw)
        finally:
            stamps.append((t, time.perf_counter()))

    lib.query = timed_query
    shown: list[tuple[int, float]] = []
    w.results_shown.connect(lambda g, ms: shown.append((g, time.perf_counter())))
    rng = np.random.default_rng(1)
    clips = lib.clips()
    latencies, query_ms, n_results, before_ms, after_ms = [], [], [], [], []
    warm = 3
    for k in range(args.n + warm):
        c = clips[int(rng.integers(len(clips)))]
        world = lib.clip_positions(c.id)
        pose = world[int(rng.integers(len(world)))]
        g = generate_sketch(pose, rng, canvas=(canvas.width(), canvas.height()))
        w.sketch.clear()
        for s in g.sketch.strokes[:-1]:  # the first five strokes, then wait as a user would
            w.sketch.add_stroke(s.points)
        wait(app, lambda: not w.runner.busy)
        pts = g.sketch.strokes[-1].points
        send(QEvent.Type.TabletPress, pts[0, :2], pts[0, 3])
        for p in pts[1:-1]:
            send(QEvent.Type.TabletMove, p[:2], p[3])
        shown.clear()
        stamps.clear()
        t_up = time.perf_counter()
        send(QEvent.Type.TabletRelease, pts[-1, :2], pts[-1, 3])
        gen = w.results_model.generation
        ok = wait(app, lambda: any(gg == gen for gg, _ in shown), timeout=30)
        if not ok:
            print(f"sketch {k}: no results ({w.results_model.message or w.last_error})")
            continue
        if k >= warm:
            t_shown = next(t for gg, t in shown if gg == gen)
            latencies.append((t_shown - t_up) * 1e3)
            q0, q1 = stamps[-1]
            before_ms.append((q0 - t_up) * 1e3)
            after_ms.append((t_shown - q1) * 1e3)
            query_ms.append(w.results_model.elapsed_ms)
            n_results.append(len(w.results_model))
    lat = np.array(latencies)
    print(f"\npen-up -> results shown, {len(lat)} sketches on {lib.n_snapshots:,} snapshots: "
          f"median {np.median(lat):.0f} ms, p90 {np.percentile(lat, 90):.0f} ms, max {lat.max():.0f} ms "
          f"(goal <= 100 ms)")
    print(f"  of which the library query: median {np.median(query_ms):.0f} ms, p90 {np.percentile(query_ms, 90):.0f} ms;"
          f" results per query: {int(np.median(n_results))}")
    print(f"  pen-up -> query starts in the worker (stroke reconstruction, signals): median {np.median(before_ms):.0f} ms;"
          f" query done -> previews on screen: median {np.median(after_ms):.0f} ms, p90 {np.percentile(after_ms, 90):.0f} ms")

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
    print(f"preview frame rate, 12 animated results ({w.results.scene.cols * w.results.scene.tile_w}x"
          f"{w.results.scene.rows * w.results.scene.tile_h} px, one render for all): {frames / dt:.1f} fps over {dt:.1f} s "
          f"(goal >= 30); one render + read-back: median {rms:.1f} ms (= {1000 / rms:.0f} fps if rendering alone)")
    try:
        print(f"machine load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    except OSError:
        pass
    w.close()
    lib.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
