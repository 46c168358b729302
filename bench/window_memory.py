"""What the window holds with a large library open (issue 20, "Scale without the memory").

The library: the held-out-like 30 fps library with its 200k distractor snapshots
(``bench/out/harsh-30fps-d200000.sqlite``, :mod:`_heldout`; 889 clips, 204,046 snapshots)
repeated ``--copies`` times (default 10: 2.04M snapshots) by :func:`build_copies`, which copies
the rows in SQLite: every copy's sources get a new path and sha256, its clips new ids, its
``clip_arrays`` rows (the full-rate motion, so ``motion_sha256`` still binds them) are copied
as they are, and its packed snapshots (``clip_snapshots``) are turned about the vertical by a
random yaw and, every other copy, mirrored (bench/latency.py's augmentation: other poses to the
matcher). The per-row ``snapshots`` table is not copied (the window never reads it). A copy's
snapshots therefore do not match its full-rate frames: its frame refinement finds the original
take's poses. That changes which results come back, not what is held.

Opened as the window opens it: :class:`~sketchanim.storage.library.Library` then
:class:`~sketchanim.app.main_window.MainWindow` (Qt offscreen), the kernels warmed up and the
clip cache prefetched (the window does both on its query thread), then ``--queries`` generated
pen sketches drawn into the window's sketch (its results grid and previews render). Printed:
resident memory (``/proc/self/status`` VmRSS, its anonymous and file-backed parts, VmHWM peak)
after each step, and the held memory split into the index (bone vectors, start-view codes,
clip ids / frames / times, the neighbour frames of the refinement), the clip cache, the
previews (the result tiles' pixmaps, the 3D / animation views' textures are not separable
and stay in "the rest"), and the rest (Python, numpy, numba, Qt).

Run:  python bench/window_memory.py [--copies 10] [--queries 8] [--index-store memory|mmap]
      python bench/window_memory.py --copies 1        (the 200k library itself)
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "out"
SOURCE_DB = OUT / "harsh-30fps-d200000.sqlite"


def status_kib() -> dict[str, int]:
    """VmRSS, RssAnon, RssFile, VmHWM of this process (KiB, ``/proc/self/status``)."""
    out = {}
    with open("/proc/self/status") as fh:
        for line in fh:
            key = line.split(":", 1)[0]
            if key in ("VmRSS", "RssAnon", "RssFile", "RssShmem", "VmHWM"):
                out[key] = int(line.split()[1])
    return out


def _mib(kib: int) -> str:
    return f"{kib / 1024:7.0f} MiB"


def show(label: str) -> dict[str, int]:
    s = status_kib()
    print(f"{label:<44} RSS {_mib(s['VmRSS'])} (anon {_mib(s['RssAnon'])}, file {_mib(s['RssFile'])}), "
          f"peak {_mib(s['VmHWM'])}", flush=True)
    return s


# --------------------------------------------------------------------------- the library


def _turned(blob: bytes, yaw: float, mirror: bool) -> bytes:
    from sketchanim.core.skeleton import MIRROR_INDEX

    p = np.frombuffer(blob, "<f4").reshape(-1, 18, 3)
    if mirror:
        p = p[:, MIRROR_INDEX] * np.array([-1, 1, 1], np.float32)
    c, s = np.cos(yaw), np.sin(yaw)
    out = p.astype(np.float32, copy=True)
    out[..., 0], out[..., 2] = c * p[..., 0] + s * p[..., 2], -s * p[..., 0] + c * p[..., 2]
    return out.astype("<f4").tobytes()


def build_copies(src: Path, dst: Path, copies: int, seed: int = 0) -> None:
    """``src`` with its clips repeated ``copies`` times (copy 0 is ``src`` itself) into ``dst``."""
    tmp = dst.with_name(dst.name + ".building")
    for p in (tmp, Path(str(tmp) + "-wal"), Path(str(tmp) + "-shm")):
        p.unlink(missing_ok=True)
    t0 = time.perf_counter()
    with sqlite3.connect(src) as s, sqlite3.connect(tmp) as d:  # a consistent copy (WAL folded in)
        s.backup(d)
    rng = np.random.default_rng(seed)
    turns = [(float(rng.uniform(-np.pi, np.pi)), bool(k % 2)) for k in range(copies)]
    con = sqlite3.connect(tmp)
    con.create_function("newsha", 2, lambda sha, k: hashlib.sha256(f"{sha}:{k}".encode()).hexdigest(),
                        deterministic=True)
    con.create_function("turned", 2, lambda blob, k: _turned(blob, *turns[k]), deterministic=True)
    src_off = int(con.execute("SELECT MAX(id) FROM sources").fetchone()[0])
    clip_off = int(con.execute("SELECT MAX(id) FROM clips").fetchone()[0])
    scols = [r[1] for r in con.execute("PRAGMA table_info(sources)")]
    ccols = [r[1] for r in con.execute("PRAGMA table_info(clips)")]
    base_src = f"id <= {src_off}"
    base_clip = f"<= {clip_off}"
    for k in range(1, copies):
        sel = {c: c for c in scols}
        sel.update(id=f"id + {k * src_off}", path=f"path || '#m{k}'", sha256=f"newsha(sha256, {k})")
        con.execute(f"INSERT INTO sources ({', '.join(scols)}) SELECT {', '.join(sel[c] for c in scols)} "
                    f"FROM sources WHERE {base_src}")
        sel = {c: c for c in ccols}
        sel.update(id=f"id + {k * clip_off}", source_id=f"source_id + {k * src_off}")
        con.execute(f"INSERT INTO clips ({', '.join(ccols)}) SELECT {', '.join(sel[c] for c in ccols)} "
                    f"FROM clips WHERE id {base_clip}")
        con.execute(f"INSERT INTO clip_arrays (clip_id, name, dtype, shape, data) SELECT clip_id + {k * clip_off}, "
                    f"name, dtype, shape, data FROM clip_arrays WHERE clip_id {base_clip}")
        con.execute(f"INSERT INTO clip_snapshots (clip_id, n, frames, positions, yaw, pelvis) SELECT "
                    f"clip_id + {k * clip_off}, n, frames, turned(positions, {k}), yaw, pelvis FROM clip_snapshots "
                    f"WHERE clip_id {base_clip}")
        con.commit()
        print(f"  copy {k}: {time.perf_counter() - t0:.0f} s", flush=True)
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    con.close()
    for suffix in ("-wal", "-shm"):
        Path(str(tmp) + suffix).unlink(missing_ok=True)
    os.replace(tmp, dst)


# --------------------------------------------------------------------------- the breakdown


def index_bytes(lib) -> dict[str, int]:
    """Bytes of the library's index arrays, by part (arrays on a memory map counted apart)."""
    from sketchanim.core.match import coverage

    idx = lib.index
    parts = {"bone vectors": idx.vectors, "start-view codes": idx.codes,
             "clip ids, frames, times": (idx.clip_ids, idx.frames, idx.times)}
    nb = coverage._NEIGHBOURS.get(idx)
    if nb is not None:
        parts["refinement neighbour frames"] = nb
    out = {}
    for name, a in parts.items():
        arrs = a if isinstance(a, tuple) else (a,)
        out[name] = sum(0 if x is None else x.nbytes for x in arrs)
        out[name + " (mapped)"] = sum(0 if x is None else x.nbytes for x in arrs if _mapped(x))
    return out


def _mapped(a) -> bool:
    while a is not None:
        if isinstance(a, np.memmap) or type(a).__name__ == "mmap":
            return True
        a = getattr(a, "base", None)
    return False


def preview_bytes(w) -> int:
    """Bytes of the result tiles' pixmaps (``ResultsPanel.tiles``, each ``tile.image``'s pixmap)."""
    total = 0
    for t in getattr(getattr(w, "results", None), "tiles", ()):
        pm = t.image.pixmap()
        if pm is not None and not pm.isNull():
            total += pm.width() * pm.height() * max(1, pm.depth()) // 8
    return total


def compare_stores(n: int, n_queries: int, seed: int = 3) -> None:
    """The staged search (:func:`match.score_all`) on bench/latency.py's ``n`` augmented snapshots
    and queries (2 % jitter), the index held three ways, queries interleaved: float32 in memory
    (the reference here), float32 on a copy-on-write memory map of a cache file (what
    ``Library(index_store="mmap")`` holds), and float16 values (the bone vectors rounded to
    float16 and widened back, the codes computed from them: what a float16 store would give the
    kernels). Printed: top-10 identity with the float32 index (same snapshots, same order),
    median / p90 wall time, and the bytes each holds."""
    import _devdata
    import latency
    from sketchanim.core import match as M
    from sketchanim.core.match.codes import angle_codes

    base, *_ = _devdata.pseudo_db(_devdata.load_iclone(), 4)
    rng = np.random.default_rng(seed)
    pos = latency.augment(base, n, rng)
    ref = M.SnapshotIndex.build(pos)
    poses = latency.random_queries(pos, n_queries, 0.02, rng)
    queries = [M.prepare_query(p) for p in poses]
    with tempfile.TemporaryDirectory(dir=OUT) as d:
        maps = {}
        for part in ("vectors", "codes"):
            np.save(Path(d) / f"{part}.npy", getattr(ref, part))
            maps[part] = np.asarray(np.load(Path(d) / f"{part}.npy", mmap_mode="c"))
        mapped = M.SnapshotIndex(maps["vectors"], ref.n, ref.clip_ids, ref.frames, ref.times, maps["codes"], ref.code_views)
        v16 = ref.vectors.astype(np.float16).astype(np.float32)
        half = M.SnapshotIndex(v16, ref.n, ref.clip_ids, ref.frames, ref.times, angle_codes(v16, ref.code_views),
                               ref.code_views)
        stores = {"float32 in memory": ref, "float32 memory map": mapped, "float16 values": half}
        for idx in stores.values():
            M.score_all(idx, queries[0])
        times = {k: [] for k in stores}
        same = {k: [] for k in stores}
        for i, q in enumerate(queries):
            top = None
            names = list(stores) if i % 2 == 0 else list(stores)[::-1]
            got = {}
            for k in names:
                t0 = time.perf_counter()
                got[k] = M.score_all(stores[k], q).snapshot[:10]
                times[k].append((time.perf_counter() - t0) * 1e3)
            top = got["float32 in memory"]
            for k in stores:
                same[k].append(np.array_equal(got[k], top))
        print(f"\nindex stores on {n:,} snapshots (bench/latency.py's augmented set), {len(queries)} queries at 2 % "
              f"jitter, interleaved; load average {os.getloadavg()[0]:.1f}")
        print("| store | bytes held (vectors + codes) | top 10 == float32 in memory | median ms | p90 ms |")
        print("|---|---|---|---|---|")
        for k, idx in stores.items():
            held = (idx.vectors.nbytes // (2 if k == "float16 values" else 1) + idx.codes.nbytes) / 2**20
            t = np.asarray(times[k])
            print(f"| {k} | {held:.0f} MiB{' (file pages)' if k.endswith('map') else ''} | "
                  f"{np.mean(same[k]) * 100:.1f} % | {np.median(t):.1f} | {np.percentile(t, 90):.1f} |", flush=True)
        del mapped, maps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--copies", type=int, default=10, help="copies of the 200k library (10: 2.04M snapshots)")
    ap.add_argument("--db", type=Path, default=None, help="default bench/out/window-<copies>x.sqlite")
    ap.add_argument("--rebuild", action="store_true")
    ap.add_argument("--queries", type=int, default=8)
    ap.add_argument("--index-store", choices=("memory", "mmap"), default=None,
                    help="how the library holds its index (default: the library's default)")
    ap.add_argument("--cache-mb", type=float, default=None)
    ap.add_argument("--compare", type=int, default=0, metavar="N",
                    help="compare the index stores on N augmented snapshots instead (bench/latency.py's set)")
    ap.add_argument("--compare-queries", type=int, default=200)
    args = ap.parse_args(argv)
    if args.compare:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        compare_stores(args.compare, args.compare_queries)
        return 0
    db = args.db or (SOURCE_DB if args.copies == 1 else OUT / f"window-{args.copies}x.sqlite")
    if args.rebuild or not db.exists():
        if not SOURCE_DB.exists():
            print(f"{SOURCE_DB}: missing; build it with python bench/robustness.py --harsh --distractors 200000")
            return 2
        print(f"building {db.name}: {args.copies} copies of {SOURCE_DB.name}", flush=True)
        build_copies(SOURCE_DB, db, args.copies)
    os.environ.setdefault("SKETCHANIM_DATA_DIR", tempfile.mkdtemp(prefix="sketchanim-bench-"))
    show("start (python)")
    from PyQt6.QtWidgets import QApplication
    from sketchanim.core.sketchgen import generate_sketch
    from sketchanim.storage import library as L

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from ui_latency import bench_window  # the benches' window (bench/ui_latency.py)

    app = QApplication.instance() or QApplication(sys.argv[:1])
    s_qt = show("Qt, numba, the package imported")
    kw = {}
    if args.index_store:
        kw["index_store"] = args.index_store
    if args.cache_mb is not None:
        kw["cache_mb"] = args.cache_mb
    t0 = time.perf_counter()
    lib = L.Library(db, **kw)
    print(f"library {db.name}: {lib.n_clips} clips, {lib.n_snapshots:,} snapshots, opened in "
          f"{time.perf_counter() - t0:.1f} s")
    s_lib = show("library opened (index built)")
    w = bench_window(lib)
    app.processEvents()
    show("window shown")

    def wait(cond, timeout):
        end = time.perf_counter() + timeout
        while not cond() and time.perf_counter() < end:
            app.processEvents()
            time.sleep(0.002)
        return cond()

    wait(lambda: w.engine_ready_s is not None, 180)
    wait(lambda: not w.runner._prefetch, 120)
    show(f"engine ready, cache prefetched ({lib.cache_bytes / 2**20:.0f} MiB)")
    shown = []
    w.results_shown.connect(lambda g, ms: shown.append((g, ms)))
    rng = np.random.default_rng(1)
    clips = lib.clips()
    times = []
    for k in range(args.queries):
        c = clips[int(rng.integers(len(clips)))]
        world = lib.clip_positions(c.id)
        g = generate_sketch(world[int(rng.integers(len(world)))], rng, canvas=(w.canvas.width(), w.canvas.height()))
        w.keyposes.clear()
        shown.clear()
        for st in g.sketch.strokes:
            w.sketch.add_stroke(st.points)
        wait(lambda: not w.runner.busy and shown, 60)
        times.append(w.results_model.elapsed_ms)
    wait(lambda: not w.runner.busy, 30)
    s_q = show(f"after {args.queries} sketches (query median {np.median(times):.0f} ms)")
    wait(lambda: False, 2.0)  # the result previews play (their renders fill the tiles' pixmaps)
    s_end = show("previews played for 2 s")
    parts = index_bytes(lib)
    idx_total = sum(v for k, v in parts.items() if not k.endswith("(mapped)"))
    idx_mapped = sum(v for k, v in parts.items() if k.endswith("(mapped)"))
    prev = preview_bytes(w)
    cache = lib.cache_bytes
    rss = s_end["VmRSS"] * 1024
    print(f"\nheld with {lib.n_snapshots:,} snapshots open in the window (MiB):")
    for k, v in parts.items():
        if not k.endswith("(mapped)"):
            m = parts[k + " (mapped)"]
            print(f"  index: {k:<32} {v / 2**20:7.0f}" + (f"   ({m / 2**20:.0f} on a memory map: file pages)" if m else ""))
    print(f"  clip cache (world + body frames)        {cache / 2**20:7.0f}   ({len(lib._cache)} clips)")
    print(f"  previews (result tiles' pixmaps)        {prev / 2**20:7.0f}   (resident grew "
          f"{(s_end['VmRSS'] - s_q['VmRSS']) / 1024:.0f} while they played; the shared off-screen render "
          f"window is in the rest)")
    rest = rss - idx_total - cache - prev
    print(f"  the rest (Python, numpy, numba, Qt)     {rest / 2**20:7.0f}   (before the library: "
          f"{s_qt['VmRSS'] / 1024:.0f})")
    print(f"  resident in all                         {rss / 2**20:7.0f}   (anonymous {s_end['RssAnon'] / 1024:.0f}, "
          f"file-backed {s_end['RssFile'] / 1024:.0f}; index on a memory map {idx_mapped / 2**20:.0f})")
    print(f"  peak while opening (VmHWM)              {s_end['VmHWM'] / 1024:7.0f}   (after the library opened: "
          f"{s_lib['VmHWM'] / 1024:.0f})")
    w.close()
    lib.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
