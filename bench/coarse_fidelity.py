"""How well the coarse pass keeps the exhaustive top 10: the figures behind SearchPlan's choices.

bench/latency.py's protocol (real snapshots augmented to ``--size`` with turns and mirroring;
random snapshots seen from random cameras, jittered, left/right labels shuffled; ``--drop``
removes joints for partial sketches). For every query, the exhaustive search's top 10 is
found, and for each coarse pass below the rank of the worst of them after that pass (how
many snapshots score better than it). The staged top 10 equals the exhaustive one when every
one of them is kept, i.e. when that rank is under the kept fraction (2 %: ``keep_fraction``).

Coarse passes:

* ``default``: :data:`match.DEFAULT_PLAN`'s (for a sketch of 6 bones or more: the fitted start
  cameras, the best 20 % refined);
* ``coded``: the coded start-view plan (``fit_start=False``);
* ``fit``, ``fit 7.5``, ``fit 15/7.5``: the fitted start cameras refined over those rounds on
  every snapshot (no pruning).

Printed per pass: the median, p90 and largest worst rank, and the share of queries whose
worst rank is within the best 1 / 1.5 / 2 %.

Run:  python bench/coarse_fidelity.py [--seed 3] [--n 200] [--jitter 0.02] [--size 200000]
      python bench/coarse_fidelity.py --n 60 --seed 17 --drop l_hip,l_knee,l_foot,r_hip,r_knee,r_foot,r_shoulder,r_elbow,r_hand
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _devdata  # noqa: E402
import latency  # noqa: E402

from sketchanim.core import match as M  # noqa: E402
from sketchanim.core.pose2d import Pose2D  # noqa: E402
from sketchanim.core.skeleton import CANONICAL_INDEX  # noqa: E402


def coarse_errors(index, q) -> dict[str, np.ndarray]:
    """Flat raw coarse errors [n] of every pass for one query."""
    n = index.n
    out = {"default": (M._fit_pass(index, q, M.DEFAULT_PLAN) if M.DEFAULT_PLAN.fits(q)
                       else M._coarse_pass(index, q, M.DEFAULT_PLAN))[:n],
           "coded": M._coarse_pass(index, q, replace(M.DEFAULT_PLAN, fit_start=False))[:n]}
    for steps in ((), (7.5,), (15.0, 7.5)):
        name = "fit " + "/".join(f"{s:g}" for s in steps) if steps else "fit"
        out[name] = M._run_fit(index.vectors, q, np.radians(np.array(steps, np.float64)))[0][:n]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--n", type=int, default=200, help="queries")
    ap.add_argument("--jitter", type=float, default=0.02)
    ap.add_argument("--size", type=int, default=200_000, help="snapshots")
    ap.add_argument("--drop", default="", help="comma-separated joints left out of every sketch")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    base, *_ = _devdata.pseudo_db(_devdata.load_iclone(), 4)
    pos = latency.augment(base, args.size, rng)
    index = M.SnapshotIndex.build(pos)
    poses = latency.random_queries(pos, args.n, args.jitter, rng)
    if args.drop:
        gone = np.isin(np.arange(len(poses[0].present)), [CANONICAL_INDEX[j] for j in args.drop.split(",")])
        poses = [Pose2D(p.points, p.present & ~gone, p.lr_known, p.time) for p in poses]
    worst: dict[str, list[int]] = {}
    bones = 0
    for pose in poses:
        q = M.prepare_query(pose)
        bones = int(np.count_nonzero(q.weights > 0))
        top = M.score_all(index, q, exhaustive=True).snapshot[:10]
        for name, e in coarse_errors(index, q).items():
            worst.setdefault(name, []).append(int(np.sum(e < e[top].max())))
    n = index.n
    print(f"{args.n} queries, seed {args.seed}, jitter {args.jitter:g}, {n} snapshots, "
          f"{bones} bones per sketch{' (dropped: ' + args.drop + ')' if args.drop else ''}")
    print("worst coarse rank of the exhaustive top 10, and the share of queries within the best 1 / 1.5 / 2 %")
    for name, v in worst.items():
        v = np.array(v)
        print(f"  {name:10s} median {np.median(v):6.0f}  p90 {np.percentile(v, 90):7.0f}  max {v.max():7d}   "
              f"{np.mean(v < 0.01 * n):.3f} / {np.mean(v < 0.015 * n):.3f} / {np.mean(v < 0.02 * n):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
