"""How well a candidate's 3D pose, seen from its estimated camera, lands on the sketched joints.

The matcher's score compares bone *directions* (Eq. 1), which ignores drawn lengths: right for
proportions nobody draws exactly, but with noisy joints many different poses reach nearly the
same angle error (at 5 % joint jitter the first two results differ by 0.003 of S_p in the
median). The drawn joint *positions* still tell them apart: project the candidate with its
camera, fit scale and translation to the sketch in least squares (orthographic, no roll: the
camera's rotation is already the matcher's), and measure the mean joint distance that remains,
in units of the figure's size. :func:`rerank_scores` subtracts ``beta`` times that residual
from S_p; the matcher's candidates are then reordered by it.

Left/right: each of the four arm/leg label assignments is tried, the smallest residual kept
(the sketch's labels are unknown, as in the matcher).

What a drawing carries (:func:`residuals`' keywords; their defaults are the module settings
below, which a bench may set for a whole ``Library.query``): a person draws the head at the
centre of the head circle, the collar where the arms leave the trunk and the legs from the
pelvis (:mod:`.joint_conventions`); with :data:`CONVENTIONS` each of those joints is compared
either way, the nearer kept (``choice="joint"``; ``"candidate"`` and ``"drawing"`` try all 8
combinations, measured within 0.3 points of it and 4-5x slower). Also measured on the tune split of
``bench/robustness.py --harsh`` and left off by default (bench/README.md, "Scoring what a drawing
carries"): robust per-joint losses (:mod:`.robust_loss`: Cauchy, truncated, reweighted fits), the
drawn-length foreshortening term (:mod:`.foreshortening`) and the bone-vector term (``bones``:
+0.9 points of pose hit@1 on tune, but it flips a near tie between the two engines' cameras in
tests/storage/test_reference_engine.py).

Measured with ``bench/robustness.py --recommended`` (beta 1 over the 40 best matches, all
refined on full-rate frames; cmu-iclone takes imported into a library, queried through
Library.query; 300 held-out queries per level, seeds 1 and 2): pose hit@1 at 5 % joint jitter
0.630 / 0.697 -> 0.807 / 0.847, at 2 % 0.957 / 0.940 -> 0.987 / 0.983, at 0 % 0.990 / 0.970 ->
1.000 / 0.987; pose hit@10 at 5 % 0.963 / 0.957 -> 0.980 / 0.980. It does not only fit the
jitter model: with every drawn bone's length off by up to 20 % it still helps (5 %: 0.633 ->
0.830; off by up to 40 %, beta 1 over 20 results: 0.627 -> 0.763), and on reconstructed
synthetic pen sketches (core.sketchgen + core.sketch) pose hit@1 rose 0.927 -> 0.963.
beta was chosen on a disjoint tuning split (0.5: 0.81, 1: 0.85, 2: 0.84 at 5 %).

Pure numpy; the caller passes the sketch, the candidates' body-frame poses and cameras.
"""

from __future__ import annotations

import numpy as np

from . import foreshortening as _fs
from . import joint_conventions as _jc
from . import robust_loss as _rl
from .camera import camera_axes
from .skeleton import CANONICAL_INDEX

DEFAULT_BETA = 1.0
"""Weight of the joint residual (units of figure size) against S_p, chosen on a tuning split."""

# What a drawing carries (bench/README.md, "Scoring what a drawing carries"): the defaults of
# residuals(), module settings so that a bench can set them for a whole Library.query.
CONVENTIONS = True
"""Compare each drawing also with the joints where a person draws them (:mod:`.joint_conventions`)."""
HEAD_SHIFT = _jc.HEAD_SHIFT
"""Stature from the head joint to the drawn head centre."""
CONVENTION_CHOICE = "joint"
"""How the conventions are chosen (:func:`residuals`' ``choice``)."""
LOSS = "mean"
"""Per-joint loss (:func:`.robust_loss.rho`)."""
LOSS_SCALE = 0.1
"""Scale of :data:`LOSS`, fraction of the figure's size."""
FIT_ITERS = 0
"""Reweighted least-squares steps of the scale and translation fit."""
FORESHORTENING = 0.0
"""Weight of the drawn-length term (:mod:`.foreshortening`); 0: off."""
FORESHORTENING_TOL = _fs.TOL
"""Free difference of the drawn and predicted |cos| of a bone's out-of-picture angle."""
BONES = 0.5
"""Weight of the bone-vector term of :func:`residuals` (0: off): each drawn bone vector against
the candidate's, so a bone drawn too long costs once and not at every joint below it (chosen on
the tune split, bench/README.md "Scoring what a drawing carries")."""
CAMERA_REFIT = True
"""Under a loose drawing (1 - best fit score >= :data:`sketchanim.core.expected_hits.GATE`) the
search refits each pooled hit's camera to the drawn joints (:mod:`.camera_refit`); its stated
camera and fit score are then the refitted ones."""

FIT_JOINTS: tuple[str, ...] = (
    "pelvis", "collar", "neck", "head", "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow",
    "r_hand", "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot")
"""Joints compared (a sketch's own joints; the spine joints are interpolated by Pose2D)."""
_FIT = np.array([CANONICAL_INDEX[n] for n in FIT_JOINTS], np.int64)
FIT_INDEX = _FIT
"""Canonical indices of :data:`FIT_JOINTS` (a fit needs three or more of them drawn)."""


def _assignments() -> np.ndarray:
    """[4, 18] joint permutations: none, arms, legs, both swapped."""
    out = []
    for arms in (False, True):
        for legs in (False, True):
            p = np.arange(len(CANONICAL_INDEX))
            for names, on in ((("shoulder", "elbow", "hand"), arms), (("hip", "knee", "foot"), legs)):
                if on:
                    for n in names:
                        a, b = CANONICAL_INDEX["l_" + n], CANONICAL_INDEX["r_" + n]
                        p[a], p[b] = b, a
            out.append(p)
    return np.array(out)


_PERMS = _assignments()
# the bones of the bone term: a stick figure's (the foreshortening bones) and the two hip bones
_BONE_FROM = np.concatenate([_fs.BONE_FROM, [CANONICAL_INDEX["pelvis"]] * 2])
_BONE_TO = np.concatenate([_fs.BONE_TO, [CANONICAL_INDEX["l_hip"], CANONICAL_INDEX["r_hip"]]])


def _setting(value, default):
    return default if value is None else value


def residuals(points: np.ndarray, present: np.ndarray, poses: np.ndarray, azimuth, elevation,
              lr_known: bool = False, *, conventions: bool | None = None, head_shift: float | None = None,
              choice: str | None = None, loss: str | None = None, loss_scale: float | None = None,
              fit_iters: int | None = None, foreshortening: float | None = None,
              foreshortening_tol: float | None = None, bones: float | None = None) -> np.ndarray:
    """Joint residual of every candidate after the best scale and translation.

    Parameters
    ----------
    points : float array [18, 2]
        Sketched joints (image pixels, y down).
    present : bool array [18]
        Which joints were drawn (only drawn joints of :data:`FIT_JOINTS` count).
    poses : float array [K, 18, 3]
        Candidates' body-frame poses (stature 1).
    azimuth, elevation : float arrays [K]
        Each candidate's estimated camera, radians (:func:`sketchanim.core.camera.project`'s
        convention).
    lr_known : bool
        The sketch's left/right labels are known (``Pose2D.lr_known``): no swapped assignment.
    conventions : bool, optional
        Also compare the drawing with the candidate's joints where a person draws them
        (:mod:`sketchanim.core.joint_conventions`: head centre, collar between the shoulders,
        hips at the pelvis; each group either way, the 8 combinations) and keep the best
        (default :data:`CONVENTIONS`).
    head_shift : float, optional
        Stature from the head joint to the drawn head centre (default :data:`HEAD_SHIFT`).
    choice : {"joint", "candidate", "drawing"}, optional
        ``joint``: every joint of every candidate (and assignment) where it lands nearer under
        the fit of the library's joints, then fitted again; ``candidate``: every candidate its
        own best of the 8 combinations; ``drawing``: one combination for the drawing, the one
        under which the best candidate fits best (default :data:`CONVENTION_CHOICE`). The
        foreshortening term of ``joint`` uses the drawn positions.
    loss, loss_scale : optional
        The per-joint loss of :func:`sketchanim.core.robust_loss.rho` and its scale (fraction of
        the figure's size); defaults :data:`LOSS`, :data:`LOSS_SCALE`.
    fit_iters : int, optional
        Reweighted least-squares steps of the scale and translation fit with the loss's weights
        (default :data:`FIT_ITERS`; 0: plain least squares).
    foreshortening, foreshortening_tol : float, optional
        Weight and tolerance of :func:`sketchanim.core.foreshortening.length_mismatch` added to
        the residual (defaults :data:`FORESHORTENING`, :data:`FORESHORTENING_TOL`; 0: off).
    bones : float, optional
        Weight of the bone term added to the residual: the mean loss of the distances between
        every drawn bone vector (:data:`sketchanim.core.foreshortening.BONES` and the hip bones)
        and the candidate's, fitted with the same scale. A bone drawn too long moves the joints
        below it too; its own vector carries the error once (default :data:`BONES`; 0: off).

    Returns
    -------
    float array [K]
        Mean loss of the distances between the sketched and the fitted projected joints, as a
        fraction of the figure's size (the larger side of the bounding box of the drawn fit
        joints), plus the foreshortening term; the best of the four left/right assignments (and
        of the convention combinations). ``inf`` for all when fewer than three fit joints are
        drawn.
    """
    conventions = bool(_setting(conventions, CONVENTIONS))
    head_shift = float(_setting(head_shift, HEAD_SHIFT))
    choice = _setting(choice, CONVENTION_CHOICE)
    loss = _setting(loss, LOSS)
    loss_scale = float(_setting(loss_scale, LOSS_SCALE))
    fit_iters = int(_setting(fit_iters, FIT_ITERS))
    fs_w = float(_setting(foreshortening, FORESHORTENING))
    fs_tol = float(_setting(foreshortening_tol, FORESHORTENING_TOL))
    bone_w = float(_setting(bones, BONES))
    if choice not in ("candidate", "drawing", "joint"):
        raise ValueError(f"choice must be 'candidate', 'drawing' or 'joint', got {choice!r}")
    _rl.rho(np.zeros(1), loss, loss_scale)  # checks the loss and its scale
    pts = np.asarray(points, np.float64)
    present = np.asarray(present, bool)
    poses = np.asarray(poses, np.float64)
    az = np.atleast_1d(np.asarray(azimuth, np.float64))
    el = np.atleast_1d(np.asarray(elevation, np.float64))
    k = len(poses)
    if poses.ndim != 3 or poses.shape[1:] != (len(CANONICAL_INDEX), 3) or az.shape != (k,) or el.shape != (k,):
        raise ValueError(f"poses [K, 18, 3] and cameras [K] expected, got {poses.shape}, {az.shape}, {el.shape}")
    use = _FIT[present[_FIT]]
    if len(use) < 3 or k == 0:
        return np.full(k, np.inf)
    q = pts[use]
    size = float(np.max(q.max(0) - q.min(0)))
    if not size > 0:
        return np.full(k, np.inf)
    right, up, _ = camera_axes(az, el)  # [K, 3] each
    axes = np.stack([np.asarray(right).reshape(k, 3), -np.asarray(up).reshape(k, 3)], -1)  # [K, 3, 2]
    perms = _PERMS[:1] if lr_known else _PERMS
    x3 = poses[None]  # [C, K, 18, 3]
    p2 = np.matmul(poses, axes)[None]  # [C, K, 18, 2]: projection is linear, so project first
    per_joint = conventions and choice == "joint"
    if conventions:
        alt = _jc.drawn_alternatives(poses, head_shift)
        a2 = np.matmul(alt, axes)[None]
        if not per_joint:
            combo = _jc.COMBINATIONS[:, None, :, None]  # [C, 1, 18, 1]
            p2 = np.where(combo, a2, p2)
            if fs_w > 0:
                x3 = np.where(combo, alt[None], x3)
    qx, qy = q[:, 0], q[:, 1]
    px, py = _split(p2, perms, use)
    s, d, cx, cy, ux, uy = _fit(px, py, qx, qy, size, fit_iters, loss, loss_scale)
    if per_joint:
        # every candidate's joints either way, whichever lands nearer under the library joints'
        # fit; then the fit again on the chosen ones
        ax, ay = _split(a2, perms, use)
        sx = s[..., None]
        da = np.sqrt((sx * (ax - (px - cx)) - ux) ** 2 + (sx * (ay - (py - cy)) - uy) ** 2) / size
        take = da < d
        px, py = np.where(take, ax, px), np.where(take, ay, py)
        s, d, cx, cy, ux, uy = _fit(px, py, qx, qy, size, fit_iters, loss, loss_scale)
        if fs_w > 0:
            x3 = alt[None]  # the foreshortening of the drawn positions
    sx = s[..., None]
    r = _rl.rho(d, loss, loss_scale).mean(-1)
    if bone_w > 0:
        at = {int(j): i for i, j in enumerate(use)}
        pairs = [(at[a], at[b]) for a, b in zip(_BONE_FROM.tolist(), _BONE_TO.tolist()) if a in at and b in at]
        if pairs:
            i0, i1 = np.array(pairs).T
            # the translation cancels in a bone vector: only the scale is fitted
            ex = sx * (px[..., i1] - px[..., i0]) - (qx[i1] - qx[i0])
            ey = sx * (py[..., i1] - py[..., i0]) - (qy[i1] - qy[i0])
            r = r + bone_w * _rl.rho(np.sqrt(ex * ex + ey * ey) / size, loss, loss_scale).mean(-1)
    if fs_w > 0:
        r = r + fs_w * _foreshortening(pts, present, x3, axes, perms, s, fs_tol)
    r = r.min(0)  # [C, K]: the best left/right assignment
    if len(r) == 1:
        return r[0]
    if choice == "drawing":
        return r[int(np.argmin(r.min(1)))]
    return r.min(0)


def _split(p2, perms, use):
    """Image x and y ``[A, C, K, m]`` (contiguous: reductions over the joints run along the last
    axis) of projected joints ``p2 [C, K, 18, 2]``, candidate joint ``perm[j]`` in the place of
    sketched joint ``j`` for every assignment ``perm`` of ``perms``."""
    sel = p2[:, :, perms[:, use]]  # [C, K, A, m, 2]
    return (np.ascontiguousarray(sel[..., 0].transpose(2, 0, 1, 3)),
            np.ascontiguousarray(sel[..., 1].transpose(2, 0, 1, 3)))


def _fit(px, py, qx, qy, size, fit_iters, loss, loss_scale):
    """Scale and translation of projected joints ``px, py [..., m]`` onto the sketch ``qx, qy [m]``
    (least squares, then ``fit_iters`` steps reweighted by the loss); returns the scale [...],
    the distances [..., m] (fraction of ``size``) and the centred coordinates ``cx, cy`` (joints)
    and ``ux, uy`` (sketch)."""
    w = None
    for it in range(fit_iters + 1):
        if w is None:
            cx, cy = px - px.mean(-1, keepdims=True), py - py.mean(-1, keepdims=True)
            ux, uy = qx - qx.mean(), qy - qy.mean()
            den, num = (cx * cx + cy * cy).sum(-1), (cx * ux + cy * uy).sum(-1)
        else:
            ws = w.sum(-1, keepdims=True)
            cx, cy = px - (w * px).sum(-1, keepdims=True) / ws, py - (w * py).sum(-1, keepdims=True) / ws
            ux, uy = qx - (w * qx).sum(-1, keepdims=True) / ws, qy - (w * qy).sum(-1, keepdims=True) / ws
            den, num = (w * (cx * cx + cy * cy)).sum(-1), (w * (cx * ux + cy * uy)).sum(-1)
        s = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        sx = s[..., None]
        d = np.sqrt((sx * cx - ux) ** 2 + (sx * cy - uy) ** 2) / size
        if it < fit_iters:
            w = _rl.irls_weight(d, loss, loss_scale)
    return s, d, cx, cy, ux, uy


def _foreshortening(pts, present, x3, axes, perms, scale, tol):
    """:func:`sketchanim.core.foreshortening.length_mismatch` of every assignment, combination
    and candidate ``[A, C, K]`` (``scale`` [A, C, K] pixels per stature)."""
    bf, bt = _fs.BONE_FROM, _fs.BONE_TO
    valid = present[bf] & present[bt]
    drawn = np.where(valid, np.linalg.norm(np.where(valid[:, None], pts[bt] - pts[bf], 0.0), axis=-1), 0.0)
    b3 = (x3[:, :, perms[:, bt]] - x3[:, :, perms[:, bf]]).transpose(2, 0, 1, 3, 4)  # [A, C, K, B, 3]
    proj = np.linalg.norm(np.matmul(b3, axes), axis=-1)
    return _fs.length_mismatch(drawn, np.abs(scale), proj, np.linalg.norm(b3, axis=-1), valid, tol)


def rerank_scores(scores: np.ndarray, residual: np.ndarray, beta: float = DEFAULT_BETA) -> np.ndarray:
    """``scores - beta * residual`` (non-finite residuals rank last)."""
    if beta < 0:
        raise ValueError(f"beta must be >= 0, got {beta}")
    r = np.asarray(residual, np.float64)
    return np.asarray(scores, np.float64) - beta * np.where(np.isfinite(r), r, 1e3)


def rank(points: np.ndarray, present: np.ndarray, scores: np.ndarray, poses: np.ndarray, azimuth, elevation,
         k: int, *, beta: float = DEFAULT_BETA, lr_known: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Reorder matches by ``S_p - beta * residual``: what a caller of the matcher applies.

    Parameters
    ----------
    points, present : the sketch (:class:`~sketchanim.core.pose2d.Pose2D` ``.points`` / ``.present``).
    scores : float array [K]
        The matches' S_p.
    poses : float array [K, 18, 3]
        Their body-frame poses (the matched frames).
    azimuth, elevation : float arrays [K]
        Their cameras, radians.
    k : int
        Results wanted.
    beta, lr_known : see :func:`rerank_scores` and :func:`residuals`.

    Returns
    -------
    order : int array [min(k, K)]
        Positions into the matches, best first (ties keep the given order).
    score : float array [min(k, K)]
        Their combined scores, clipped to [0, 1], non-increasing.
    """
    s = np.asarray(scores, np.float64)
    if len(s) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    r = residuals(points, present, poses, azimuth, elevation, lr_known)
    c = rerank_scores(s, r, beta)
    order = np.lexsort((np.arange(len(c)), -c))[: max(0, int(k))]
    return order.astype(np.int64), np.clip(c[order], 0.0, 1.0)
