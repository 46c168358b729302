"""Sketch reconstruction accuracy on synthetic hand-drawn sketches of real poses.

Draws N sketches (core.sketchgen) of random frames of the cmu-iclone takes, seen by random
cameras, reconstructs them (core.sketch.reconstruct) and prints:

- the median (and 90th percentile) 2D joint error over the 16 pose2d joints, as a percentage
  of the figure height (foot-to-head bone chain, in pixels), with the best arm and leg
  assignment (left/right are unknown in a sketch);
- the share of elbows and knees on the correct side of their limb line (limbs bent by more
  than 5% of the limb line's length; straight limbs have no side).

Usage: python bench/sketch_reconstruction.py [--n 500] [--seed 0] [--data ../shared/mocap]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from iclone_poses import sample_poses  # noqa: E402

from sketchanim.core.sketch import reconstruct  # noqa: E402
from sketchanim.core.sketchgen import (  # noqa: E402
    EVAL_JOINTS, apply_swaps, best_assignment_errors, generate_sketch, limb_side_checks)


def evaluate(poses: np.ndarray, rng: np.random.Generator, **gen_kw) -> dict:
    errs, sides, failures, per_joint = [], [], [], []
    t0 = time.perf_counter()
    t_rec = 0.0
    for k, p in enumerate(poses):
        g = generate_sketch(p, rng, **gen_kw)
        t1 = time.perf_counter()
        r = reconstruct(g.sketch)
        t_rec += time.perf_counter() - t1
        e, sw = best_assignment_errors(r.positions, g.truth)
        rel = e / g.height_px
        errs.append(np.median(rel))
        per_joint.append(rel)
        s = limb_side_checks(apply_swaps(r.positions, sw), g.truth)
        sides += [ok for _, ok in s]
        if not all(ok for _, ok in s) or rel.max() > 0.15:
            failures.append((k, rel.max(), [j for j, ok in s if not ok], g.options))
    dt = time.perf_counter() - t0
    per_joint = np.array(per_joint)
    return {"per_sketch_median": np.array(errs), "per_joint": per_joint, "sides": np.array(sides),
            "failures": failures, "seconds": dt, "reconstruct_seconds": t_rec}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", default=os.environ.get(
        "SKETCHANIM_TEST_DATA", str(Path(__file__).resolve().parents[1].parent / "shared" / "mocap")))
    ap.add_argument("--files", type=int, default=25, help="number of cmu-iclone takes to sample")
    ap.add_argument("--no-loader", action="store_true", help="read BVH with bvhio, not storage.loader")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--wobble", type=float, default=0.01,
                    help="sideways wobble per wave, fraction of the stroke length (stress: 0.02)")
    ap.add_argument("--cache", default="", help="npz file to keep the sampled poses in (reused when present)")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    files = sorted((Path(a.data) / "cmu-iclone").glob("*.bvh"))
    if not files:
        print(f"no cmu-iclone BVH files under {a.data}", file=sys.stderr)
        return 1
    files = [files[i] for i in np.sort(rng.choice(len(files), min(a.files, len(files)), replace=False))]
    per_file = int(np.ceil(a.n / len(files)))
    t0 = time.perf_counter()
    cache = Path(a.cache) if a.cache else None
    if cache is not None and cache.is_file():
        z = np.load(cache, allow_pickle=False)
        poses, labels, source = z["poses"], [tuple(x) for x in z["labels"].tolist()], "cache"
    else:
        poses, labels, source = sample_poses(files, per_file, rng, use_loader=not a.no_loader)
        if cache is not None:
            np.savez(cache, poses=poses, labels=np.array([f"{n}:{f}" for n, f in labels]))
    poses, labels = poses[: a.n], labels[: a.n]
    print(f"loaded {len(poses)} poses from {len(files)} cmu-iclone takes via {source} "
          f"in {time.perf_counter() - t0:.1f} s")
    res = evaluate(poses, rng, wobble=a.wobble)
    pj = res["per_joint"]
    allj = pj.ravel()
    print(f"sketches: {len(poses)}  reconstruct: {1000 * res['reconstruct_seconds'] / len(poses):.2f} ms "
          f"each (generate + reconstruct {1000 * res['seconds'] / len(poses):.2f} ms)")
    print(f"median 2D joint error: {100 * np.median(allj):.2f}% of figure height "
          f"(p90 {100 * np.percentile(allj, 90):.2f}%, p99 {100 * np.percentile(allj, 99):.2f}%)  "
          f"[target <= 3%]")
    print(f"elbows/knees on the correct side: {100 * res['sides'].mean():.2f}% "
          f"of {res['sides'].size} bent limbs  [target >= 98%]")
    print("per joint median / p90 (% of height):")
    for j, name in enumerate(EVAL_JOINTS):
        print(f"  {name:11s} {100 * np.median(pj[:, j]):5.2f} {100 * np.percentile(pj[:, j], 90):6.2f}")
    if a.verbose:
        for k, mx, bad, opts in res["failures"][:30]:
            print("  fail", k, labels[k], f"max {100 * mx:.1f}%", bad, opts)
    ok = np.median(allj) <= 0.03 and res["sides"].mean() >= 0.98
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
