"""Matching from pen sketches: pose hit@1 from synthetic sketches vs exact 2D poses at 2 % jitter.

The same random frames and cameras are queried three ways through the matcher (core.match):

  (a) exact  2 %  the robustness protocol (bench/robustness.py): the orthographic projection of
                  the 16 query joints, each moved uniformly within a disc of radius 2 % of the
                  figure height on the canvas (projection scale x stature), left/right labels
                  of arms and legs shuffled;
  (b) sketch      a synthetic hand-drawn sketch of the same pose from the same camera
                  (core.sketchgen.generate_sketch: six strokes with wobble, rounded corners,
                  placement error, overshoot, pen hooks, random stroke order and direction; no
                  extra jitter), reconstructed by core.sketch.reconstruct and searched as its
                  Pose2D (left/right unknown: the stroke order decides the labels);
  (c) exact  0 %  the exact projection, labels shuffled (reference).

Frames: uniform over the frames at least 0.5 s from a take's ends (robustness.make_queries).
Cameras: the robustness protocol's distribution (azimuth uniform, elevation -30..60 deg uniform
on the sphere), rendered for (b) with sketchgen's Camera (same orthographic convention; the
figure 350-650 px tall, centred on the 1200 x 900 canvas like sketchgen.random_camera). The
database is robustness.py's: every 4th frame of every cmu-iclone take, body-frame normalised,
with frame refinement on the full-rate takes.

Hits (robustness.py): take hit@k, a result among the top k is the same take within +-0.5 s;
pose hit@k, a result's 3D pose is within 5 % of stature of the true pose (robustness.pose_distance).

Goal: pose hit@1 (b) >= 0.90 x pose hit@1 (a).

Also printed: the 2D joint errors of the reconstruction (best arm/leg assignment, % of
sketchgen's figure height, the foot-to-head bone chain) next to the error the 2 % jitter puts on
the same joints in the same unit; the time per query; and, for the queries that (b) misses and
(a) hits, which joints the reconstruction got most wrong and how (a limb stroke read backwards,
or which of its joints is worst).

Run:  python bench/sketch_matching.py [--n 300] [--seed 1] [--jitter 2] [--verbose]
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
from robustness import make_queries, pose_distance, sketch_of  # noqa: E402

from sketchanim.core import camera as cam  # noqa: E402
from sketchanim.core import match as M  # noqa: E402
from sketchanim.core.sketch import SketchError, reconstruct  # noqa: E402
from sketchanim.core.sketchgen import (  # noqa: E402
    CANVAS, EVAL_JOINTS, Camera, apply_swaps, best_assignment_errors, figure_height, generate_sketch)
from sketchanim.core.skeleton import CANONICAL_INDEX as CI  # noqa: E402

EVAL_IDX = [CI[n] for n in EVAL_JOINTS]


def draw_cameras(n: int, rng: np.random.Generator) -> np.ndarray:
    """Robustness protocol cameras ``[n, 2]`` (azimuth, elevation) radians."""
    az = rng.uniform(-np.pi, np.pi, n)
    el = np.arcsin(rng.uniform(math.sin(math.radians(-30)), math.sin(math.radians(60)), n))
    return np.stack([az, el], -1)


def sketch_camera(pose: np.ndarray, az: float, el: float, rng: np.random.Generator,
                  canvas=CANVAS, height_px=(350.0, 650.0)) -> Camera:
    """sketchgen's Camera for the view (az, el) radians: figure 350-650 px tall, centred."""
    scale = rng.uniform(*height_px) / max(figure_height(pose), 1e-9)
    c = Camera(math.degrees(az), math.degrees(el), float(scale), (0.0, 0.0))
    target = np.array(canvas, float) / 2 + rng.normal(0, 30, 2)
    return Camera(c.azimuth_deg, c.elevation_deg, c.scale, tuple(target - c.project(pose).mean(0)))


def hits(res, c: int, f: int, full, fps) -> np.ndarray:
    """[take@1, take@10, pose@1, pose@10] of one result list (robustness.py's definitions)."""
    if res is None or len(res.clip_id) == 0:
        return np.zeros(4)
    same = (res.clip_id == c) & (np.abs(res.frame - f) / fps[c] <= 0.5)
    poses = np.stack([full[k][fr] for k, fr in zip(res.clip_id, res.frame)])
    close = pose_distance(poses, full[c][f]) <= 0.05
    return np.array([same[:1].any(), same.any(), close[:1].any(), close.any()], float)


def run(full, fps, index, n: int, seed: int, jitter: float, plan=None, verbose: bool = False) -> dict:
    """Query ``n`` frames three ways; returns per-query hit arrays, errors and timings."""
    rng = np.random.default_rng(seed)
    qs = make_queries(full, fps, n, rng)
    views = draw_cameras(len(qs), rng)
    frames = lambda k: full[k]  # noqa: E731
    rate = lambda k: fps[k]  # noqa: E731

    def search(pose):
        t0 = time.perf_counter()
        r = M.search(index, pose, 10, frames=frames, fps=rate, plan=plan)
        return r, time.perf_counter() - t0

    out = {k: np.zeros((len(qs), 4)) for k in ("a", "b", "c")}
    t_search = {k: [] for k in ("a", "b", "c")}
    t_rec, rec_err, jit_err, failures, detail = [], [], [], [], []
    # one noise stream per condition, so that (a) and (c) shuffle the labels the same way
    rng_a, rng_c, rng_b = (np.random.default_rng([seed, k]) for k in (1, 2, 3))
    t_all = time.perf_counter()
    for i, (c, f) in enumerate(qs):
        pose3d = full[c][f]
        az, el = views[i]
        # (a) exact 2D pose with jitter; its per-joint error in figure-height units for context
        pa, _ = sketch_of(pose3d, az, el, jitter, rng_a)
        exact = cam.project(pose3d, az, el) * 400.0 + 500.0  # robustness.sketch_of's canvas
        h_a = figure_height(pose3d) * 400.0
        ja = np.linalg.norm(_unswap(pa.points, exact)[EVAL_IDX] - exact[EVAL_IDX], axis=1) / h_a
        jit_err.append(ja)
        ra, ta = search(pa)
        out["a"][i] = hits(ra, c, f, full, fps)
        t_search["a"].append(ta)
        # (c) exact, no jitter
        pc, _ = sketch_of(pose3d, az, el, 0.0, rng_c)
        rc, tc = search(pc)
        out["c"][i] = hits(rc, c, f, full, fps)
        t_search["c"].append(tc)
        # (b) synthetic sketch, reconstructed
        g = generate_sketch(pose3d, rng_b, camera=sketch_camera(pose3d, az, el, rng_b))
        t0 = time.perf_counter()
        try:
            sp = reconstruct(g.sketch)
        except SketchError as e:
            failures.append((i, str(e)))
            rec_err.append(np.full(len(EVAL_IDX), np.nan))
            detail.append(None)
            continue
        t_rec.append(time.perf_counter() - t0)
        e, _ = best_assignment_errors(sp.positions, g.truth)
        rec_err.append(e / g.height_px)
        rb, tb = search(sp.to_pose2d())
        out["b"][i] = hits(rb, c, f, full, fps)
        t_search["b"].append(tb)
        detail.append((g, sp, rb))
        if verbose and (i + 1) % 25 == 0:
            m = {k: v[: i + 1, 2].mean() for k, v in out.items()}
            print(f"  {i + 1}/{len(qs)}: pose@1 a {m['a']:.3f} b {m['b']:.3f} c {m['c']:.3f}  "
                  f"({time.perf_counter() - t_all:.0f} s)", flush=True)
    return {"queries": qs, "views": views, "hits": out, "t_search": t_search, "t_rec": np.array(t_rec),
            "rec_err": np.array(rec_err), "jit_err": np.array(jit_err), "failures": failures,
            "detail": detail, "seconds": time.perf_counter() - t_all}


def _unswap(points: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """``points`` [18, 2] with arms/legs relabelled to their best assignment against ``exact``."""
    p = np.array(points, float)
    for names in (("shoulder", "elbow", "hand"), ("hip", "knee", "foot")):
        li = [CI["l_" + n] for n in names]
        ri = [CI["r_" + n] for n in names]
        s = np.linalg.norm(p[li] - exact[li], axis=1).sum() + np.linalg.norm(p[ri] - exact[ri], axis=1).sum()
        x = np.linalg.norm(p[li] - exact[ri], axis=1).sum() + np.linalg.norm(p[ri] - exact[li], axis=1).sum()
        if x < s:
            p[li + ri] = p[ri + li]
    return p


def limb_failures(g, sp, tol: float = 0.05) -> list[tuple[str, str]]:
    """Limbs of a reconstruction with a joint more than ``tol`` figure heights off.

    Returns ``(limb, kind)`` pairs, ``limb`` like ``"l_arm"`` (after the best arm/leg
    assignment), ``kind`` one of ``"backwards"`` (the stroke's ends exchanged: shoulder at the
    hand and hand at the shoulder, both within ``tol``), else which joint is worst: ``"root"``
    (shoulder/hip), ``"middle"`` (elbow/knee) or ``"tip"`` (hand/foot).
    """
    _, sw = best_assignment_errors(sp.positions, g.truth)
    rec = apply_swaps(sp.positions, sw)
    t, H = g.truth, g.height_px
    out = []
    for side in "lr":
        for limb, names in (("arm", ("shoulder", "elbow", "hand")), ("leg", ("hip", "knee", "foot"))):
            a, m, b = (CI[f"{side}_{n}"] for n in names)
            e = [np.linalg.norm(rec[k] - t[k]) / H for k in (a, m, b)]
            if max(e) <= tol:
                continue
            flipped = max(np.linalg.norm(rec[a] - t[b]), np.linalg.norm(rec[b] - t[a])) / H
            kind = "backwards" if flipped <= tol else ("root", "middle", "tip")[int(np.argmax(e))]
            out.append((f"{side}_{limb}", kind))
    return out


def analyse_losses(r: dict, full) -> list[str]:
    """Lines describing the queries (b) misses and (a) hits at pose@1."""
    h = r["hits"]
    lost = np.nonzero((h["a"][:, 2] == 1) & (h["b"][:, 2] == 0))[0]
    won = np.nonzero((h["a"][:, 2] == 0) & (h["b"][:, 2] == 1))[0]
    both = np.nonzero((h["a"][:, 2] == 1) & (h["b"][:, 2] == 1))[0]
    err = r["rec_err"]
    gross = np.isfinite(err).all(1) & (np.nan_to_num(err, nan=1.0).max(1) > 0.05)
    lines = [f"sketches with a joint > 5% of figure height off: {gross.sum()} of {len(err)}; pose@1 (b) "
             f"among them {h['b'][gross, 2].mean() if gross.any() else float('nan'):.3f} "
             f"((a) {h['a'][gross, 2].mean() if gross.any() else float('nan'):.3f}), "
             f"among the rest {h['b'][~gross, 2].mean():.3f} ((a) {h['a'][~gross, 2].mean():.3f})"]
    lines += [f"pose@1 lost by the sketch (a hit, b miss): {len(lost)}; won (a miss, b hit): {len(won)}; "
             f"both hit: {len(both)}"]
    if len(lost):
        ok = np.isfinite(err[lost]).all(1)
        el, eb = err[lost][ok], err[both]
        lines.append("  reconstruction error, lost vs both-hit queries (median / max joint, % of figure height): "
                     f"{100 * np.median(el):.2f} / {100 * np.median(el.max(1)):.2f}  vs  "
                     f"{100 * np.median(eb):.2f} / {100 * np.median(eb.max(1)):.2f}")
        worst = np.bincount(np.argmax(el, 1), minlength=len(EVAL_JOINTS))
        lines.append("  worst joint in lost queries: " + ", ".join(
            f"{EVAL_JOINTS[j]} {worst[j]}" for j in np.argsort(-worst) if worst[j]))
        wb = np.bincount(np.argmax(eb, 1), minlength=len(EVAL_JOINTS))
        lines.append("  worst joint in both-hit queries: " + ", ".join(
            f"{EVAL_JOINTS[j]} {wb[j]}" for j in np.argsort(-wb)[:6] if wb[j]))
        kinds = [limb_failures(r["detail"][i][0], r["detail"][i][1]) for i in lost if r["detail"][i] is not None]
        flat = [k for ks in kinds for k in ks]
        lines.append(f"  limb failures in lost queries (joint > 5% of figure height off): "
                     f"stroke read backwards {sum(k[1] == 'backwards' for k in flat)}, "
                     f"worst at the shoulder/hip {sum(k[1] == 'root' for k in flat)}, "
                     f"at the elbow/knee {sum(k[1] == 'middle' for k in flat)}, "
                     f"at the hand/foot {sum(k[1] == 'tip' for k in flat)}; lost queries without any: "
                     f"{sum(not ks for ks in kinds)}")
        el_deg = np.degrees(r["views"][lost, 1])
        lines.append(f"  elevation of lost queries (deg): median {np.median(el_deg):.0f}, "
                     f"share above 40: {np.mean(el_deg > 40):.2f} (all queries {np.mean(np.degrees(r['views'][:, 1]) > 40):.2f})")
        for i in lost[:12]:
            d = r["detail"][i]
            if d is None:
                continue
            g, sp, rb = d
            c, f = r["queries"][i]
            dist = pose_distance(full[rb.clip_id[0]][rb.frame[0]], full[c][f]) if len(rb.clip_id) else np.nan
            e = err[i]
            top = np.argsort(-e)[:3]
            lines.append(f"  q{i}: az {math.degrees(r['views'][i, 0]):6.0f} el {math.degrees(r['views'][i, 1]):4.0f}  "
                         f"top-1 pose distance {100 * dist:.1f}% (hit <= 5%), score {rb.score[0]:.3f}; "
                         f"worst joints " + ", ".join(f"{EVAL_JOINTS[j]} {100 * e[j]:.1f}%" for j in top)
                         + "; " + (", ".join(f"{a} {k}" for a, k in limb_failures(g, sp)) or "no limb off"))
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=300, help="queries (the same frames and cameras for a, b, c)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jitter", type=float, default=2.0, help="percent of figure height for (a)")
    ap.add_argument("--step", type=int, default=4, help="snapshot = every STEP-th frame")
    ap.add_argument("--verbose", action="store_true", help="progress and the analysis of lost queries")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    clips = _devdata.load_iclone()
    pos, cid, frm, fps, full = _devdata.pseudo_db(clips, args.step)
    index = M.SnapshotIndex.build(pos, cid, frm, fps[cid])
    print(f"plan: {M.DEFAULT_PLAN}")
    print(f"database: {len(clips)} takes, {sum(len(f) for f in full)} frames, {index.n} snapshots "
          f"(every {args.step}th frame), built in {time.perf_counter() - t0:.1f} s")
    # the two camera models must agree (sketchgen's Camera vs core.camera), up to scale and offset
    probe = full[0][len(full[0]) // 2]
    for az, el in ((0.3, 0.2), (-2.5, -0.4), (1.9, 0.9)):
        a = Camera(math.degrees(az), math.degrees(el), 1.0, (0.0, 0.0)).project(probe)
        if not np.allclose(a, cam.project(probe, az, el), atol=1e-9):
            print("camera conventions differ between sketchgen.Camera and core.camera", file=sys.stderr)
            return 1
    r = run(full, fps, index, args.n, args.seed, args.jitter / 100.0, verbose=args.verbose)
    h = {k: v.mean(0) for k, v in r["hits"].items()}
    n = len(r["queries"])
    ts = {k: np.median(v) * 1e3 for k, v in r["t_search"].items()}
    print(f"queries: {n} (seed {args.seed}); cameras: azimuth uniform, elevation -30..60 deg uniform on the "
          f"sphere; {len(r['failures'])} sketches failed to reconstruct (counted as misses)")
    for i, msg in r["failures"][:5]:
        print(f"  reconstruct failed on q{i}: {msg}")
    print()
    print("| query | take hit@1 | take hit@10 | pose hit@1 | pose hit@10 | median search ms |")
    print("|---|---|---|---|---|---|")
    for k, name in (("c", "(c) exact, 0% jitter"), ("a", f"(a) exact, {args.jitter:g}% jitter"),
                    ("b", "(b) sketch, reconstructed")):
        print(f"| {name} | {h[k][0]:.3f} | {h[k][1]:.3f} | {h[k][2]:.3f} | {h[k][3]:.3f} | {ts[k]:.0f} |")
    ratio = h["b"][2] / max(h["a"][2], 1e-12)
    se = math.sqrt(h["b"][2] * (1 - h["b"][2]) / n) / max(h["a"][2], 1e-12)
    print()
    print(f"pose hit@1 ratio (b)/(a): {ratio:.3f} (+-{se:.3f} binomial s.e. of b)  [goal >= 0.90] "
          f"{'PASS' if ratio >= 0.9 else 'FAIL'}")
    print(f"take hit@1 ratio (b)/(a): {h['b'][0] / max(h['a'][0], 1e-12):.3f}; "
          f"pose hit@10 ratio: {h['b'][3] / max(h['a'][3], 1e-12):.3f}")
    re = r["rec_err"][np.isfinite(r["rec_err"]).all(1)]
    je = r["jit_err"]
    print(f"2D joint error (% of figure height, 16 joints, best arm/leg assignment): sketch reconstruction "
          f"median {100 * np.median(re):.2f} p90 {100 * np.percentile(re, 90):.2f}; "
          f"{args.jitter:g}% jitter median {100 * np.median(je):.2f} p90 {100 * np.percentile(je, 90):.2f}")
    print(f"time per query: reconstruct median {np.median(r['t_rec']) * 1e3:.1f} ms; search median "
          f"(a) {ts['a']:.0f} / (b) {ts['b']:.0f} / (c) {ts['c']:.0f} ms; whole run {r['seconds']:.0f} s "
          f"({r['seconds'] / n:.2f} s per query, three searches each)")
    if args.verbose:
        print()
        print("\n".join(analyse_losses(r, full)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
