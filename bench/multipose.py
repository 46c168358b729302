"""Multi-pose (Eq. 6) and motion-curve query latency on the 200k-snapshot library, and agreement.

The library is ``bench/out/ui_latency.sqlite`` (built by ``bench/ui_latency.py``: every CMU take
of the shared mocap folder, as captured, mirrored and with a smooth +-2 cm wobble, nearly every
frame a snapshot, 200,000 snapshots), opened read-only through
:class:`sketchanim.storage.library.Library`, its clip cache filled first as the window fills it
after opening (``Library.prefetch``); build it first with ``python bench/ui_latency.py --n 1``
if it is missing.

Queries: a random take and frame at least 0.5 s from its start, three poses at 0, t1, t1 + t2
(gaps uniform in 0.5-1.5 s) seen by one random camera (azimuth uniform, elevation -30..60 deg
uniform on the sphere), 2 % jitter and shuffled left/right labels (``bench/robustness.py``'s
``sketch_of``). For every query, interleaved in this order, on the same index:

* ``pose``: the first pose alone (``match.search`` with full-rate frame refinement), the floor;
* ``anchor``: ``multipose.search_multipose`` (default strategy: one pose searched in full, the
  others only where its candidates expect them);
* ``every_pose``: the same with ``strategy="every_pose"`` (every pose searched in full: the
  method before, the reference for the ranking);
* ``curve``: the first pose with a motion curve of its right hand over +-0.5 s
  (``rerank.search_curves``), and ``curve0`` the same call with ``w=0``.

Every query is a :class:`~sketchanim.core.sketchquery.SketchQuery` answered by
:meth:`Library.query <sketchanim.storage.library.Library.query>`, the window's path (which
picks the engine function above; the strategy and ``w`` are passed through), so the times
include building its results.

Printed: median wall and CPU (process) time of each (the order of the calls turns from query to query),
ratios, the agreement of the anchor
strategy's top 10 with the every-pose top 10 (a result agrees when the other list has the same
clip with the first pose within 0.25 s; mean overlap, share of queries with all 10, top-1
equal), the score differences of the k-th results, how often each finds the true take (any of
its variants) within 0.25 s first, and the load average before and after.

Run:  python bench/multipose.py [--queries 40] [--db bench/out/ui_latency.sqlite] [--threads N]
      python bench/multipose.py --short      (8 queries)
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import robustness  # noqa: E402

from sketchanim.core import camera as cam  # noqa: E402
from sketchanim.core import curves as cv  # noqa: E402
from sketchanim.core import sketch as sk  # noqa: E402
from sketchanim.core.sketchquery import KeyPose, SketchQuery  # noqa: E402
from sketchanim.core.skeleton import CANONICAL_INDEX  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TOL_S = 0.25


def load(db: Path):
    from sketchanim.storage.library import Library

    if not db.exists():
        raise SystemExit(f"{db}: missing; build it with python bench/ui_latency.py --n 1")
    t = time.perf_counter()
    lib = Library(db)
    t1 = time.perf_counter()
    while lib.prefetch(1.0):  # the window's query thread fills the clip cache after opening
        pass
    print(f"library {db.name}: {lib.n_clips} clips, {lib.n_snapshots:,} snapshots "
          f"(loaded and indexed in {t1 - t:.1f} s; clips prefetched as the window does, "
          f"{lib.cache_bytes / 1e6:.0f} MB in {time.perf_counter() - t1:.1f} s)")
    return lib


def take_of(info) -> str:
    return info.source.rsplit("#", 1)[0]


def make_queries(lib, n: int, rng, jitter: float):
    infos = {c.id: c for c in lib.clips()}
    long_ = [c for c, i in infos.items() if i.duration > 4.0]
    out = []
    for _ in range(n):
        c = long_[int(rng.integers(len(long_)))]
        info = infos[c]
        gaps = rng.uniform(0.5, 1.5, 2)
        times = np.array([0.0, gaps[0], gaps.sum()])
        fr = int(rng.integers(int(0.5 * info.fps), info.n_frames - int((times[-1] + 0.6) * info.fps)))
        frames = fr + np.round(times * info.fps).astype(int)
        az = rng.uniform(-np.pi, np.pi)
        el = math.asin(rng.uniform(math.sin(math.radians(-30)), math.sin(math.radians(60))))
        B = lib.body_positions(c)
        drawn = [robustness.sketch_of(B[f], az, el, jitter, rng) for f in frames]
        poses = [p for p, _ in drawn]
        # a motion curve of the (drawn) right hand over +-0.5 s, through the clean projection
        W = np.asarray(lib.clip_positions(c), np.float64)
        bw = cv.body_window(W, fr, info.fps)
        px = cam.project(B[fr], az, el) * robustness.CANVAS_HEIGHT + 500.0
        # the sketch's "r_hand" is the true left hand when its arm labels were shuffled
        true_hand = cv.matched_joint("r_hand", drawn[0][1])
        xy = cv.project_trajectory(bw, CANONICAL_INDEX[true_hand], az, el) * robustness.CANVAS_HEIGHT + 500.0
        mc = sk.motion_curve(xy, px, np.ones(18, bool), joint="r_hand")
        out.append(dict(clip=c, take=take_of(info), frames=frames, times=times, poses=poses, curve=mc))
    return infos, out


def timed(fn):
    t, c = time.perf_counter(), time.process_time()
    r = fn()
    return r, time.perf_counter() - t, time.process_time() - c


class Ranked:
    """The results of a :class:`QueryOutcome` as arrays (clip id, time of the first pose, score)."""

    def __init__(self, outcome):
        r = outcome.results
        self.clip_id = np.array([x.clip_id for x in r], np.int64)
        self.time = np.array([x.time for x in r])
        self.score = np.array([x.score for x in r])

    def __len__(self) -> int:
        return len(self.score)


def entries(m: Ranked):
    return [(int(c), float(t)) for c, t in zip(m.clip_id, m.time)]


def overlap(a, b, same=None) -> int:
    """Results of ``a`` that ``b`` holds too (same clip, or ``same(c, d)``, within TOL_S)."""
    same = same or (lambda c, d: c == d)
    return sum(any(same(c, d) and abs(t - u) < TOL_S for d, u in b) for c, t in a)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", type=Path, default=REPO / "bench" / "out" / "ui_latency.sqlite")
    ap.add_argument("--queries", type=int, default=40)
    ap.add_argument("--short", action="store_true", help="8 queries")
    ap.add_argument("--jitter", type=float, default=0.02)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--threads", type=int, default=None, help="numba threads (default: numba's)")
    ap.add_argument("--no-reference", action="store_true", help="skip the every-pose reference")
    args = ap.parse_args(argv)
    n_q = 8 if args.short else args.queries
    import numba

    if args.threads:
        numba.set_num_threads(args.threads)
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} ({os.cpu_count()} CPUs), "
          f"numba threads {numba.get_num_threads()}")
    lib = load(args.db)
    idx = lib.index
    rng = np.random.default_rng(args.seed)
    infos, queries = make_queries(lib, n_q + 1, rng, args.jitter)
    threads = args.threads or numba.get_num_threads()  # Library.query would pick its own
    names = ["pose", "anchor"] + ([] if args.no_reference else ["every_pose"]) + ["curve", "curve0"]
    wall = {k: [] for k in names}
    cpu = {k: [] for k in names}
    ov, ov_take, top1, diffs, truth = [], [], [], [], {k: 0 for k in names}
    for qi, q in enumerate(queries):
        pose_q = SketchQuery((KeyPose(q["poses"][0]),), 10)
        multi = SketchQuery(tuple(KeyPose(p, float(t)) for p, t in zip(q["poses"], q["times"])), 10)
        curve = SketchQuery((KeyPose(q["poses"][0], motion=(q["curve"],)),), 10)
        runs = {
            "pose": lambda: lib.query(pose_q, threads=threads),
            "anchor": lambda: lib.query(multi, threads=threads),
            "every_pose": lambda: lib.query(multi, threads=threads, strategy="every_pose"),
            "curve": lambda: lib.query(curve, threads=threads),
            "curve0": lambda: lib.query(curve, threads=threads, w=0.0),
        }
        res = {}
        # the order turns with every query: the first call of a query loads its clips into the
        # library's cache (a few ms) and must not always be the same one
        for k in names[qi % len(names):] + names[: qi % len(names)]:
            r, w, c = timed(runs[k])
            res[k] = Ranked(r)
            if qi:  # the first query warms the caches (clip positions, numba)
                wall[k].append(w)
                cpu[k].append(c)
        if not qi:
            continue
        t0 = q["frames"][0] / infos[q["clip"]].fps
        for k in names:
            m = res[k]
            truth[k] += int(len(m) > 0 and take_of(infos[int(m.clip_id[0])]) == q["take"] and abs(float(m.time[0]) - t0) < TOL_S)
        if "every_pose" in res:
            a, b = entries(res["anchor"]), entries(res["every_pose"])
            ov.append(overlap(a, b))
            ov_take.append(overlap(a, b, lambda c, d: take_of(infos[c]) == take_of(infos[d])))
            top1.append(bool(a and b and a[0][0] == b[0][0] and abs(a[0][1] - b[0][1]) < TOL_S))
            sa, sb = res["anchor"].score, res["every_pose"].score
            k = min(len(sa), len(sb))
            diffs.append(sa[:k] - sb[:k])
    n = len(wall["pose"])
    med = {k: 1e3 * np.median(v) for k, v in wall.items()}
    medc = {k: 1e3 * np.median(v) for k, v in cpu.items()}
    print(f"\n{n} queries, {idx.n:,} snapshots, 3 poses (gaps 0.5-1.5 s), {100 * args.jitter:.0f} % jitter; "
          "median wall / CPU ms (CPU: this process, all threads)")
    label = {"pose": "pose only (match.search, frame refinement)", "anchor": "3 poses, anchor strategy (default)",
             "every_pose": "3 poses, every pose searched (before)", "curve": "pose + 1 motion curve (search_curves)",
             "curve0": "same call, w = 0 (no curve scoring)"}
    for k in names:
        print(f"  {label[k]:46s} {med[k]:8.1f} / {medc[k]:8.1f}   p90 {1e3 * np.percentile(wall[k], 90):7.1f}   "
              f"true take first {truth[k]}/{n}")
    print(f"  3 poses anchor - pose only: {med['anchor'] - med['pose']:.1f} ms wall, "
          f"{np.median(np.subtract(cpu['anchor'], cpu['pose'])) * 1e3:.1f} ms CPU (median of per-query differences)")
    if "every_pose" in names:
        print(f"  every_pose / anchor: {med['every_pose'] / med['anchor']:.2f}x wall, {medc['every_pose'] / medc['anchor']:.2f}x CPU")
    dif = lambda a, b, t: np.median(np.subtract(t[a], t[b])) * 1e3  # noqa: E731
    print(f"  curve - pose only: {dif('curve', 'pose', wall):.1f} ms wall, {dif('curve', 'pose', cpu):.1f} ms CPU; "
          f"curve - curve0 (the curve scoring itself): {dif('curve', 'curve0', wall):.1f} ms wall, "
          f"{dif('curve', 'curve0', cpu):.1f} ms CPU")
    if ov:
        ov = np.array(ov)
        d = np.concatenate(diffs)
        print(f"\nagreement anchor vs every_pose over {len(ov)} queries (same clip, first pose within {TOL_S} s):")
        print(f"  top-10 overlap mean {ov.mean():.2f}/10, all 10 in {np.mean(ov == 10) * 100:.0f} %, >= 9 in "
              f"{np.mean(ov >= 9) * 100:.0f} %, min {ov.min()}; top-1 equal in {np.mean(top1) * 100:.0f} %")
        ot = np.array(ov_take)
        print(f"  counting the variants of one capture (as captured, mirrored, wobbled: near-equal scores) as one: "
              f"mean {ot.mean():.2f}/10, all 10 in {np.mean(ot == 10) * 100:.0f} %, min {ot.min()}")
        print(f"  score of the k-th result, anchor - every_pose: median {np.median(d):+.4f}, min {d.min():+.4f}, "
              f"share below -0.002: {np.mean(d < -0.002) * 100:.1f} %, "
              f"below -0.01: {np.mean(d < -0.01) * 100:.1f} %")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    lib.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
