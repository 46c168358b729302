"""How high can pose hit@1 / @10 go on the harsh bench's drawings at all? (issue 20, ``ceiling``)

Run as ``python bench/ceiling.py [--n 150 --split test --cases exact,harsh --jitter 0,2,5,10,15]``.
The trials are exactly those of ``bench/robustness.py --harsh`` (:class:`_heldout.Trials` on
``bench/out/harsh-30fps.sqlite``, the same ``--n``, ``--seed`` and ``--split``; each drawing from
:func:`_harsh.drawing`), so every table lines up with that bench's ``Library.query`` figures.

Every full-rate frame of the library's real takes (``Library.body_positions``, about 31k frames)
is a candidate. A candidate's fit to a drawing: its 16 query joints projected orthographically
from a camera, the best scale (>= 0) and 2D translation in least squares, the best of the four
left/right label assignments of the drawing (arms and legs exchanged or not, as the matcher
tries); the residual is the sum of squared joint distances in the drawing's pixels (stature =
400 px). Rankings of the candidates, per trial:

``oracle``   the TRUE camera known: candidates ranked by their residual from that camera;
``bones``    the TRUE camera known, in bone space (:func:`bone_residuals`): the 15 drawn bones
             against the projected bones, one scale and each bone's own length factor in
             :data:`BONE_RANGE` of it (a fit blind to drawn proportions);
``ls``       the camera unknown: each candidate's best residual over the whole sphere
             (:func:`grid_residuals`: every frame on a ``--coarse`` degree azimuth x elevation
             grid, views from opposite sides one pair (the same fit with the image mirrored), the
             ``--refine`` best and the true frame on ``--step`` degrees over the coarse cell,
             then a quarter step), ranked by that: the least-squares (maximum likelihood under
             isotropic Gaussian joint error) estimator a matcher can at best implement here;
``bones-ls`` (``--bones-ls``, cases with drawn conventions) the camera unknown, the bone fit of
             the ``ls`` shortlist round each frame's ``ls`` camera
             (:func:`shortlist_bone_residuals`);
``mbr``      a minimum-Bayes-risk pick on the ``ls`` residuals: the posterior weight of a
             candidate ``exp(-(r - r_min) / (2 s2))`` (``s2`` = the level's mean residual of the
             TRUE frame / 29, its degrees of freedom: 32 coordinates less scale and translation;
             an oracle calibration on these trials), over the ``--pool`` best-fitting candidates;
             @1 = the candidate with the most posterior mass within 5 % of stature of it, @10 =
             a greedy top 10 that each time adds the candidate covering the most mass not yet
             covered.

For the ``harsh`` case each ranking is given twice: ``lib`` fits the library's own joints,
``drawn`` fits the library frames moved to the drawn conventions (:func:`_harsh.drawn_joints`:
head centre, collar at the shoulders, hips at the pelvis: the systematic part of the harsh
drawing, which a matcher could model; the bone lengths x U(0.7, 1.3) stay unmodelled except
by the bone fits). ``--temper`` adds MBR with ``s2`` scaled (its check on ``--split tune``).

A pose hit: a candidate within 5 % of stature of the true pose
(:func:`sketchanim.core.consensus.turned_distance`, the bench's criterion). Also per trial: how
many library frames are pose hits outside the true take (and outside every format of the true
CMU take), and, per case and level, how many frames fit the drawing better than the true frame
does (from the grid of ``ls``), and how many of those are not pose hits.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit, prange

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _harsh  # noqa: E402
import _heldout  # noqa: E402

from sketchanim.core import camera as _cam  # noqa: E402
from sketchanim.core.consensus import turned_distance  # noqa: E402
from sketchanim.storage import validation  # noqa: E402

QJ = np.array(validation.QUERY_JOINTS)
DOF = 2 * len(QJ) - 3  # the residual's degrees of freedom: 32 coordinates less scale and translation
ASSIGNMENTS = ((False, False), (True, False), (False, True), (True, True))  # (arms, legs) exchanged


# --------------------------------------------------------------------------- the fit


def moments(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centred query joints and their second moments.

    Parameters
    ----------
    poses : float array [F, 18, 3]
        Body-frame poses (stature 1).

    Returns
    -------
    pc : float64 [F, 16, 3]
        The query joints less their mean.
    m : float64 [F, 6]
        ``sum_j pc_j pc_j^T`` as xx, yy, zz, xy, xz, yz.
    """
    pc = np.asarray(poses, np.float64)[:, QJ]
    pc = pc - pc.mean(1, keepdims=True)
    x, y, z = pc[..., 0], pc[..., 1], pc[..., 2]
    m = np.stack([(x * x).sum(1), (y * y).sum(1), (z * z).sum(1), (x * y).sum(1), (x * z).sum(1),
                  (y * z).sum(1)], -1)
    return pc, m


def camera_table(az: np.ndarray, el: np.ndarray) -> np.ndarray:
    """Per camera ``float64 [C, 11]``: right x, z; up x, y, z; the coefficients of the projected
    second moment ``r^T M r + u^T M u`` on M's xx, yy, zz, xy, xz, yz."""
    r, u, _ = _cam.camera_axes(np.asarray(az, float), np.asarray(el, float))
    rx, rz, ux, uy, uz = r[:, 0], r[:, 2], u[:, 0], u[:, 1], u[:, 2]
    return np.stack([rx, rz, ux, uy, uz, rx * rx + ux * ux, uy * uy, rz * rz + uz * uz, 2 * ux * uy,
                     2 * (rx * rz + ux * uz), 2 * uy * uz], -1)


def sphere_grid(step_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Half of a uniform azimuth x elevation grid (radians): azimuth in [-pi, 0), elevation in
    [-90, 90] deg, ``step_deg`` apart. Camera (az + pi, -el) sees the image of (az, el) mirrored
    left-right, which :func:`_best_fit` scores alongside, so the pair covers the whole sphere."""
    n_az = round(180.0 / step_deg)
    n_el = round(180.0 / step_deg) + 1
    az = -np.pi + np.arange(n_az) * np.pi / n_az
    el = np.linspace(-np.pi / 2, np.pi / 2, n_el)
    a, e = np.meshgrid(az, el, indexing="ij")
    return a.ravel(), e.ravel()


@njit(parallel=True, fastmath=True, cache=True)
def _best_fit(m, a, b, cams, pair, ratio, best_cam):  # pragma: no cover - numba
    """For every frame f the largest ``max(cross, 0)^2 / |projected|^2`` over cameras and the four
    label assignments (the residual is ``|drawing|^2`` less it), and the camera giving it (index,
    + C for the mirrored partner). ``a``, ``b`` [F, 4, 3]: sum_j pc_j * drawing x_j / y_j per
    assignment; ``pair``: score the mirrored partner camera too."""
    nf, nc = m.shape[0], cams.shape[0]
    for f in prange(nf):
        best, bc = 0.0, -1
        mxx, myy, mzz, mxy, mxz, myz = m[f, 0], m[f, 1], m[f, 2], m[f, 3], m[f, 4], m[f, 5]
        for c in range(nc):
            rx, rz, ux, uy, uz = cams[c, 0], cams[c, 1], cams[c, 2], cams[c, 3], cams[c, 4]
            nrm = (cams[c, 5] * mxx + cams[c, 6] * myy + cams[c, 7] * mzz + cams[c, 8] * mxy
                   + cams[c, 9] * mxz + cams[c, 10] * myz)
            if nrm <= 1e-12:
                continue
            for k in range(4):
                ra = rx * a[f, k, 0] + rz * a[f, k, 2]
                ub = ux * b[f, k, 0] + uy * b[f, k, 1] + uz * b[f, k, 2]
                cr = ra - ub  # image y is down: y = -(p . up)
                if cr > 0.0:
                    v = cr * cr / nrm
                    if v > best:
                        best, bc = v, c
                if pair:
                    cr = -ra - ub  # the partner camera: right reversed, up the same
                    if cr > 0.0:
                        v = cr * cr / nrm
                        if v > best:
                            best, bc = v, c + nc
        ratio[f] = best
        best_cam[f] = bc


@njit(parallel=True, fastmath=True, cache=True)
def _local_fit(m, a, b, frames, az0, el0, offsets, ratio):  # pragma: no cover - numba
    """:func:`_best_fit` for the frames ``frames`` over the cameras (az0 + da, el0 + de) of each
    (``az0``, ``el0`` per frame; ``offsets`` [O, 2] radians), elevation clamped to +-90 deg; the
    mirrored partner is scored too. ``ratio`` (per frame of ``frames``) is raised where a camera
    does better, and ``az0`` / ``el0`` move to the best camera found."""
    half = 0.5 * math.pi
    for q in prange(frames.shape[0]):
        f = frames[q]
        best, baz, bel = ratio[q], az0[q], el0[q]
        mxx, myy, mzz, mxy, mxz, myz = m[f, 0], m[f, 1], m[f, 2], m[f, 3], m[f, 4], m[f, 5]
        for o in range(offsets.shape[0]):
            az = az0[q] + offsets[o, 0]
            el = min(max(el0[q] + offsets[o, 1], -half), half)
            ca, sa, ce, se = math.cos(az), math.sin(az), math.cos(el), math.sin(el)
            rx, rz, ux, uy, uz = ca, -sa, -sa * se, ce, -ca * se
            nrm = ((rx * rx + ux * ux) * mxx + uy * uy * myy + (rz * rz + uz * uz) * mzz + 2 * ux * uy * mxy
                   + 2 * (rx * rz + ux * uz) * mxz + 2 * uy * uz * myz)
            if nrm <= 1e-12:
                continue
            for k in range(4):
                ra = rx * a[f, k, 0] + rz * a[f, k, 2]
                ub = ux * b[f, k, 0] + uy * b[f, k, 1] + uz * b[f, k, 2]
                cr = ra - ub
                if cr > 0.0 and cr * cr / nrm > best:
                    best, baz, bel = cr * cr / nrm, az, el
                cr = -ra - ub
                if cr > 0.0 and cr * cr / nrm > best:
                    best, baz, bel = cr * cr / nrm, az + math.pi, -el
        ratio[q], az0[q], el0[q] = best, baz, bel


def _offsets(half_width_deg: float, step_deg: float) -> np.ndarray:
    """A square of (azimuth, elevation) offsets ``float64 [O, 2]`` radians, ``step_deg`` apart."""
    k = round(half_width_deg / step_deg)
    d = np.radians(np.arange(-k, k + 1) * step_deg)
    a, e = np.meshgrid(d, d, indexing="ij")
    return np.stack([a.ravel(), e.ravel()], -1)


def _projections(pc: np.ndarray, pose2d) -> tuple[np.ndarray, np.ndarray, float]:
    """``a``, ``b`` [F, 4, 3] (sum over joints of pc_j x drawing x_j / y_j, per label assignment)
    and ``|drawing|^2`` of the centred drawing's query joints."""
    d = np.stack([pose2d.swapped(sa, sl).points[QJ] for sa, sl in ASSIGNMENTS])  # [4, 16, 2]
    d = d - d.mean(1, keepdims=True)
    a = np.einsum("fjd,kj->fkd", pc, d[..., 0])
    b = np.einsum("fjd,kj->fkd", pc, d[..., 1])
    return a, b, float((d[0] ** 2).sum())


def residuals(pc: np.ndarray, m: np.ndarray, pose2d, cams: np.ndarray, pair: bool) -> np.ndarray:
    """Every frame's least-squares residual ``float64 [F]`` (drawing pixels squared) against the
    drawing ``pose2d`` (its query joints), best over ``cams`` (and their mirrored partners when
    ``pair``) and the four label assignments."""
    a, b, dd = _projections(pc, pose2d)
    ratio = np.empty(len(m))
    best_cam = np.empty(len(m), np.int64)
    _best_fit(m, a, b, cams, pair, ratio, best_cam)
    return dd - ratio


def grid_residuals(pc, m, pose2d, coarse: tuple, must: int, refine: int, fine_step: float, cameras: bool = False):
    """:func:`residuals` over the whole sphere, coarse to fine: every frame on the ``coarse``
    grid (``(az, el, step_deg)``: a :func:`sphere_grid` and its step), then the ``refine``
    best-fitting frames and frame ``must`` (the truth) on a ``fine_step`` grid over the coarse
    cell round their best coarse camera, then a polish at a quarter of ``fine_step`` round the
    best fine one. Frames not refined keep their coarse residual (an upper bound of their fine
    one). Returns the residuals ``float64 [F]``, and with ``cameras`` also the refined frames
    and their best cameras (az, el radians)."""
    caz, cel, cstep = coarse
    a, b, dd = _projections(pc, pose2d)
    ratio = np.empty(len(m))
    best_cam = np.empty(len(m), np.int64)
    _best_fit(m, a, b, camera_table(caz, cel), True, ratio, best_cam)
    frames = np.argpartition(-ratio, refine)[:refine]
    if must not in set(frames.tolist()):
        frames = np.append(frames, must)
    frames = frames.astype(np.int64)
    c = best_cam[frames]
    nc = len(caz)
    mirrored = c >= nc  # the partner camera of (az, el): (az + pi, -el)
    az = np.where(mirrored, caz[c % nc] + np.pi, caz[c % nc])
    el = np.where(mirrored, -cel[c % nc], cel[c % nc])
    r = ratio[frames].copy()
    _local_fit(m, a, b, frames, az, el, _offsets(cstep, fine_step), r)
    _local_fit(m, a, b, frames, az, el, _offsets(fine_step / 2, fine_step / 4), r)
    ratio[frames] = r
    return (dd - ratio, frames, az, el) if cameras else dd - ratio


#: The drawn bones (child, parent) as indices into the query joints.
BONES = np.array([[list(QJ).index(_harsh.CI[c]), list(QJ).index(_harsh.CI[p])] for c, p in _harsh.DRAWN_PARENT.items()])
BONE_RANGE = (0.6, 1.5)  # each bone's length factor allowed by :func:`bone_residuals`


def bone_residuals(pc: np.ndarray, pose2d, az: float, el: float, bounds=BONE_RANGE) -> np.ndarray:
    """Every frame's residual ``float64 [F]`` in bone space from the camera (az, el) radians: the
    drawing's 15 bones against the frame's projected bones, one global scale (least squares over
    the bones) and each bone's own length factor in ``bounds`` of it (a fit that lets every
    drawn bone be up to that much too long or short: the ``harsh`` case's lengths x U(0.7, 1.3)),
    the best of the four label assignments."""
    p = _cam.project(pc, az, el)  # [F, 16, 2]
    pb = p[:, BONES[:, 0]] - p[:, BONES[:, 1]]  # [F, 15, 2]
    d = np.stack([pose2d.swapped(sa, sl).points[QJ] for sa, sl in ASSIGNMENTS])
    vb = d[:, BONES[:, 0]] - d[:, BONES[:, 1]]  # [4, 15, 2]
    dot = np.einsum("fbd,kbd->fkb", pb, vb)  # [F, 4, 15]
    pp = (pb ** 2).sum(-1)[:, None, :]  # [F, 1, 15]
    vv = (vb ** 2).sum(-1)[None]  # [1, 4, 15]
    s = np.maximum(dot.sum(-1, keepdims=True), 0.0) / np.maximum(pp.sum(-1, keepdims=True), 1e-12)  # [F, 4, 1]
    sp = s * pp
    k = np.clip(dot / np.maximum(sp, 1e-12), *bounds)
    res = vv - 2 * s * k * dot + s * k * sp * k  # |v - s k p|^2
    return res.sum(-1).min(-1)


@njit(parallel=True, fastmath=True, cache=True)
def _local_bone_fit(pb, vb, frames, az0, el0, offsets, lo, hi, res):  # pragma: no cover - numba
    """:func:`bone_residuals` of the frames ``frames`` (their 3D bones ``pb`` [F, 15, 3]) against the
    drawing's bones ``vb`` [4, 15, 2] (per label assignment), best over the cameras
    (az0 + da, el0 + de) of each; ``res`` (per frame of ``frames``) is lowered where a camera does
    better, and ``az0`` / ``el0`` move to the best camera."""
    half = 0.5 * math.pi
    nb = pb.shape[1]
    for q in prange(frames.shape[0]):
        f = frames[q]
        best, baz, bel = res[q], az0[q], el0[q]
        px = np.empty(nb)
        py = np.empty(nb)
        for o in range(offsets.shape[0]):
            az = az0[q] + offsets[o, 0]
            el = min(max(el0[q] + offsets[o, 1], -half), half)
            ca, sa, ce, se = math.cos(az), math.sin(az), math.cos(el), math.sin(el)
            ppt = 0.0
            for j in range(nb):
                x, y, z = pb[f, j, 0], pb[f, j, 1], pb[f, j, 2]
                px[j] = ca * x - sa * z
                py[j] = -(-sa * se * x + ce * y - ca * se * z)
                ppt += px[j] * px[j] + py[j] * py[j]
            if ppt <= 1e-12:
                continue
            for k in range(4):
                dt = 0.0
                for j in range(nb):
                    dt += px[j] * vb[k, j, 0] + py[j] * vb[k, j, 1]
                sc = max(dt, 0.0) / ppt
                r = 0.0
                for j in range(nb):
                    pp = px[j] * px[j] + py[j] * py[j]
                    d = px[j] * vb[k, j, 0] + py[j] * vb[k, j, 1]
                    kk = lo
                    if sc * pp > 1e-12:
                        kk = min(max(d / (sc * pp), lo), hi)
                    ex = vb[k, j, 0] - sc * kk * px[j]
                    ey = vb[k, j, 1] - sc * kk * py[j]
                    r += ex * ex + ey * ey
                if r < best:
                    best, baz, bel = r, az, el
        res[q], az0[q], el0[q] = best, baz, bel


def shortlist_bone_residuals(pc: np.ndarray, pose2d, frames: np.ndarray, az: np.ndarray, el: np.ndarray,
                             bounds=BONE_RANGE) -> np.ndarray:
    """:func:`bone_residuals` with the camera unknown, for a shortlist: the frames ``frames`` (the
    best joint fits of :func:`grid_residuals`), each over a 1.5 deg grid of +-9 deg round its
    least-squares camera (az, el), then 0.5 deg round the best; every other frame ``inf``."""
    pb = pc[:, BONES[:, 0]] - pc[:, BONES[:, 1]]
    d = np.stack([pose2d.swapped(sa, sl).points[QJ] for sa, sl in ASSIGNMENTS])
    vb = d[:, BONES[:, 0]] - d[:, BONES[:, 1]]
    r = np.full(len(frames), np.inf)
    az, el = az.copy(), el.copy()
    _local_bone_fit(pb, vb, frames, az, el, _offsets(9.0, 1.5), bounds[0], bounds[1], r)
    _local_bone_fit(pb, vb, frames, az, el, _offsets(1.5, 0.5), bounds[0], bounds[1], r)
    out = np.full(len(pc), np.inf)
    out[frames] = r
    return out


# --------------------------------------------------------------------------- the rankings


def top_hits(res: np.ndarray, hit: np.ndarray) -> tuple[float, float]:
    """Pose hit@1, @10 of the ranking by ``res`` (lowest first)."""
    top = np.argpartition(res, 10)[:10]
    top = top[np.argsort(res[top])]
    return float(hit[top[0]]), float(hit[top].any())


def near_matrix(poses: np.ndarray) -> np.ndarray:
    """``float64 [K, K]``: 1 where two poses ``[K, 18, 3]`` lie within 5 % of stature of each
    other (:func:`turned_distance`), else 0."""
    return (turned_distance(poses[:, None], poses[None, :]) <= validation.POSE_RADIUS).astype(np.float64)


def mbr(res: np.ndarray, hit: np.ndarray, near: np.ndarray, s2: float) -> tuple[float, float, float, float]:
    """The minimum-Bayes-risk picks among a pool of candidates: residuals ``res`` [K] (the
    best-fitting K), their pose hits ``hit`` [K] and :func:`near_matrix` ``near``, noise variance ``s2``
    (pixels^2 per coordinate). Returns pose hit@1 of the candidate with the most posterior mass
    within 5 % of stature, pose hit@10 of the greedy top 10 that covers the most mass, and the
    posterior's own probability of each (the mass within 5 % of the pick, of the ten picks: the
    Bayes hit rate if the posterior were right)."""
    w = np.exp(-(res - res.min()) / (2 * s2))
    mass = near @ w
    h1 = float(hit[int(np.argmax(mass))])
    covered = np.zeros(len(res))
    picks: list[int] = []
    for _ in range(validation.TOP_K):
        gain = near @ (w * (1.0 - covered))
        gain[picks] = -1.0
        k = int(np.argmax(gain))
        picks.append(k)
        covered = np.maximum(covered, near[k])
    return h1, float(hit[picks].any()), float(mass.max() / w.sum()), float(covered @ w / w.sum())


# --------------------------------------------------------------------------- the run


def run(args) -> dict:
    from sketchanim.storage.library import Library

    db = args.db or _heldout.default_path(_harsh.OUT, args.fps, 0)
    if not db.exists():
        print(f"building {db} ...", flush=True)
        _heldout.build_heldout(db, _heldout.mocap_root(), args.fps)
    lib = Library(db)
    trials = _heldout.Trials(lib, args.n, args.seed, args.split)
    clips = trials.real
    poses = np.concatenate([trials.body[c.id] for c in clips]).astype(np.float64)
    clip_of = np.concatenate([np.full(len(trials.body[c.id]), c.id) for c in clips])
    start = dict(zip([c.id for c in clips], np.cumsum([0] + [len(trials.body[c.id]) for c in clips[:-1]])))
    twin_of = np.array([hash(trials.twin[int(c)]) for c in clip_of])
    models = {"lib": moments(poses)}
    if any(_harsh.CASES[c][0] for c in args.cases):
        drawn = np.stack([_harsh.drawn_joints(p, args.head_shift, "hcp") for p in poses])
        models["drawn"] = moments(drawn)
    az, el = sphere_grid(args.coarse)
    print(f"library {db.name}: {len(clips)} takes, {len(poses):,} frames; {len(trials.trials)} trials per level, "
          f"seed {args.seed}, split {args.split}; cameras: every frame on a {args.coarse:g} deg grid "
          f"({2 * len(az):,} cameras), the {args.refine} best and the truth on {args.step:g} deg over the "
          f"coarse cell, then {args.step / 4:g} deg", flush=True)
    t0 = time.perf_counter()
    rec: dict = {}
    dens = []
    for i, (cid, f, taz, tel) in enumerate(trials.trials):
        true_pose = trials.pose(cid, f)
        ti = int(start[cid] + f)
        hit = turned_distance(poses, true_pose) <= validation.POSE_RADIUS
        other_clip = hit & (clip_of != cid)
        other_take = hit & (twin_of != twin_of[ti])
        dens.append((hit.sum(), other_clip.sum(), other_take.sum()))
        true_cam = camera_table([taz], [tel])
        for case in args.cases:
            conv = _harsh.CASES[case][0]
            for level in args.levels:
                pose2d = _harsh.drawing(case, true_pose, taz, tel, level, args.seed, i, args.head_shift,
                                        args.length_error)
                for name, (pc, m) in models.items():
                    if name == "drawn" and not conv:
                        continue
                    r_or = residuals(pc, m, pose2d, true_cam, False)
                    r_bo = bone_residuals(pc, pose2d, taz, tel)
                    r_ls, fr, faz, fel = grid_residuals(pc, m, pose2d, (az, el, args.coarse), ti, args.refine,
                                                        args.step, cameras=True)
                    bl = (top_hits(shortlist_bone_residuals(pc, pose2d, fr, faz, fel), hit)
                          if args.bones_ls and conv else (math.nan, math.nan))
                    better = r_ls < r_ls[ti]
                    keep = np.argpartition(r_ls, args.pool)[:args.pool]  # the MBR pool: the best fits
                    rec.setdefault((case, level, name), []).append({
                        "oracle": top_hits(r_or, hit), "bones": top_hits(r_bo, hit), "bones_ls": bl, "ls": top_hits(r_ls, hit), "r_true": float(r_ls[ti]),
                        "better": int(better.sum()), "better_miss": int((better & ~hit).sum()),
                        "res": r_ls[keep], "idx": keep, "hit": hit[keep]})
        if i % 10 == 9:
            el_s = time.perf_counter() - t0
            print(f"  {i + 1}/{len(trials.trials)} trials, {el_s:.0f} s "
                  f"(about {el_s / (i + 1) * (len(trials.trials) - i - 1):.0f} s left)", flush=True)
    # second pass: the MBR picks with the level's calibrated noise
    out = {}
    for key, rows in rec.items():
        case, level, name = key
        # the noise of the level: the true frame's mean residual over its degrees of freedom
        # (an oracle calibration on these trials), at least that of a 0.5 % disc
        s2 = max(np.mean([r["r_true"] for r in rows]) / DOF, (0.005 * validation.CANVAS_HEIGHT) ** 2 / 4)
        nears = [near_matrix(poses[r["idx"]]) for r in rows]
        mb = np.array([mbr(r["res"], r["hit"], nr, s2) for r, nr in zip(rows, nears)])
        out[key] = {
            "oracle": np.array([r["oracle"] for r in rows]), "bones": np.array([r["bones"] for r in rows]),
            "bones_ls": np.array([r["bones_ls"] for r in rows]),
            "ls": np.array([r["ls"] for r in rows]), "mbr": mb[:, :2], "expected": mb[:, 2:],
            "better": np.array([r["better"] for r in rows]), "better_miss": np.array([r["better_miss"] for r in rows]),
            "s2": s2, "tail_w": np.array([_tail_weight(r["res"], s2) for r in rows]),
            "tempered": {t: np.array([mbr(r["res"], r["hit"], nr, s2 * t)[:2] for r, nr in zip(rows, nears)])
                      for t in args.temper}}
    print(f"\n{len(trials.trials)} trials per level, {time.perf_counter() - t0:.0f} s", flush=True)
    return {"res": out, "dens": np.array(dens), "n": len(trials.trials)}


def _tail_weight(res: np.ndarray, s2: float) -> float:
    """The posterior weight of the pool's worst candidate relative to its best (how much the pool
    cut off: near 0 means the pool holds the posterior)."""
    return float(np.exp(-(res.max() - res.min()) / (2 * s2)))


def _ci(h: np.ndarray) -> str:
    k, n = int(h.sum()), len(h)
    lo, hi = _harsh.wilson(k, n)
    return f"{k / max(n, 1):.3f} [{lo:.2f}, {hi:.2f}]"


def report(out: dict, args) -> str:
    res, dens, n = out["res"], out["dens"], out["n"]
    lines = [("| case | model | error | oracle cam @1 | oracle cam @10 | oracle cam, bones @1 | @10 | LS @1 | LS @10 "
             "| LS shortlist, bones @1 | @10 "
             "| MBR @1 | MBR @10 | posterior's own @1 / @10 | goal @1 / @10 |"),
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    for (case, level, name), r in res.items():
        g = _harsh.GOALS.get(round(level, 4), (None, None)) if _harsh.CASES[case][0] == "hcp" else (None, None)
        lines.append(f"| {case} | {name} | {level * 100:.0f} % | " + " | ".join(
            _ci(r[k][:, j]) if not np.isnan(r[k]).any() else "-"
            for k in ("oracle", "bones", "ls", "bones_ls", "mbr") for j in (0, 1))
            + f" | {r['expected'][:, 0].mean():.3f} / {r['expected'][:, 1].mean():.3f} | {fmt(g[0])} / {fmt(g[1])} |")
    lines += ["", ("Frames fitting the drawing better than the true frame (LS, camera grid): median [90th "
              "percentile] of all / of the non-hits; trials with any non-hit fitting better; the noise s2 "
              "(px^2 per coordinate) of MBR; the pool's last posterior weight (median):"), "",
              "| case | model | error | better | better non-hits | trials with a non-hit better | s2 | pool tail |",
              "|---|---|---|---|---|---|---|---|"]
    for (case, level, name), r in res.items():
        b, bm = r["better"], r["better_miss"]
        lines.append(f"| {case} | {name} | {level * 100:.0f} % | {np.median(b):.0f} [{np.percentile(b, 90):.0f}] "
                     f"| {np.median(bm):.0f} [{np.percentile(bm, 90):.0f}] | {_ci(bm > 0)} | {r['s2']:.1f} "
                     f"| {np.median(r['tail_w']):.1e} |")
    if args.temper:
        lines += ["", "MBR with the noise s2 scaled (x factor), pose hit@1 / @10:", "",
                  "| case | model | error | " + " | ".join(f"x {t:g}" for t in args.temper) + " |",
                  "|---|---|---|" + "---|" * len(args.temper)]
        for (case, level, name), r in res.items():
            lines.append(f"| {case} | {name} | {level * 100:.0f} % | " + " | ".join(
                f"{r['tempered'][t][:, 0].mean():.3f} / {r['tempered'][t][:, 1].mean():.3f}" for t in args.temper) + " |")
    tot, oc, ot = dens[:, 0], dens[:, 1], dens[:, 2]
    lines += ["", (f"Library density over the {n} true poses: pose-hit frames (within 5 % of stature) median "
              f"{np.median(tot):.0f} [10th {np.percentile(tot, 10):.0f}, 90th {np.percentile(tot, 90):.0f}]; "
              f"trials with a pose hit in another clip {_ci(oc > 0)} (median {np.median(oc):.0f} frames), "
              f"in another CMU take (any format) {_ci(ot > 0)} (median {np.median(ot):.0f} frames).")]
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="ceiling.py", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=150, help="trials per level (default 150)")
    ap.add_argument("--jitter", default="0,2,5,10,15", help="drawing errors, percent of stature")
    ap.add_argument("--cases", default="exact,harsh", help=f"comma-separated, of {', '.join(_harsh.CASES)} "
                    "(pen cases are not supported)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--split", choices=("all", "tune", "test"), default="test")
    ap.add_argument("--fps", type=float, default=_heldout.DEFAULT_FPS)
    ap.add_argument("--db", type=Path, default=None, help="default bench/out/harsh-<fps>fps.sqlite")
    ap.add_argument("--head-shift", type=float, default=_harsh.HEAD_SHIFT)
    ap.add_argument("--length-error", type=float, default=_harsh.LENGTH_ERROR)
    ap.add_argument("--coarse", type=float, default=9.0, help="coarse camera grid step, degrees (default 9)")
    ap.add_argument("--step", type=float, default=3.0, help="fine camera grid step, degrees (default 3)")
    ap.add_argument("--refine", type=int, default=3000, help="frames refined on the fine grid (default 3000)")
    ap.add_argument("--bones-ls", action="store_true",
                    help="cases with drawn conventions: also the bone fit of the LS shortlist (camera unknown)")
    ap.add_argument("--temper", default="", help="also MBR with s2 x each of these factors (e.g. 0.25,0.5,2,4)")
    ap.add_argument("--pool", type=int, default=300, help="candidates of the MBR picks (default 300)")
    return ap


def main(argv=None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    args.cases = [c for c in args.cases.split(",") if c]
    bad = [c for c in args.cases if c not in _harsh.CASES or _harsh.CASES[c][2]]
    if bad:
        ap.error(f"--cases: not supported here: {', '.join(bad)}")
    try:
        args.levels = [float(j) / 100 for j in args.jitter.split(",")]
    except ValueError as exc:
        ap.error(f"--jitter: {exc}")
    try:
        args.temper = [float(t) for t in args.temper.split(",") if t]
    except ValueError as exc:
        ap.error(f"--temper: {exc}")
    if not (0.5 <= args.step <= args.coarse <= 30):
        ap.error("--step, --coarse: 0.5 <= step <= coarse <= 30 degrees")
    out = run(args)
    print("\n" + report(out, args))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
