"""Robustness of single-pose matching: the paper's protocol (Sect. 5.2), with numbers.

Random frames at least 0.5 s from a take's ends are projected from random cameras (azimuth
uniform, elevation from -30 to 60 deg uniform on the sphere), orthographically; every 2D joint
is moved uniformly within a disc of radius ``jitter`` x the figure's height on the canvas (the
projection scale times the stature, so the noise does not depend on the view), and the left/right
labels of arms and legs are shuffled. The pose is then searched in a database of snapshots
(every 4th frame of every take) with frame refinement on the full-rate takes.

Reported per jitter level:
  take hit@1 / @10  a result among the top 1 / 10 is the same take within +-0.5 s;
  pose hit@1 / @10  a result's 3D pose is within 5 % of stature of the true pose (mean joint
                    distance after centring the pelvis and the best turn about the vertical,
                    mirror allowed).

Goals: pose hit@1 >= 0.98 at 0 %, >= 0.85 at 2 %, >= 0.70 at 5 %; pose hit@10 >= 0.97 at 5 %.

Run:  python bench/robustness.py [--n 300] [--jitter 0,2,5,10,15] [--seed 1] [--baseline]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _devdata  # noqa: E402

from sketchanim.core import camera as cam  # noqa: E402
from sketchanim.core import match as M  # noqa: E402
from sketchanim.core.pose2d import from_points  # noqa: E402
from sketchanim.core.skeleton import CANONICAL_INDEX, MIRROR_INDEX  # noqa: E402

QUERY_JOINTS = [CANONICAL_INDEX[n] for n in (
    "pelvis", "collar", "neck", "head", "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow",
    "r_hand", "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot")]
CANVAS_HEIGHT = 400.0  # pixels of stature


def pose_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean joint distance of poses ``a`` [..., 18, 3] to ``b`` [18, 3] (body frame, pelvis at the
    origin), after the best turn about +Y, mirror allowed; units of stature."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    a = a - a[..., :1, :]
    b = b - b[:1]
    out = []
    for m in (False, True):
        x = a[..., MIRROR_INDEX, :] * np.array([-1.0, 1.0, 1.0]) if m else a
        num = (x[..., 2] * b[:, 0] - x[..., 0] * b[:, 2]).sum(-1)
        den = (x[..., 0] * b[:, 0] + x[..., 2] * b[:, 2]).sum(-1)
        t = np.arctan2(num, den)[..., None]
        c, s = np.cos(t), np.sin(t)
        r = np.stack([x[..., 0] * c + x[..., 2] * s, x[..., 1], -x[..., 0] * s + x[..., 2] * c], -1)
        out.append(np.linalg.norm(r - b, axis=-1).mean(-1))
    return np.minimum(out[0], out[1])


def make_queries(full, fps, n, rng):
    """Random (clip, frame) at least 0.5 s from both ends, uniform over eligible frames."""
    elig = []
    for c, (p, f) in enumerate(zip(full, fps)):
        m = int(math.ceil(0.5 * f))
        if len(p) > 2 * m:
            elig += [(c, i) for i in range(m, len(p) - m)]
    pick = rng.choice(len(elig), n, replace=False)
    return [elig[i] for i in pick]


def sketch_of(pose3d, az, el, jitter, rng):
    """The jittered, label-shuffled 2D pose of a body-frame pose; returns (Pose2D, swap code)."""
    pts = cam.project(pose3d, az, el) * CANVAS_HEIGHT + 500.0
    r = jitter * CANVAS_HEIGHT * np.sqrt(rng.random(len(pts)))
    t = rng.random(len(pts)) * 2 * np.pi
    pts = pts + np.stack([r * np.cos(t), r * np.sin(t)], -1)
    keep = np.full((18, 2), np.nan)
    keep[QUERY_JOINTS] = pts[QUERY_JOINTS]
    sa, sl = rng.random() < 0.5, rng.random() < 0.5
    pose = from_points(keep)
    return pose.swapped(sa, sl), int(sa) + 2 * int(sl)


def baseline_search(vectors, pose, grid, top_k=10):
    """Plain exhaustive baseline: fixed camera grid, equal bone weights, no refinement."""
    q = M.prepare_query(pose, weights=np.ones(M.N_BONES), reliable_length=0.0)
    best = np.full(len(vectors), np.inf)
    for a, e in grid:
        err, _ = M.errors_reference(vectors, q, np.full(len(vectors), a), np.full(len(vectors), e))
        best = np.minimum(best, err)
    return np.argsort(best)[:top_k]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=300, help="queries per jitter level")
    ap.add_argument("--jitter", default="0,2,5,10,15", help="percent of figure height")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--step", type=int, default=4, help="snapshot = every STEP-th frame")
    ap.add_argument("--baseline", action="store_true", help="also run the plain exhaustive baseline")
    ap.add_argument("--exhaustive", action="store_true", help="refine every snapshot (no staging)")
    ap.add_argument("--no-frames", action="store_true", help="no full-rate frame refinement")
    ap.add_argument("--coarse-views", default=M.DEFAULT_PLAN.coarse_views)
    ap.add_argument("--fine-views", default=M.DEFAULT_PLAN.fine_views)
    ap.add_argument("--fine-starts", type=int, default=M.DEFAULT_PLAN.fine_starts)
    ap.add_argument("--keep", type=float, default=M.DEFAULT_PLAN.keep_fraction, help="fraction kept by the coarse pass")
    ap.add_argument("--reliable", type=float, default=None, help="override match.RELIABLE_LENGTH")
    ap.add_argument("--weights", default="", help="override kind weights, e.g. shoulder=0.3,hip=0.3")
    args = ap.parse_args(argv)
    if args.reliable is not None:
        M.RELIABLE_LENGTH = args.reliable
    for item in filter(None, args.weights.split(",")):
        kind, val = item.split("=")
        for i, name in enumerate(M.BONE_NAMES):
            if name == kind or name[2:] == kind:
                M.BONE_WEIGHT[i] = float(val)

    plan = M.SearchPlan(coarse_views=args.coarse_views, coarse_steps_deg=M.DEFAULT_PLAN.coarse_steps_deg,
                        fine_views=args.fine_views, fine_starts=args.fine_starts, keep_fraction=args.keep,
                        exhaustive=args.exhaustive)
    print(f"plan: {plan}")
    clips = _devdata.load_iclone()
    pos, cid, frm, fps, full = _devdata.pseudo_db(clips, args.step)
    index = M.SnapshotIndex.build(pos, cid, frm, fps[cid])
    print(f"database: {len(clips)} takes, {sum(len(f) for f in full)} frames, {index.n} snapshots "
          f"(every {args.step}th frame); bones: {', '.join(M.BONE_NAMES)}")
    kinds = {n[2:] if n[:2] in ("l_", "r_") else n: float(w) for n, w in zip(M.BONE_NAMES, M.BONE_WEIGHT)}
    print(f"weights: {kinds}; reliable_length={M.RELIABLE_LENGTH}")
    grid = [(math.radians(a), math.radians(e)) for a in range(-180, 180, 20) for e in range(-85, 90, 10)]
    flat = index.flat_vectors()
    rows = []
    for jit in [float(j) / 100 for j in args.jitter.split(",")]:
        rng = np.random.default_rng(args.seed)
        qs = make_queries(full, fps, args.n, rng)
        hits = np.zeros(4)
        bhits = np.zeros(4)
        swap_ok = 0
        times = []
        for c, f in qs:
            az = rng.uniform(-np.pi, np.pi)
            el = math.asin(rng.uniform(math.sin(math.radians(-30)), math.sin(math.radians(60))))
            pose, sw_true = sketch_of(full[c][f], az, el, jit, rng)
            t0 = time.perf_counter()
            res = M.search(index, pose, 10, frames=None if args.no_frames else (lambda k: full[k]),
                           fps=lambda k: fps[k], plan=plan)
            times.append(time.perf_counter() - t0)
            same = (res.clip_id == c) & (np.abs(res.frame / fps[c] - f / fps[c]) <= 0.5)
            poses = np.stack([full[k][fr] for k, fr in zip(res.clip_id, res.frame)])
            close = pose_distance(poses, full[c][f]) <= 0.05
            hits += [same[:1].any(), same.any(), close[:1].any(), close.any()]
            if args.baseline:
                top = baseline_search(flat, pose, grid)
                bsame = (cid[top] == c) & (np.abs(frm[top] - f) / fps[c] <= 0.5)
                bclose = pose_distance(pos[top], full[c][f]) <= 0.05
                bhits += [bsame[:1].any(), bsame.any(), bclose[:1].any(), bclose.any()]
        hits /= len(qs)
        bhits /= len(qs)
        rows.append((jit, hits, bhits, np.median(times) * 1e3))
        print(f"jitter {jit * 100:4.0f}%: take@1 {hits[0]:.3f} take@10 {hits[1]:.3f} "
              f"pose@1 {hits[2]:.3f} pose@10 {hits[3]:.3f}  (median {np.median(times) * 1e3:.1f} ms/query)"
              + (f"  | baseline take@1 {bhits[0]:.3f} take@10 {bhits[1]:.3f} pose@1 {bhits[2]:.3f} "
                 f"pose@10 {bhits[3]:.3f}" if args.baseline else ""), flush=True)
    print()
    print(f"| jitter | take hit@1 | take hit@10 | pose hit@1 | pose hit@10 |" + (
        " baseline pose@1 | baseline pose@10 |" if args.baseline else ""))
    print("|---|---|---|---|---|" + ("---|---|" if args.baseline else ""))
    for jit, h, b, _ in rows:
        print(f"| {jit * 100:.0f}% | {h[0]:.3f} | {h[1]:.3f} | {h[2]:.3f} | {h[3]:.3f} |"
              + (f" {b[2]:.3f} | {b[3]:.3f} |" if args.baseline else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
