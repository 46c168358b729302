"""Latency and fidelity of single-pose matching on large snapshot sets (issue 4: 200k and 2M).

Real snapshots (every 4th frame of the cmu-iclone takes, ``_devdata``) are augmented to the
wanted size with turns about the vertical (the body frame then no longer faces +Z: a different
pose to the matcher) and mirroring. Queries: random snapshots seen from random cameras (azimuth
uniform, elevation -30..60 deg uniform on the sphere), every joint jittered within a disc of
2 % of the figure's height, left/right labels shuffled (the robustness protocol).

Printed in one run, per size:

* the staged search (:data:`match.DEFAULT_PLAN`): median wall and CPU time per query;
* the exhaustive kernel search (the fine search on every snapshot) on the same queries: median
  wall and CPU, and the staged/exhaustive ratio;
* how often the staged top 10 is the exhaustive top 10 (the same snapshots in the same order),
  over every query (default 200 at 200k, 100 at 2M), and for the misses the exhaustive top-10
  snapshots the coarse pass dropped;
* the numpy reference (the staged plan in float64 numpy) on the first few queries, and the
  reference/kernel ratio;
* the index build time and memory, and the peak memory (max RSS) of the process;

and once: the cold start (a fresh process with an empty numba cache: import, JIT compilation of
the kernels and the first search) and the warm start (the same with the cache) to the first
result, and the load average at start and end (the machine is shared: compare figures of one
run only, and CPU time beside wall time).

With ``--baseline DIR`` an older matcher is timed on the same snapshots and queries in the same
run, interleaved. DIR is that version's ``core`` folder, renamed so it imports as a package of
its own (its relative imports then resolve inside it)::

    rm -rf /tmp/bl && mkdir -p /tmp/bl && git archive REV core | tar -x -C /tmp/bl
    mv /tmp/bl/core /tmp/bl/core_base
    python bench/latency.py --baseline /tmp/bl/core_base

Run:  python bench/latency.py            (full: 200k and 2M, about 10 minutes on a quiet machine)
      python bench/latency.py --quick    (200k, 30 queries, no cold start: about a minute)
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _devdata  # noqa: E402

from sketchanim.core import camera as cam  # noqa: E402
from sketchanim.core import match as M  # noqa: E402
from sketchanim.core.pose2d import from_points  # noqa: E402
from sketchanim.core.skeleton import CANONICAL_INDEX, MIRROR_INDEX  # noqa: E402

# the joints a user sketches (no spine_lower / spine_upper), as in bench/robustness.py
QUERY_JOINTS = [CANONICAL_INDEX[n] for n in (
    "pelvis", "collar", "neck", "head", "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow", "r_hand",
    "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot")]
CANVAS_HEIGHT = 400.0  # pixels of stature


def augment(pos: np.ndarray, n: int, rng) -> np.ndarray:
    """``n`` poses from ``pos`` [m, 18, 3]: copies turned by random yaws, half of them mirrored."""
    reps = -(-n // len(pos))
    out = np.empty((reps * len(pos), 18, 3), np.float32)
    for r in range(reps):
        p = pos if r == 0 else pos.copy()
        if r:
            if r % 2:
                p = p[:, MIRROR_INDEX] * np.array([-1, 1, 1], np.float32)
            t = rng.uniform(-np.pi, np.pi)
            c, s = math.cos(t), math.sin(t)
            x, z = p[..., 0].copy(), p[..., 2].copy()
            p[..., 0], p[..., 2] = c * x + s * z, -s * x + c * z
        out[r * len(pos):(r + 1) * len(pos)] = p
    return out[:n]


def sketch_of(pose3d, az, el, jitter, rng):
    """The jittered, label-shuffled 2D pose of a body-frame pose (the robustness protocol)."""
    pts = cam.project(pose3d, az, el) * CANVAS_HEIGHT + 500.0
    r = jitter * CANVAS_HEIGHT * np.sqrt(rng.random(len(pts)))
    t = rng.random(len(pts)) * 2 * np.pi
    pts = pts + np.stack([r * np.cos(t), r * np.sin(t)], -1)
    keep = np.full((18, 2), np.nan)
    keep[QUERY_JOINTS] = pts[QUERY_JOINTS]
    return from_points(keep).swapped(rng.random() < 0.5, rng.random() < 0.5)


def random_queries(pos, k, jitter, rng):
    out = []
    for _ in range(k):
        i = int(rng.integers(len(pos)))
        az = rng.uniform(-np.pi, np.pi)
        el = math.asin(rng.uniform(math.sin(math.radians(-30)), math.sin(math.radians(60))))
        out.append(sketch_of(pos[i], az, el, jitter, rng))
    return out


def load_baseline(folder: str):
    """The ``match`` module of an older version kept in ``folder`` (a package directory)."""
    import importlib
    p = Path(folder).resolve()
    sys.path.insert(0, str(p.parent))
    return importlib.import_module(f"{p.name}.match")


def timed(fn):
    t, c = time.perf_counter(), time.process_time()
    r = fn()
    return r, time.perf_counter() - t, time.process_time() - c


_COLD = r"""
import time
t = time.perf_counter()
import numpy as np
from sketchanim.core import match as M, camera as cam
from sketchanim.core.pose2d import from_points
t0 = time.perf_counter()
pos = np.random.default_rng(0).normal(size=(20000, 18, 3)).astype(np.float32)
idx = M.SnapshotIndex.build(pos)
t1 = time.perf_counter()
M.score_all(idx, from_points(cam.project(pos[3], 0.3, 0.2)))
t2 = time.perf_counter()
print(f"{t0 - t:.3f} {t1 - t0:.3f} {t2 - t1:.3f}")
"""


def cold_start(cache_dir: str | None) -> tuple[float, float, float]:
    """(import, index build incl. the code kernel, first search) seconds in a fresh process."""
    env = dict(os.environ)
    if cache_dir:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", _COLD], env=env, capture_output=True, text=True, check=True)
    a, b, c = out.stdout.split()
    return float(a), float(b), float(c)


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def run_size(n, base, args, rng, B=None):
    ms = lambda v: float(np.median(v) * 1e3)  # noqa: E731
    pos = augment(base, n, rng)
    index, t_build, _ = timed(lambda: M.SnapshotIndex.build(pos))
    nq = args.queries if args.queries else (200 if n <= 500_000 else 100)
    nref = args.reference_queries if args.reference_queries is not None else (3 if n <= 500_000 else 1)
    poses = random_queries(pos, nq, args.jitter, rng)
    queries = [M.prepare_query(p) for p in poses]
    _, first, _ = timed(lambda: M.score_all(index, queries[0]))
    if B is not None:
        bindex = B.SnapshotIndex.build(pos)
        bqueries = [B.prepare_query(p) for p in poses]
        B.score_all(bindex, bqueries[0])
    st, ex, bl = [], [], []
    same, bsame, dropped = [], [], []
    for k, q in enumerate(queries):
        a, w, c = timed(lambda: M.score_all(index, q))
        st.append((w, c))
        if B is not None:
            r, w, c = timed(lambda: B.score_all(bindex, bqueries[k]))
            bl.append((w, c))
        b, w, c = timed(lambda: M.score_all(index, q, exhaustive=True))
        ex.append((w, c))
        top = b.snapshot[:10]
        same.append(np.array_equal(a.snapshot[:10], top))
        if not same[-1]:
            dropped.append(len(set(top.tolist()) - set(a.snapshot.tolist())))
        if B is not None:
            bsame.append(np.array_equal(r.snapshot[:10], top))
    rf = []
    for q in queries[:nref]:
        _, w, c = timed(lambda: M.score_all_reference(index, q))
        rf.append((w, c))
    st, ex, bl, rf = (np.array(x).reshape(-1, 2) for x in (st, ex, bl, rf))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    codes_mib = 0 if index.codes is None else index.codes.nbytes / 2**20
    print(f"\n== {n} snapshots: index build {t_build:.2f} s, {index.vectors.nbytes / 2**20:.0f} MiB of bone vectors "
          f"+ {codes_mib:.0f} MiB of start-view codes; load average {_load()}")
    print(f"staged search (kernels):  median {ms(st[:, 0]):7.1f} ms wall, {ms(st[:, 1]):7.1f} ms CPU over {len(st)} queries "
          f"(p90 {np.percentile(st[:, 0], 90) * 1e3:.1f} ms wall); first call {first * 1e3:.1f} ms")
    print(f"exhaustive kernel search: median {ms(ex[:, 0]):7.1f} ms wall, {ms(ex[:, 1]):7.1f} ms CPU; "
          f"staged/exhaustive = {np.median(st[:, 0]) / np.median(ex[:, 0]):.3f} wall, "
          f"{np.median(st[:, 1]) / np.median(ex[:, 1]):.3f} CPU")
    if len(rf):
        print(f"numpy reference (staged): median {ms(rf[:, 0]):7.0f} ms wall, {ms(rf[:, 1]):7.0f} ms CPU over {len(rf)} "
              f"queries; reference/kernels = {np.median(rf[:, 0]) / np.median(st[:, 0]):.0f}x wall, "
              f"{np.median(rf[:, 1]) / np.median(st[:, 1]):.0f}x CPU")
    miss = len(same) - int(np.sum(same))
    print(f"staged top-10 == exhaustive top-10 in {np.mean(same) * 100:.1f}% of {len(same)} queries "
          f"({miss} misses" + (f"; exhaustive top-10 snapshots the coarse pass dropped, per miss: {dropped})" if miss else ")"))
    if B is not None:
        print(f"baseline {args.baseline}: median {ms(bl[:, 0]):.1f} ms wall, {ms(bl[:, 1]):.1f} ms CPU; "
              f"baseline/staged = {np.median(bl[:, 0]) / np.median(st[:, 0]):.2f}x wall, "
              f"{np.median(bl[:, 1]) / np.median(st[:, 1]):.2f}x CPU; its top-10 == exhaustive in "
              f"{np.mean(bsame) * 100:.1f}% of {len(bsame)}")
    print(f"peak memory (max RSS of this process so far): {peak:.0f} MiB")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="200k only, 30 queries, 1 reference query, no cold start")
    ap.add_argument("--sizes", default=None, help="comma-separated database sizes (default 200000,2000000)")
    ap.add_argument("--queries", type=int, default=0, help="queries per size (default 200 at 200k, 100 at 2M)")
    ap.add_argument("--reference-queries", type=int, default=None, help="numpy reference queries (default 3, 1 at 2M)")
    ap.add_argument("--jitter", type=float, default=0.02)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--baseline", help="package folder with an older match.py / camera.py to time alongside")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold/warm start subprocesses")
    args = ap.parse_args(argv)
    if args.quick:
        args.sizes = args.sizes or "200000"
        args.queries = args.queries or 30
        args.reference_queries = 1 if args.reference_queries is None else args.reference_queries
        args.no_cold = True
    sizes = [int(s) for s in (args.sizes or "200000,2000000").split(",")]
    B = load_baseline(args.baseline) if args.baseline else None
    import numba
    print(f"load average at start: {_load()} ({os.cpu_count()} CPUs, numba {numba.__version__}, "
          f"{numba.config.NUMBA_NUM_THREADS} threads)")
    print(f"plan: {M.DEFAULT_PLAN}")
    if not args.no_cold:
        with tempfile.TemporaryDirectory() as d:
            imp, build, first = cold_start(d)
        print(f"cold start (empty numba cache): import {imp:.2f} s, index build of 20k snapshots {build:.2f} s, "
              f"first search {first:.2f} s (JIT compile included): {imp + build + first:.1f} s to the first result")
        imp, build, first = cold_start(None)
        print(f"warm start (numba cache filled): import {imp:.2f} s, index build {build:.2f} s, first search {first:.2f} s: "
              f"{imp + build + first:.1f} s to the first result")
    clips = _devdata.load_iclone()
    base, *_ = _devdata.pseudo_db(clips, 4)
    rng = np.random.default_rng(args.seed)
    for n in sizes:
        run_size(n, base, args, rng, B)
    print(f"\nload average at end: {_load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
