"""The camera of a pooled hit refitted to the drawn joints, for a loose drawing.

A pooled hit's camera is the one that maximises its bone-angle score S_p; its joint-fit score
``S_p - beta * residual`` (:mod:`.joint_fit`) is taken there. Under a loose drawing the
angle-optimal camera is a few degrees off the one at which the frame's joints land best, so the
residual, the fit score and the expected-hit posterior (:mod:`.expected_hits`) judge the frame
at the wrong view. :func:`refit` moves every hit's camera, in azimuth and elevation, to a local
maximum of an objective (the fit score itself by default, :data:`OBJECTIVE`): a few separable
Newton steps on finite differences over shrinking steps (:data:`STEPS`), vectorised over hits: each
evaluates a centre and its four neighbours in one call and moves the centre to their Newton point.
The fit score includes the camera's elevation prior (:func:`.match.types.elevation_prior`, part of
S_p) and the best of the left/right label assignments (both :func:`.joint_fit.residuals` and the
angle error try them). The result is the best camera evaluated, the start camera included, so no
hit's objective falls.

Measured on the recorded tune pools of ``bench/robustness.py --harsh`` (``bench/joint_scoring.py
evaluate``, 4,800 trials; bench/README.md, "A loose drawing's pooled hits judged at the camera where
their joints land best"): pose hit@1 0.736 -> 0.751, hit@10 0.889 ->
0.899; the residual as objective, both cameras or more hits were equal within 0.15 points at up to 4x
the cost, a first step under 6 deg lost. About 4-5 ms CPU for a loose drawing's 40 hits.

Pure numpy; the numpy reference of the angle error (:func:`.match.reference.errors_reference`)
gives S_p, so a stated fit is what the frame scores at its stated camera.
"""

from __future__ import annotations

import math

import numpy as np

from . import joint_fit as _jf
from .match.reference import errors_reference
from .match.types import Query, bone_vectors, elevation_prior

OBJECTIVE = "fit"
"""What the refit maximises: ``"fit"`` the fit score ``S_p - beta * residual``; ``"resid"`` minus
the joint residual and the elevation prior (the stated fit is then taken at that camera, and may
fall)."""
STEPS = (8.0, 4.0, 2.0)
"""Finite-difference steps of the Newton iterations, degrees (one iteration each)."""
TOP = 40
"""Hits refitted: the best by fit score (as many as the expected-hit pool)."""
CAMERAS = 1
"""Cameras refitted per hit: 2, both (fine pass, fitted) and the better kept; 1, the chosen one."""


def fit_scores(points, present, poses, az, el, lr_known, q: Query, beta: float = _jf.DEFAULT_BETA):
    """Joint-fit score of poses at cameras, and its parts.

    Parameters
    ----------
    points, present : float array [18, 2], bool array [18]
        The drawing (:class:`~sketchanim.core.pose2d.Pose2D`).
    poses : float array [K, 18, 3]
        Body-frame poses.
    az, el : float arrays [K]
        Cameras, radians.
    lr_known : bool
    q : Query
        The prepared query of the drawing (its bone directions and weights give S_p).
    beta : float

    Returns
    -------
    fit, sp, resid : float arrays [K]
        ``clip(S_p - beta * resid, 0, 1)``, S_p (angle score with the elevation prior) and the joint
        residual (:func:`sketchanim.core.joint_fit.residuals`, fraction of the figure's size).
    swap : int array [K]
        The angle error's best left/right assignment.
    """
    az = np.asarray(az, np.float64)
    el = np.asarray(el, np.float64)
    raw, swap = errors_reference(bone_vectors(np.asarray(poses, np.float64)), q, az, el)
    sp = 1.0 - (raw / (math.pi * float(q.weight_sum)) + elevation_prior(el))
    resid = _jf.residuals(points, present, poses, az, el, bool(lr_known))
    return np.clip(_jf.rerank_scores(sp, resid, beta), 0.0, 1.0), sp, resid, swap


def _objective(fit, sp, resid, el, objective):
    if objective == "fit":
        return fit
    return -np.where(np.isfinite(resid), resid, 1e3) - elevation_prior(el)


def refit(points, present, poses, az, el, lr_known, q: Query, beta: float = _jf.DEFAULT_BETA, *,
          objective: str | None = None, steps=None):
    """Cameras moved to a local maximum of the objective, and the fit there.

    Parameters
    ----------
    points, present, poses, az, el, lr_known, q, beta : see :func:`fit_scores` (``poses`` [K, 18, 3],
        ``az``, ``el`` [K] the start cameras, radians).
    objective : {"fit", "resid"}, optional
        Default :data:`OBJECTIVE`.
    steps : sequence of float, optional
        Finite-difference steps in degrees, one Newton iteration each (default :data:`STEPS`).

    Returns
    -------
    az, el : float arrays [K]
        The refitted cameras, radians (the start camera where no step raised the objective).
    fit, sp, resid : float arrays [K]
        :func:`fit_scores` at those cameras.
    swap : int array [K]
    """
    objective = OBJECTIVE if objective is None else objective
    if objective not in ("fit", "resid"):
        raise ValueError(f"objective must be 'fit' or 'resid', got {objective!r}")
    steps = STEPS if steps is None else steps
    poses = np.asarray(poses, np.float64)
    a = np.array(az, np.float64, copy=True).reshape(-1)
    e = np.array(el, np.float64, copy=True).reshape(-1)
    k = len(poses)
    if k == 0:
        cur = fit_scores(points, present, poses, a, e, lr_known, q, beta)
        return (a, e, *cur[:3], cur[3])
    rep = np.concatenate([poses] * 5)
    j = np.arange(k)
    best = None
    for deg in steps:
        h = math.radians(float(deg))
        # the centre and its four neighbours (az -, az +, el -, el +) in one call; the next centre
        # is their Newton point, the result the best camera of all evaluated
        na = np.concatenate([a, a - h, a + h, a, a])
        ne = np.concatenate([e, e, e, e - h, e + h])
        cols = fit_scores(points, present, rep, na, ne, lr_known, q, beta)
        f = _objective(cols[0], cols[1], cols[2], ne, objective).reshape(5, k)
        best = _better(best, (f, na.reshape(5, k), ne.reshape(5, k), *(c.reshape(5, k) for c in cols)), j)
        a = a + _newton(f[1], f[0], f[2], h)
        e = e + _newton(f[3], f[0], f[4], h)
    cols = fit_scores(points, present, poses, a, e, lr_known, q, beta)
    f = _objective(cols[0], cols[1], cols[2], e, objective)
    best = _better(best, tuple(x[None] for x in (f, a, e, *cols)), j)
    _, a, e, fit, sp, resid, swap = best
    return (a, e, fit, sp, resid, swap.astype(np.int64))


def _better(best, new, j):
    """``(objective, az, el, fit, sp, resid, swap)`` arrays [K] of the best so far and of the rows
    [R, K] of ``new`` (ties: the earlier, the start camera first)."""
    i = np.argmax(new[0], 0)
    pick = tuple(x[i, j] for x in new)
    if best is None:
        return pick
    take = pick[0] > best[0]
    return tuple(np.where(take, y, x) for x, y in zip(best, pick))


def _newton(fm, f0, fp, h):
    """Step [K] to the vertex of the parabola through ``(-h, fm), (0, f0), (h, fp)`` where it is a
    maximum, clipped to [-h, h]; else toward the better neighbour (h) or none."""
    curv = fm + fp - 2.0 * f0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(curv < 0, -0.5 * h * (fp - fm) / np.where(curv < 0, curv, -1.0), 0.0)
    side = np.where(fp > fm, h, -h)
    t = np.where(curv < 0, np.clip(t, -h, h), np.where(np.maximum(fm, fp) > f0, side, 0.0))
    return np.where(np.isfinite(t), t, 0.0)


def refit_pool(points, present, poses, cams, lr_known, q: Query, beta: float = _jf.DEFAULT_BETA, *,
               top: int | None = None, cameras: int | None = None, objective: str | None = None, steps=None):
    """Both cameras of pooled hits refitted, the better kept: what the search applies to a loose drawing.

    Parameters
    ----------
    points, present, lr_known, q, beta : see :func:`fit_scores`.
    poses : float array [K, 18, 3]
    cams : two tuples ``(fit, az, el, swap)`` of arrays [K]
        Each hit's fit score at its first and its second camera, and those cameras; the first is the
        chosen one (the better fit) unless the second fits better.
    top, cameras, objective, steps : optional
        Defaults :data:`TOP`, :data:`CAMERAS`, :data:`OBJECTIVE`, :data:`STEPS`.

    Returns
    -------
    fit, az, el, resid : float arrays [K]
        The chosen camera's fit score, camera (radians) and joint residual: refitted for the
        ``top`` best hits by fit score, the given ones elsewhere (``resid`` NaN there).
    swap : int array [K]
    refitted : bool array [K]
    """
    top = TOP if top is None else int(top)
    cameras = CAMERAS if cameras is None else int(cameras)
    (f1, a1, e1, s1), (f2, a2, e2, s2) = ([np.asarray(x) for x in c] for c in cams)
    second = f2 > f1
    fit = np.where(second, f2, f1).astype(np.float64)
    az = np.where(second, a2, a1).astype(np.float64)
    el = np.where(second, e2, e1).astype(np.float64)
    sw = np.where(second, s2, s1).astype(np.int64)
    resid = np.full(len(fit), np.nan)
    pick = np.lexsort((np.arange(len(fit)), -fit))[: max(0, top)]
    done = np.zeros(len(fit), bool)
    if not len(pick):
        return fit, az, el, resid, sw, done
    body = np.asarray(poses, np.float64)[pick]
    if cameras >= 2:
        ca = np.concatenate([a1[pick], a2[pick]]).astype(np.float64)
        ce = np.concatenate([e1[pick], e2[pick]]).astype(np.float64)
        ra, re, rf, _, rr, rs = refit(points, present, np.concatenate([body, body]), ca, ce, lr_known, q, beta,
                                      objective=objective, steps=steps)
        m = len(pick)
        two = rf[m:] > rf[:m]  # ties: the first camera
        pa, pe, pf, pr, ps = (np.where(two, x[m:], x[:m]) for x in (ra, re, rf, rr, rs))
    else:
        pa, pe, pf, _, pr, ps = refit(points, present, body, az[pick], el[pick], lr_known, q, beta,
                                      objective=objective, steps=steps)
    fit[pick], az[pick], el[pick], resid[pick], sw[pick] = pf, pa, pe, pr, ps
    done[pick] = True
    return fit, az, el, resid, sw, done
