"""Pose hit@1 / @10 of the results grid with and without distinct answers (core.distinct).

The protocol of ``bench/robustness.py`` (library pipeline: the shared cmu-iclone takes imported
with the project's importer, :meth:`Library.query`; random frames 0.5 s from a take's ends,
random orthographic cameras, every 2D joint moved within a disc of ``jitter`` x the figure's
height, left/right labels shuffled). Every trial is asked twice on the same drawing:

``plain``     the application's ranking: ``Library.query`` with top_k 10, its first 10;
``pool``      top_k ``--pool`` (30), its first 10 in score order (what a larger query alone does);
``grouped``   the pool grouped (:func:`core.distinct.distinct_results`, ``flip=False``): one tile
              per group of near-identical poses, the first 10 tiles;
``+flip``     grouped, and the top result's depth-flipped alternative in the first row of 3;
``+limbs``    also each limb's depth flip (:func:`core.distinct.limb_flip`) in the first row.

A hit: a shown result's body-frame pose within 5 % of stature of the true pose (mean joint
distance after centring and the best turn about the vertical, mirror allowed; the bench's
``pose_hit``). A tile of a group counts as its representative's pose (the members are hidden
until expanded).

Run:  python bench/distinct.py [--n 150] [--jitter 2,5] [--seed 1] [--pool 30] [--threshold 0.04]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import robustness as R  # noqa: E402  (the protocol and the library pipeline)

from sketchanim.core.consensus import turned_distance  # noqa: E402
from sketchanim.core.distinct import DEFAULT_THRESHOLD, distinct_grid, group_results  # noqa: E402
from sketchanim.core.sketchquery import SketchQuery  # noqa: E402
from sketchanim.storage import validation  # noqa: E402

POSE_RADIUS = 0.05


def wilson(k: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson interval of a proportion ``k / n``."""
    if n == 0:
        return 0.0, 0.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return c - h, c + h


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--takes", choices=sorted(R.TAKE_SETS), default="iclone")
    ap.add_argument("--db", type=Path, default=None)
    ap.add_argument("--n", type=int, default=150)
    ap.add_argument("--jitter", default="2,5", help="percent of figure height")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--split", choices=("all", "tune", "test"), default="all")
    ap.add_argument("--pool", type=int, default=30, help="results asked for and grouped")
    ap.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD, help="same-pose radius (stature)")
    args = ap.parse_args(argv)

    db = args.db or R.OUT / f"robustness-{args.takes}.sqlite"
    if not db.exists():
        R.OUT.mkdir(parents=True, exist_ok=True)
        R.build_database(db, R.TAKE_SETS[args.takes])
    pipe = R.LibraryPipeline(db, {})
    lib, full, fps = pipe.lib, pipe.full, pipe.fps
    print(pipe.describe)
    print(f"n = {args.n} per level, seed {args.seed}, split {args.split}, pool {args.pool}, "
          f"threshold {args.threshold}", flush=True)
    names = ("plain", "pool", "grouped", "+flip", "+limbs")
    rows = []
    for jit in [float(j) / 100 for j in args.jitter.split(",")]:
        rng = np.random.default_rng(args.seed)
        qs = R.make_queries(full, fps, args.n, rng, args.split)
        hits = {k: np.zeros(2) for k in names}
        flips = missing = 0
        t_group = []
        n_distinct = []  # distinct poses (groups) among the plain first 10
        gained = lost = 0  # trials where grouped @10 hits and plain misses, and the reverse
        for c, f in qs:
            az, el = validation.random_camera(rng)
            pose, _ = R.sketch_of(full[c][f], az, el, jit, rng)
            truth = full[c][f]
            plain = lib.query(SketchQuery.of_pose(pose, 10)).results
            pool = lib.query(SketchQuery.of_pose(pose, args.pool)).results
            pp = np.stack([full[pipe.pos_of[r.clip_id]][r.frame] for r in pool])
            scores = np.array([r.score for r in pool])
            cams = np.array([(r.azimuth_deg, r.elevation_deg) for r in pool])
            t0 = time.perf_counter()
            grouped = distinct_grid(pp, scores, cams, 1.0, threshold=args.threshold, flip=False)
            flipped = distinct_grid(pp, scores, cams, 1.0, threshold=args.threshold, flip=True)
            limbs = distinct_grid(pp, scores, cams, 1.0, threshold=args.threshold, flip=True, limbs=True)
            t_group.append((time.perf_counter() - t0) / 2)
            flips += flipped.flipped >= 0
            missing += bool(flipped.note)
            plain_p = np.stack([full[pipe.pos_of[r.clip_id]][r.frame] for r in plain])
            n_distinct.append(len(group_results(plain_p[:10], [r.score for r in plain[:10]], 1.0, args.threshold)))
            at10 = {}
            for k, shown in (("plain", plain_p), ("pool", pp[:10]), ("grouped", pp[grouped.order[:10]]),
                             ("+flip", pp[flipped.order[:10]]), ("+limbs", pp[limbs.order[:10]])):
                close = turned_distance(shown, truth) <= POSE_RADIUS
                hits[k] += [close[:1].any(), close.any()]
                at10[k] = bool(close.any())
            gained += at10["grouped"] and not at10["plain"]
            lost += at10["plain"] and not at10["grouped"]
        n = len(qs)
        rows.append((jit, n, hits, flips, missing, gained, lost, float(np.mean(n_distinct))))
        print(f"jitter {jit * 100:.0f}%: " + "  ".join(f"{k} @1 {h[0] / n:.3f} @10 {h[1] / n:.3f}"
                                                      for k, h in hits.items())
              + f"  | flip placed {flips}, not in library {missing}; grouped @10 vs plain: +{gained} -{lost}; "
              f"plain first 10 hold {np.mean(n_distinct):.1f} distinct poses; grouping {np.median(t_group) * 1e3:.2f} ms",
              flush=True)
    print()
    print("| drawing error | pose hit@1 plain | pose hit@10 plain (95 % CI) | pool of "
          f"{args.pool}, first 10 | grouped @10 (95 % CI) | grouped + flip @10 | + limb flips @10 | "
          "trials grouped gains / loses @10 vs plain | flip placed / not in library | distinct poses in plain top 10 |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for jit, n, h, flips, missing, gained, lost, nd in rows:
        def ci(k, h=h, n=n):
            return "[{:.3f}, {:.3f}]".format(*wilson(h[k][1], n))

        print(f"| {jit * 100:.0f} % | {h['plain'][0] / n:.3f} | {h['plain'][1] / n:.3f} {ci('plain')} | "
              f"{h['pool'][1] / n:.3f} | {h['grouped'][1] / n:.3f} {ci('grouped')} | {h['+flip'][1] / n:.3f} | "
              f"{h['+limbs'][1] / n:.3f} | +{gained} / -{lost} | {flips} / {missing} | {nd:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
