"""Motion curves: the paper's Fig. 15 comparison with DTW, time per comparison, query latency.

1. Precision (Yoo et al. 2013, Fig. 15 protocol, scaled down): a gallery of motion curves made
   from real joint trajectories (CMU takes in /work/shared/mocap, 1 s windows of hands, feet,
   head, elbows, knees seen by random cameras), each given as 50 vertices. Every curve is
   jittered ``--copies`` times by displacing each vertex perpendicularly to the curve by a
   uniform random distance of up to ``jitter x curve length``; the jittered copy is then looked
   up in the whole gallery, by S_m (Eq. 3, 100-point features in each curve's own PCA frame)
   and by DTW (curves in their PCA frame, unit length, resampled to 12 vertices as in the
   paper, and to 50). Precision = share of copies whose best match is their own curve. Two
   S_m columns: the score as matched now (blocks aligned by arc length, soft direction
   mismatch, matching-scale smoothing: ``curves.compare_features``) and the paper's hard rule
   (any block direction differs -> 0: ``curves.compare_features_strict``, the sketch's features).
2. Time per comparison of two 50-point curves: S_m on precomputed features, S_m including the
   feature extraction of both curves, DTW (the O(n m) dynamic programme, numba).
3. Query latency on the 200k-snapshot library (``bench/multipose.py``, run from here with
   ``--queries N``): pose only, pose + one motion curve, three poses (anchor strategy and every
   pose searched), wall and CPU time, agreement of the two multi-pose strategies.

Run:  python bench/curves.py [--curves 300] [--copies 5] [--queries 30] [--threads 1]
      python bench/curves.py --curves 100 --copies 2 --queries 8      (short)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

from sketchanim.core import camera as cam  # noqa: E402
from sketchanim.core import curves as cv  # noqa: E402
from sketchanim.core import sketch as sk  # noqa: E402
from sketchanim.core.skeleton import CANONICAL_INDEX  # noqa: E402

FILES = ["02/02_01.amc", "05/05_10.amc", "05/05_03.amc", "16/16_15.amc", "09/09_06.amc",
         "135/135_06.amc", "01/01_01.amc"]
JOINTS = ["l_hand", "r_hand", "l_foot", "r_foot", "head", "l_elbow", "r_knee"]
FPS = 120.0


def mocap_root() -> Path:
    return Path(os.environ.get("SKETCHANIM_TEST_DATA", REPO.parent / "shared" / "mocap")).resolve()


def load_worlds() -> list[np.ndarray]:
    from sketchanim.storage.loader import load_clip

    root = mocap_root() / "cmu-asfamc"
    return [np.asarray(load_clip(root / f).positions, np.float64) for f in FILES]


def resample(xy: np.ndarray, n: int) -> np.ndarray:
    s = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    u = np.linspace(0, s[-1], n)
    return np.stack([np.interp(u, s, xy[:, 0]), np.interp(u, s, xy[:, 1])], axis=1)


def gallery(worlds, n: int, rng) -> list[np.ndarray]:
    """``n`` curves [50, 2] (pixel-like units, y down) from real trajectories."""
    out = []
    while len(out) < n:
        W = worlds[rng.integers(len(worlds))]
        f = int(rng.integers(60, len(W) - 60))
        j = CANONICAL_INDEX[JOINTS[rng.integers(len(JOINTS))]]
        az, el = rng.uniform(-np.pi, np.pi), np.radians(rng.uniform(-10, 40))
        xy = cam.project(cv.body_window(W, f, FPS)[:, j], az, el) * 500.0
        L = np.hypot(*np.diff(xy, axis=0).T).sum()
        chord = np.hypot(*(xy[-1] - xy[0]))
        if L < 60 or chord < 0.2 * L:  # a joint at rest, or a closed loop: not a motion curve
            continue
        out.append(resample(xy, 50))
    return out


def jitter(xy: np.ndarray, amount: float, rng) -> np.ndarray:
    """Displace every vertex perpendicularly by U(-amount, amount) x the curve's length."""
    L = np.hypot(*np.diff(xy, axis=0).T).sum()
    t = np.gradient(xy, axis=0)
    t /= np.maximum(np.hypot(*t.T), 1e-12)[:, None]
    nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
    return xy + nrm * rng.uniform(-amount, amount, len(xy))[:, None] * L


def smooth_jitter(xy: np.ndarray, amount: float, rng) -> np.ndarray:
    """Pen wobble: a smooth perpendicular displacement (three random sines of 1-3 periods along
    the curve) peaking at ``amount`` x the curve's length."""
    L = np.hypot(*np.diff(xy, axis=0).T).sum()
    t = np.gradient(xy, axis=0)
    t /= np.maximum(np.hypot(*t.T), 1e-12)[:, None]
    nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
    u = np.linspace(0, 1, len(xy))
    d = sum(rng.uniform(-1, 1) * np.sin(2 * np.pi * rng.uniform(0.5, 3) * u + rng.uniform(0, 2 * np.pi))
            for _ in range(3))
    d = d / max(np.abs(d).max(), 1e-12) * rng.uniform(0, 1)
    return xy + nrm * (amount * L * d)[:, None]


def features(xy):
    """What S_m compares (the matching scale, in the curve's own PCA frame)."""
    _, axes = sk.curve_frame(xy)
    return cv.matching_features(xy, axes)


def paper_features(xy):
    """The sketch's own features (1.5 samples of smoothing, 4 % blocks merged), as before."""
    _, axes = sk.curve_frame(xy)
    return cv.trajectory_features(xy, axes)


def precision(curves, copies, levels, rng, jit=jitter):
    """Rows (jitter, S_m, S_m strict, DTW 12, DTW 50, trials): share of jittered copies whose best
    match in the gallery is their own curve (ties: the first best, in gallery order)."""
    feats = [features(c) for c in curves]
    packed = cv.pack_features(feats)
    pfeats = [paper_features(c) for c in curves]
    groups: dict[tuple, list[int]] = {}
    for i, f in enumerate(pfeats):
        groups.setdefault(tuple(f.codes.tolist()), []).append(i)
    norm12 = [cv.normalise_curve(resample(c, 12)) for c in curves]
    norm50 = [cv.normalise_curve(c) for c in curves]
    rows = []
    for lev in levels:
        hit_s = hit_x = hit_12 = hit_50 = tot = 0
        for i, c in enumerate(curves):
            for _ in range(copies):
                q = jit(c, lev, rng)
                tot += 1
                fq = features(q)
                s = cv.compare_packed(fq, packed)
                hit_s += int(np.argmax(s) == i and s[i] > 0)
                # the paper's hard rule: only curves with the same block directions score
                pq = paper_features(q)
                g = groups.get(tuple(pq.codes.tolist()), [])
                if g:
                    sx = [cv.compare_features_strict(pq, pfeats[k]) for k in g]
                    hit_x += int(g[int(np.argmax(sx))] == i)
                q12 = cv.normalise_curve(resample(q, 12))
                q50 = cv.normalise_curve(q)
                hit_12 += int(np.argmin([cv.dtw_distance(q12, g12) for g12 in norm12]) == i)
                hit_50 += int(np.argmin([cv.dtw_distance(q50, g50) for g50 in norm50]) == i)
        rows.append((lev, hit_s / tot, hit_x / tot, hit_12 / tot, hit_50 / tot, tot))
    return rows


def per_call(fn, reps):
    fn()
    t = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t) / reps * 1e3


def comparison_times(curves):
    a, b = curves[0], curves[1]
    fa, fb = features(a), features(b)
    _, axes = sk.curve_frame(a)
    packed = cv.pack_features([fb] * 100)
    out = {
        "S_m, features given": per_call(lambda: cv.compare_features(fa, fb), 20000),
        "S_m, features given, batch of 100 (each)": per_call(lambda: cv.compare_packed(fa, packed), 2000) / 100,
        "S_m incl. features of both (numba)": per_call(
            lambda: cv.compare_features(cv.matching_features(a, axes), cv.matching_features(b, axes)), 2000),
        "S_m incl. features, core.sketch path": per_call(
            lambda: cv.compare_curves(a, b, n=50), 50),
    }
    # the same inside numba, as the database batch runs it (no Python call per curve)
    from numba import njit

    @njit
    def both(a, b, axes, reps, sig, mf, msig, ks, mm):
        s = 0.0
        for _ in range(reps):
            ca, da, ka, ba = cv._trajectory_features(a, axes, 100, 8, sig, mf, msig)
            cb, db, kb, bb = cv._trajectory_features(b, axes, 100, 8, sig, mf, msig)
            s += cv._soft_eq3(ba, ca, da, ka, bb, cb, db, kb, ks, mm)
        return s

    args = (np.ascontiguousarray(a), np.ascontiguousarray(b), np.ascontiguousarray(axes))
    consts = (cv._SMOOTH_SIGMA, cv.MATCH_MIN_FRACTION, cv.MATCH_SIGMA, cv.KAPPA_SCALE, cv.MAX_MISMATCH)
    both(*args, 1, *consts)
    out["S_m incl. features of both, in numba (db batch)"] = per_call(lambda: both(*args, 1000, *consts), 3) / 1000
    for n in (12, 15, 50, 100):
        qa, qb = cv.normalise_curve(resample(a, n)), cv.normalise_curve(resample(b, n))
        out[f"DTW {n} x {n} points (O(nm), numba)"] = per_call(lambda: cv.dtw_distance(qa, qb), 5000)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--curves", type=int, default=300)
    ap.add_argument("--copies", type=int, default=5)
    ap.add_argument("--levels", default="0,0.01,0.02,0.03,0.05,0.07,0.10")
    ap.add_argument("--queries", type=int, default=30)
    ap.add_argument("--threads", type=int, default=None, help="numba threads for the latency part")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    t = time.perf_counter()
    worlds = load_worlds()
    print(f"loaded {len(worlds)} takes ({sum(map(len, worlds))} frames) in {time.perf_counter() - t:.1f} s")
    curves = gallery(worlds, args.curves, rng)
    print("\ntime per comparison (two 50-point curves):")
    for k, v in comparison_times(curves).items():
        print(f"  {k:42s} {v * 1e3:10.2f} us")
    levels = [float(x) for x in args.levels.split(",")]
    for name, jit in (("per-vertex uniform jitter (the paper's protocol)", jitter),
                      ("smooth pen wobble (same peak displacement)", smooth_jitter)):
        t = time.perf_counter()
        rows = precision(curves, args.copies, levels, rng, jit)
        print(f"\nprecision of retrieving the jittered curve among {len(curves)}, {name}, "
              f"{args.copies} copies each ({time.perf_counter() - t:.0f} s):")
        print("  jitter   S_m (ours)   S_m hard rule   DTW 12 pts   DTW 50 pts   trials")
        for lev, s, sx, d12, d50, tot in rows:
            print(f"  {lev:5.2f}    {s:9.3f}   {sx:13.3f}   {d12:10.3f}   {d50:10.3f}   {tot:6d}")
    if args.queries > 0:
        # query latency on the 200k library of bench/ui_latency.py (bench/multipose.py)
        sys.path.insert(0, str(REPO / "bench"))
        import multipose as mpb

        mpb.main(["--queries", str(args.queries)] + (["--threads", str(args.threads)] if args.threads else []))
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    return 0


if __name__ == "__main__":
    sys.exit(main())
