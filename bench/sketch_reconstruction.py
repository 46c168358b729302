"""Sketch reconstruction accuracy on synthetic hand-drawn sketches of real poses.

Draws N sketches (core.sketchgen) of random frames of the cmu-iclone takes, seen by random
cameras, reconstructs them (core.sketch.reconstruct) and prints:

- the median (and 90th percentile) 2D joint error over the 16 pose2d joints, as a percentage
  of the figure height (foot-to-head bone chain, in pixels), with the best arm and leg
  assignment (left/right are unknown in a sketch);
- the share of elbows and knees on the correct side of their limb line (limbs bent by more
  than 5% of the limb line's length; straight limbs have no side).

Usage: python bench/sketch_reconstruction.py [--n 500] [--seed 0] [--data ../shared/mocap]

``--harsh`` diagnoses the pen cases of ``bench/robustness.py --harsh`` instead
(:func:`harsh_diagnosis`): the same trials (library, split, seed, cameras, pen streams), the
reconstructed joints against the joints the pen drew from, and the pen trials asked again with
one joint group at a time replaced by the true drawn joints (what each group's reconstruction
error costs in pose hit@1):

    python bench/sketch_reconstruction.py --harsh [--n 150] [--split tune] [--cases pen-harsh,pen]
        [--jitter 0,2,5] [--no-query] [--recon KEY=VALUE,...]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from iclone_poses import sample_poses
from sketchanim.core.skeleton import CANONICAL_INDEX as CI
from sketchanim.core.skeleton import CANONICAL_NAMES
from sketchanim.core.sketch import reconstruct
from sketchanim.core.sketchgen import (
    EVAL_JOINTS,
    apply_swaps,
    best_assignment_errors,
    generate_sketch,
    limb_side_checks,
)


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


# --------------------------------------------------------------------------- --harsh diagnosis

#: Joint groups replaced by the drawn truth, one at a time (``--harsh``).
GROUPS: dict[str, tuple[str, ...]] = {
    "spine": ("pelvis", "spine_lower", "spine_upper", "collar"),
    "spine-mid": ("spine_lower", "spine_upper"),
    "head": ("neck", "head"),
    "shoulders": ("l_shoulder", "r_shoulder"),
    "hips": ("l_hip", "r_hip"),
    "elbows": ("l_elbow", "r_elbow"),
    "knees": ("l_knee", "r_knee"),
    "hands-feet": ("l_hand", "r_hand", "l_foot", "r_foot"),
    "all": tuple(n for n in CANONICAL_NAMES),
    # every joint where the pen was put (the truth plus the placement error): what the strokes carry
    "drawn": tuple(n for n in CANONICAL_NAMES),
}
DIAG_JOINTS = EVAL_JOINTS + ("spine_lower", "spine_upper")


def pen_generated(pose3d, az, el, level, rng):
    """:func:`_harsh.pen_drawing`'s sketch itself (the same random draws, in the same order):
    ``(GeneratedSketch, SketchPose or None, drawn)``, ``drawn [18, 2]`` the points the pen was
    put at (the projected joints plus the generator's placement error, its first draw)."""
    import copy
    import math

    from sketchanim.core.sketch import SketchError
    from sketchanim.core.sketchgen import CANVAS, Camera, figure_height

    fh = figure_height(pose3d)
    scale = rng.uniform(350.0, 650.0) / max(fh, 1e-9)
    c = Camera(math.degrees(az), math.degrees(el), float(scale), (0.0, 0.0))
    target = np.array(CANVAS, float) / 2 + rng.normal(0, 30, 2)
    cam = Camera(c.azimuth_deg, c.elevation_deg, c.scale, tuple(target - c.project(pose3d).mean(0)))
    sigma = math.hypot(0.004, level / 2 / max(fh, 1e-9))
    twin = copy.deepcopy(rng)
    g = generate_sketch(pose3d, rng, camera=cam, place_sigma=sigma)
    drawn = g.truth + twin.normal(0, sigma * g.height_px, g.truth.shape)
    try:
        return g, reconstruct(g.sketch), drawn
    except SketchError:
        return g, None, drawn


def _figure(case, pose3d, seed, trial, args):
    """The figure the pen draws in ``case`` (``_harsh.drawing`` up to the pen)."""
    import _harsh

    conv, err, _ = _harsh.CASES[case]
    err = args.length_error if err is None else err
    p = _harsh.drawn_joints(pose3d, args.head_shift, conv)
    if err:
        p = _harsh.scale_bones(p, err, np.random.default_rng([seed, trial, 1]))[0]
    return p


def diagnose_trial(g, r) -> dict:
    """What the reconstruction ``r`` (SketchPose) made of the generated sketch ``g``."""
    truth, H = g.truth, g.height_px
    e, sw = best_assignment_errors(r.positions, truth)
    rec = apply_swaps(r.positions, sw)
    extra = np.linalg.norm(rec[[CI["spine_lower"], CI["spine_upper"]]] - truth[[CI["spine_lower"], CI["spine_upper"]]],
                           axis=1)
    err = np.concatenate([e, extra]) / H
    sides = limb_side_checks(rec, truth)
    kinds = {}
    for rep in r.strokes:
        if rep.role in ("arm", "leg"):
            kinds.setdefault(rep.role, []).append(rep.kind)
        elif rep.role == "head":
            kinds["head"] = [rep.kind]
    # a limb read the wrong way round: its shoulder (hip) nearer the true hand (foot)
    flips = 0
    for g_ in "lr":
        for a, b in (("shoulder", "hand"), ("hip", "foot")):
            ra, ta, tb = rec[CI[f"{g_}_{a}"]], truth[CI[f"{g_}_{a}"]], truth[CI[f"{g_}_{b}"]]
            flips += int(np.linalg.norm(ra - tb) < np.linalg.norm(ra - ta))
    spine_flip = bool(np.linalg.norm(rec[CI["pelvis"]] - truth[CI["collar"]])
                      < np.linalg.norm(rec[CI["pelvis"]] - truth[CI["pelvis"]]))
    return {"err": err, "rec": rec, "sides": sides, "kinds": kinds, "flips": flips, "spine_flip": spine_flip}


def replaced(rec: np.ndarray, truth: np.ndarray, names) -> object:
    """A Pose2D of ``rec`` [18, 2] (labels aligned with the truth) with ``names`` set to the truth."""
    from sketchanim.core.pose2d import Pose2D

    out = np.array(rec, np.float64)
    for n in names:
        out[CI[n]] = truth[CI[n]]
    return Pose2D(out, np.isfinite(out).all(axis=1), False, None)


def harsh_diagnosis(argv) -> int:
    """``--harsh``: reconstruction errors and per-group replacement on the harsh bench's pen trials."""
    import _harsh
    import _heldout
    from sketchanim.storage.library import Library

    ap = argparse.ArgumentParser(prog="sketch_reconstruction.py --harsh")
    ap.add_argument("--n", type=int, default=150)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--split", choices=("all", "tune", "test"), default="tune")
    ap.add_argument("--cases", default="pen-harsh,pen")
    ap.add_argument("--jitter", default="0,2,5")
    ap.add_argument("--groups", default=",".join(GROUPS), help=f"of {', '.join(GROUPS)}")
    ap.add_argument("--no-query", action="store_true", help="joint errors only")
    ap.add_argument("--recon", action="append", default=[], metavar="KEY=VALUE,...",
                    help="core.sketch_reconstruct settings; twice: compare old and new reconstruction")
    ap.add_argument("--head-shift", type=float, default=_harsh.HEAD_SHIFT)
    ap.add_argument("--length-error", type=float, default=_harsh.LENGTH_ERROR)
    a = ap.parse_args(argv)
    from sketchanim.core import sketch_reconstruct as skr

    recons = []
    for spec in a.recon or [""]:
        kw = {}
        for item in filter(None, (x.strip() for x in spec.split(","))):
            k, v = item.split("=", 1)
            if not hasattr(skr, k):
                ap.error(f"--recon: core.sketch_reconstruct has no setting {k!r}")
            kw[k] = _harsh.setting_value(v)
        recons.append((spec or "default", kw))
    groups = [x for x in a.groups.split(",") if x]
    lib = Library(_heldout.default_path(_harsh.OUT, _heldout.DEFAULT_FPS, 0))
    trials = _heldout.Trials(lib, a.n, a.seed, a.split)
    if not a.no_query:
        lib.warm_up()
    v0 = _harsh.parse_variant("default")
    print(f"{len(trials.trials)} trials per level, split {a.split}, seed {a.seed}; reconstructions: "
          + "; ".join(n for n, _ in recons))
    for case in [c for c in a.cases.split(",") if c]:
        for level in [float(j) / 100 for j in a.jitter.split(",")]:
            for rname, kw in recons:
                saved = {k: getattr(skr, k) for k in kw}
                errs, sides, kinds, flips, sflips, failed = [], [], {}, 0, 0, 0
                hits = {gname: [] for gname in ["recon"] + groups}
                try:
                    for k, v in kw.items():
                        setattr(skr, k, v)
                    for i, (cid, f, az, el) in enumerate(trials.trials):
                        fig = _figure(case, trials.pose(cid, f), a.seed, i, a)
                        g, r, drawn = pen_generated(fig, az, el, level, np.random.default_rng([a.seed, i, 2]))
                        if r is None:
                            failed += 1
                            for gname in hits:
                                hits[gname].append(0.0)
                            continue
                        d = diagnose_trial(g, r)
                        errs.append(d["err"])
                        sides += [ok for _, ok in d["sides"]]
                        for role, ks in d["kinds"].items():
                            for x in ks:
                                kinds[(role, x)] = kinds.get((role, x), 0) + 1
                        flips += d["flips"]
                        sflips += int(d["spine_flip"])
                        if a.no_query:
                            continue
                        for gname in hits:
                            pose = (r.to_pose2d() if gname == "recon"
                                    else replaced(d["rec"], drawn if gname == "drawn" else g.truth, GROUPS[gname]))
                            hits[gname].append(trials.hits(_harsh.ask(lib, pose, v0), cid, f)[0])
                finally:
                    for k, v in saved.items():
                        setattr(skr, k, v)
                E = 100 * np.array(errs)
                print(f"\n## {case} {level * 100:.0f} %  reconstruction {rname}  ({failed} not reconstructed)")
                print("joint        median   p90   >5%  (% of figure height)")
                for j, name in enumerate(DIAG_JOINTS):
                    print(f"  {name:11s} {np.median(E[:, j]):6.2f} {np.percentile(E[:, j], 90):6.2f} "
                          f"{(E[:, j] > 5).mean():5.2f}")
                print(f"  all joints median {np.median(E):.2f}, mean {E.mean():.2f}; elbows/knees on the wrong side "
                      f"{1 - np.mean(sides):.3f} of {len(sides)}; limbs read the wrong way {flips}; spine flipped "
                      f"{sflips}")
                print("  kinds: " + ", ".join(f"{r_}/{k_} {n}" for (r_, k_), n in sorted(kinds.items())))
                if not a.no_query:
                    base = np.mean(hits["recon"])
                    print("  pose hit@1: reconstructed %.3f; with the true drawn joints of " % base + ", ".join(
                        f"{gname} {np.mean(hits[gname]):.3f} ({np.mean(hits[gname]) - base:+.3f})" for gname in groups))
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--harsh" in argv:
        return harsh_diagnosis([x for x in argv if x != "--harsh"])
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
