"""Latency of single-pose matching on large snapshot sets (200k and 2M).

Real snapshots (every 4th frame of the cmu-iclone takes) are augmented to the wanted size with
turns about the vertical (the body frame then no longer faces +Z: a different pose to the
matcher) and mirroring. Queries: random snapshots seen from random cameras, 2 % jitter.

Printed per size: median wall and CPU time of the staged search (the default plan), of the
exhaustive kernel search (every snapshot gets the full fine search) and of the numpy reference
(staged, fewer queries), their ratios, how often the staged top 10 equals the exhaustive top 10,
peak memory, and the first (cold) call against the warm median.

With ``--baseline DIR`` an older matcher is timed on the same snapshots and queries in the same
run (the machine is shared: only figures from one run compare). DIR holds ``match.py`` and
``camera.py`` of that version as a package, e.g.::

    mkdir -p /tmp/bl/core_base && touch /tmp/bl/core_base/__init__.py
    git show HEAD~1:core/match.py | sed 's/^from \.pose2d/from sketchanim.core.pose2d/; \
        s/^from \.skeleton/from sketchanim.core.skeleton/' > /tmp/bl/core_base/match.py
    git show HEAD~1:core/camera.py > /tmp/bl/core_base/camera.py
    python bench/latency.py --baseline /tmp/bl/core_base

Run:  python bench/latency.py [--sizes 200000,2000000] [--queries 30] [--exhaustive-queries 10]
"""

from __future__ import annotations

import argparse
import math
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _devdata  # noqa: E402
import robustness  # noqa: E402

from sketchanim.core import match as M  # noqa: E402
from sketchanim.core.skeleton import MIRROR_INDEX  # noqa: E402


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
import time, sys, numpy as np
t = time.perf_counter()
from sketchanim.core import match as M, camera as cam
from sketchanim.core.pose2d import from_points
pos = np.random.default_rng(0).normal(size=(1000, 18, 3)).astype(np.float32)
idx = M.SnapshotIndex.build(pos)
t1 = time.perf_counter()
M.score_all(idx, from_points(cam.project(pos[3], 0.3, 0.2)))
t2 = time.perf_counter()
print(f"{t1 - t:.3f} {t2 - t1:.3f}")
"""


def cold_start(cache_dir: str | None) -> tuple[float, float]:
    import os
    env = dict(os.environ)
    if cache_dir:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", _COLD], env=env, capture_output=True, text=True, check=True)
    a, b = out.stdout.split()
    return float(a), float(b)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="200000,2000000")
    ap.add_argument("--queries", type=int, default=30)
    ap.add_argument("--exhaustive-queries", type=int, default=10)
    ap.add_argument("--reference-queries", type=int, default=3)
    ap.add_argument("--jitter", type=float, default=0.02)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--baseline", help="package folder with an older match.py / camera.py to time alongside")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-start subprocesses")
    args = ap.parse_args(argv)
    B = load_baseline(args.baseline) if args.baseline else None

    import tempfile
    if not args.no_cold:
        with tempfile.TemporaryDirectory() as d:
            imp, compile_s = cold_start(d)
        imp2, cached_s = cold_start(None)
        print(f"cold start: import {imp:.2f} s; first search with an empty numba cache {compile_s:.2f} s "
              f"(JIT compile), with the cache {cached_s:.2f} s")

    clips = _devdata.load_iclone()
    base, *_ = _devdata.pseudo_db(clips, 4)
    rng = np.random.default_rng(args.seed)
    import os
    print(f"plan: {M.DEFAULT_PLAN}")
    print(f"load average at start: {' '.join(f'{x:.1f}' for x in os.getloadavg())} ({os.cpu_count()} CPUs)")
    for n in [int(s) for s in args.sizes.split(",")]:
        pos = augment(base, n, rng)
        index, _, t_build, _ = (lambda r: (r[0], None, r[1], r[2]))(timed(lambda: M.SnapshotIndex.build(pos)))
        queries, poses = [], []
        for _ in range(args.queries):
            i = int(rng.integers(n))
            az = rng.uniform(-np.pi, np.pi)
            el = math.asin(rng.uniform(math.sin(math.radians(-30)), math.sin(math.radians(60))))
            poses.append(robustness.sketch_of(pos[i], az, el, args.jitter, rng)[0])
            queries.append(M.prepare_query(poses[-1]))
        _, first, _ = timed(lambda: M.score_all(index, queries[0]))
        if B is not None:
            bindex = B.SnapshotIndex.build(pos)
            bqueries = [B.prepare_query(p) for p in poses]
            B.score_all(bindex, bqueries[0])
        stw, stc, same = [], [], []
        exw, exc = [], []
        blw, blc, bsame = [], [], []
        for k, q in enumerate(queries):
            a, w, c = timed(lambda: M.score_all(index, q))
            stw.append(w)
            stc.append(c)
            if B is not None:
                bl, w, c = timed(lambda: B.score_all(bindex, bqueries[k]))
                blw.append(w)
                blc.append(c)
            if k < args.exhaustive_queries:
                b, w, c = timed(lambda: M.score_all(index, q, exhaustive=True))
                exw.append(w)
                exc.append(c)
                same.append(np.array_equal(a.snapshot[:10], b.snapshot[:10]))
                if B is not None:
                    bsame.append(np.array_equal(bl.snapshot[:10], b.snapshot[:10]))
        rfw = []
        for q in queries[: args.reference_queries]:
            _, w, _ = timed(lambda: M.score_all_reference(index, q))
            rfw.append(w)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        ms = lambda v: np.median(v) * 1e3  # noqa: E731
        codes_mib = 0 if index.codes is None else index.codes.nbytes / 2**20
        print(f"\n== {n} snapshots (index build {t_build * 1e3:.0f} ms, {index.vectors.nbytes / 2**20:.0f} MiB of bone vectors, "
              f"{codes_mib:.0f} MiB of start-view codes)")
        print(f"staged search (kernels): median {ms(stw):.1f} ms wall, {ms(stc):.1f} ms CPU "
              f"over {len(stw)} queries; first call {first * 1e3:.1f} ms")
        if B is not None:
            print(f"baseline {args.baseline} (staged): median {ms(blw):.1f} ms wall, {ms(blc):.1f} ms CPU; "
                  f"baseline/staged = {np.median(blw) / np.median(stw):.2f}x wall, {np.median(blc) / np.median(stc):.2f}x CPU; "
                  f"its top-10 == exhaustive top-10 in {np.mean(bsame) * 100:.0f}% of {len(bsame)}")
            del bindex
        print(f"exhaustive kernel search: median {ms(exw):.1f} ms wall, {ms(exc):.1f} ms CPU "
              f"({len(exw)} queries); staged/exhaustive = {np.median(stw) / np.median(exw):.3f}")
        print(f"numpy reference (staged): median {ms(rfw):.0f} ms wall ({len(rfw)} queries); "
              f"reference/kernels = {np.median(rfw) / np.median(stw):.0f}x")
        print(f"staged top-10 == exhaustive top-10 in {np.mean(same) * 100:.0f}% of {len(same)} queries")
        print(f"peak memory (max RSS) so far: {peak:.0f} MiB")
        del index, pos
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
