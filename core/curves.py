"""Motion and rotation curve scores (Yoo et al. 2013, section 5.3) and a DTW baseline.

A sketched motion curve (:class:`~sketchanim.core.sketch.MotionCurve`) is compared with the
trajectory of the same joint over one second (+-0.5 s) around a candidate frame:

* the trajectory is taken in world space relative to the pelvis at the candidate frame and
  turned into that frame's body frame (heading removed, like the snapshots), so the candidate's
  camera (azimuth/elevation in the body frame) projects it to the screen (x right, y down);
  the root's travel is kept: a motion curve is drawn in screen space;
* it is resampled to 100 points and expressed in the sketched curve's feature frame (its
  origin and PCA axes), split into monotone blocks, and every block's prevailing direction
  (up-left, up-right, down-left, down-right) is compared with the sketch's. A different block
  count or any different direction gives ``S_m = 0`` (paper);
* otherwise Eq. 3: ``S_m = 1 - 1/(2n) sum_i (|c'_p(i) - c'_r(i)| + |k_p(i) - k_r(i)|)`` over the
  ``n`` block samples, with the tangent-angle difference normalised by pi (wrapped to [0, pi])
  and the curvature difference (curvature x curve length, dimensionless) by
  :data:`KAPPA_SCALE` and capped at 1, so each term lies in [0, 1] and ``S_m`` in [0, 1].

A sketched rotation curve (:class:`~sketchanim.core.sketch.RotationCurve`) gives a rotation axis
in camera coordinates (two candidates: a projected ellipse cannot tell the sign of its tilt) and
a swept angle ``alpha_r``. The camera turns the axis into the body frame. The database side is
the rotation of the joint's bone direction (:data:`ROTATION_BONES`) integrated over the window:
the sum of the rotation vectors between consecutive frames, ``Omega``. The score extends Eq. 4
(``1 - |alpha_p - alpha_r| / 2 pi``) to the axis: ``S_r = 1 - |Omega - alpha_r a| / 2 pi``
(capped to [0, 1]), the distance between the two rotation vectors; with equal axes it is Eq. 4
exactly, a rotation the other way round (clockwise vs counter-clockwise) costs ``2 alpha_r``,
and a rotation about another axis costs in proportion to the axes' angle. The better of the two
axis readings is kept. A joint that turns the other way round on screen (the sign of
``Omega . view`` against the drawn sense) gets Eq. 4 with signed angles,
``1 - (|Omega| + |alpha_r|) / 2 pi``, whichever tilt the ellipse has.

Units: positions in metres (any unit: the features are scale-free), angles in radians, times in
seconds.

This module is the public entry point and holds the per-candidate scores (window geometry,
S_m, S_r, Eq. 5, the batch kernel); curve features and their comparison (Eq. 3, DTW) are in
:mod:`sketchanim.core.curve_compare`, the numba features of database trajectories in
:mod:`sketchanim.core.curve_trajectory`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from scipy.spatial.transform import Rotation

from . import camera as cam
from .curve_compare import (
    KAPPA_SCALE,
    MAX_MISMATCH,
    CurveError,
    CurveFeatures,
    _soft_eq3,
    arc_bounds,
    compare_curves,
    compare_features,
    compare_features_strict,
    compare_packed,
    curve_features,
    dtw_distance,
    normalise_curve,
    own_features,
    pack_features,
    sketch_features,
)
from .curve_trajectory import (
    _SMOOTH_SIGMA,
    MATCH_MIN_FRACTION,
    MATCH_SIGMA,
    _trajectory_features,
    matching_features,
    sketch_matching_features,
    trajectory_features,
)
from .sketch_curves import MotionCurve, RotationCurve
from .skeleton import CANONICAL_INDEX, MIRROR_INDEX
from .snapshots import body_yaw

__all__ = [
    "arc_bounds",
    "body_window",
    "camera_to_body",
    "combine",
    "compare_curves",
    "compare_features",
    "compare_features_strict",
    "compare_packed",
    "curve_features",
    "curve_joints",
    "curve_scores",
    "CurveError",
    "CurveFeatures",
    "dtw_distance",
    "integrated_rotation",
    "KAPPA_SCALE",
    "MATCH_MIN_FRACTION",
    "MATCH_SIGMA",
    "matched_joint",
    "matching_features",
    "MAX_MISMATCH",
    "MIN_TRAJECTORY",
    "motion_score",
    "motion_scores_batch",
    "normalise_curve",
    "own_features",
    "pack_features",
    "project_trajectory",
    "ROTATION_BONES",
    "rotation_score",
    "rotation_score_vector",
    "sketch_features",
    "sketch_matching_features",
    "trajectory_features",
    "window",
    "WINDOW_S",
]

WINDOW_S = 0.5
"""Half the window around a candidate frame (the paper's one-second interval)."""
MIN_TRAJECTORY = 0.03
"""A projected trajectory shorter than this (metres on screen) is a joint at rest: S_m = 0."""
_PROJ_SCALE = 500.0  # metres -> pseudo-pixels before resampling (stroke cleaning thresholds are in px)

# How a joint's rotation is measured: a frame built from a primary bone (from, to) and a
# secondary one that fixes the turn about the primary (the pelvis and collar use the hip and
# shoulder lines with the spine: their rotation about the spine is a turn of the body). Where
# the two are nearly parallel (a straight arm) the step falls back to the primary bone's
# shortest rotation.
ROTATION_BONES: dict[str, tuple[tuple[str, str], tuple[str, str]]] = {
    "pelvis": (("r_hip", "l_hip"), ("pelvis", "spine_upper")),
    "spine_lower": (("spine_lower", "spine_upper"), ("r_hip", "l_hip")),
    "spine_upper": (("spine_upper", "collar"), ("r_shoulder", "l_shoulder")),
    "collar": (("r_shoulder", "l_shoulder"), ("spine_upper", "collar")),
    "neck": (("neck", "head"), ("r_shoulder", "l_shoulder")),
    "head": (("neck", "head"), ("r_shoulder", "l_shoulder")),
    **{f"{s}_{k}": v for s in "lr" for k, v in (
        ("shoulder", ((f"{s}_shoulder", f"{s}_elbow"), (f"{s}_elbow", f"{s}_hand"))),
        ("elbow", ((f"{s}_elbow", f"{s}_hand"), (f"{s}_shoulder", f"{s}_elbow"))),
        ("hand", ((f"{s}_elbow", f"{s}_hand"), (f"{s}_shoulder", f"{s}_elbow"))),
        ("hip", ((f"{s}_hip", f"{s}_knee"), (f"{s}_knee", f"{s}_foot"))),
        ("knee", ((f"{s}_knee", f"{s}_foot"), (f"{s}_hip", f"{s}_knee"))),
        ("foot", ((f"{s}_knee", f"{s}_foot"), (f"{s}_hip", f"{s}_knee"))))},
}
_PARALLEL = 0.15  # secondary bone's perpendicular part below this fraction: frame unreliable

_L_HIP, _R_HIP = CANONICAL_INDEX["l_hip"], CANONICAL_INDEX["r_hip"]
_ARM = {n for n in CANONICAL_INDEX if n[2:] in ("shoulder", "elbow", "hand")}
_LEG = {n for n in CANONICAL_INDEX if n[2:] in ("hip", "knee", "foot")}
_MIRROR_NAME = {n: [m for m, j in CANONICAL_INDEX.items() if j == MIRROR_INDEX[i]][0]
                for n, i in CANONICAL_INDEX.items()}


def matched_joint(joint: str, swap: int) -> str:
    """The database joint a sketched joint stands for under a left/right ``swap``.

    ``swap`` is an index into ``match.SWAP_NAMES`` (0 none, 1 arms, 2 legs, 3 both): a swapped
    arm (leg) pair means the sketch's ``l_`` arm (leg) is the database's right one.
    """
    if joint not in CANONICAL_INDEX:
        raise CurveError(f"unknown joint {joint!r}")
    if (swap & 1 and joint in _ARM) or (swap & 2 and joint in _LEG):
        return _MIRROR_NAME[joint]
    return joint


# ---------------------------------------------------------------------------------------------
# Window geometry


def _rot_y(v: np.ndarray, angle: float) -> np.ndarray:
    """Rotate vectors ``[..., 3]`` about +Y by ``angle`` radians (right-handed)."""
    c, s = math.cos(angle), math.sin(angle)
    out = np.empty(v.shape, np.float64)
    out[..., 0] = c * v[..., 0] + s * v[..., 2]
    out[..., 1] = v[..., 1]
    out[..., 2] = -s * v[..., 0] + c * v[..., 2]
    return out


def window(n_frames: int, frame: int, fps: float, half_s: float = WINDOW_S) -> tuple[int, int]:
    """Frame range ``[lo, hi)`` of ``half_s`` seconds either side of ``frame``, clamped."""
    h = max(1, int(round(half_s * fps)))
    return max(0, frame - h), min(n_frames, frame + h + 1)


def body_window(world: np.ndarray, frame: int, fps: float, half_s: float = WINDOW_S,
                joints=None) -> np.ndarray:
    """World positions of the frames around ``frame`` in the body frame of ``frame``.

    Parameters
    ----------
    world : array [F, 18, 3]
        A clip's world positions (metres, Y up).

    Returns
    -------
    float array [w, 18, 3]
        ``R_y(-yaw_f) (p_t - pelvis_f)`` for the frames of :func:`window` (metres; not divided
        by the stature: curve features are scale-free). With ``joints`` (indices) only those
        joints are computed; the others are left zero.
    """
    lo, hi = window(len(world), frame, fps, half_s)
    f = np.asarray(world[frame], np.float64)
    side = f[_L_HIP] - f[_R_HIP]
    fx, fz = -side[2], side[0]
    if math.hypot(fx, fz) > 0.1 * math.sqrt(side @ side) and math.hypot(fx, fz) > 1e-9:
        yaw = math.atan2(fx, fz)  # body_yaw's hip-line heading, without its per-clip fallbacks
    else:
        yaw = float(body_yaw(f[None])[0])
    if joints is None:
        return _rot_y(np.asarray(world[lo:hi], np.float64) - f[0], -yaw)
    joints = np.asarray(joints, np.int64)
    out = np.zeros((hi - lo, world.shape[1], 3))
    out[:, joints] = _rot_y(np.asarray(world[lo:hi, joints], np.float64) - f[0], -yaw)
    return out


# ---------------------------------------------------------------------------------------------
# Motion curves


def project_trajectory(body_win: np.ndarray, joint: int, az: float, el: float) -> np.ndarray:
    """Screen trajectory ``[w, 2]`` (x right, y down, metres) of one joint of a body-frame window
    (``camera.project`` of those points, written out for one camera: it runs per candidate)."""
    ca, sa, ce, se = math.cos(az), math.sin(az), math.cos(el), math.sin(el)
    p = body_win[:, joint]
    out = np.empty((len(p), 2))
    out[:, 0] = ca * p[:, 0] - sa * p[:, 2]
    out[:, 1] = sa * se * p[:, 0] - ce * p[:, 1] + ca * se * p[:, 2]
    return out


def motion_score(curve: MotionCurve, body_win: np.ndarray, az: float, el: float, swap: int = 0) -> float:
    """S_m of a sketched motion curve against a candidate's window.

    Parameters
    ----------
    curve : MotionCurve
        The sketched curve (its joint is read through ``swap``).
    body_win : array [w, 18, 3]
        :func:`body_window` of the candidate.
    az, el : float
        The candidate's camera (radians, body frame).
    swap : int
        The candidate's left/right assignment (``match.SWAP_NAMES`` index).
    """
    j = CANONICAL_INDEX[matched_joint(curve.joint, swap)]
    xy = project_trajectory(body_win, j, az, el)
    if len(xy) < 3 or float(np.hypot(*np.diff(xy, axis=0).T).sum()) < MIN_TRAJECTORY:
        return 0.0
    m = curve.derivative.shape[1] if curve.derivative.ndim == 2 and curve.derivative.shape[1] else 8
    f = matching_features(xy * _PROJ_SCALE, np.asarray(curve.axes), len(curve.points), m)
    return compare_features(sketch_matching_features(curve), f)


# ---------------------------------------------------------------------------------------------
# Rotation curves


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def integrated_rotation(body_win: np.ndarray, joint: str) -> np.ndarray:
    """Rotation vector ``[3]`` (radians, body frame) of a joint, summed over the window.

    Each step between consecutive frames contributes the rotation vector of the relative
    rotation of the joint's frame (:data:`ROTATION_BONES`), or, where that frame is unreliable,
    of the shortest rotation of its primary bone (numerical integration of the rotation).
    """
    (a, b), (c, d) = ROTATION_BONES[joint]
    J = CANONICAL_INDEX
    p = body_win[:, J[b]] - body_win[:, J[a]]
    q = body_win[:, J[d]] - body_win[:, J[c]]
    if len(p) < 2:
        return np.zeros(3)
    e1 = _unit(p)
    q_perp = q - np.einsum("ij,ij->i", q, e1)[:, None] * e1
    ok = np.linalg.norm(q_perp, axis=-1) > _PARALLEL * np.linalg.norm(q, axis=-1)
    e2 = _unit(q_perp)
    R = np.stack([e1, e2, np.cross(e1, e2)], axis=-1)  # columns: the joint frame's axes
    rel = Rotation.from_matrix(R[1:] @ np.swapaxes(R[:-1], -1, -2)).as_rotvec()
    # fallback: shortest rotation of the primary bone
    cr = np.cross(e1[:-1], e1[1:])
    s = np.linalg.norm(cr, axis=-1)
    ang = np.arctan2(s, np.einsum("ij,ij->i", e1[:-1], e1[1:]))
    short = np.where(s[:, None] > 1e-12, cr / np.maximum(s, 1e-12)[:, None] * ang[:, None], 0.0)
    both = ok[:-1] & ok[1:]
    return np.where(both[:, None], rel, short).sum(axis=0)


def camera_to_body(v_cam: np.ndarray, az: float, el: float) -> np.ndarray:
    """Vectors ``[..., 3]`` in camera coordinates (x right, y up, z to the viewer) -> body frame."""
    right, up, view = cam.camera_axes(az, el)
    v = np.asarray(v_cam, np.float64)
    return v[..., :1] * right + v[..., 1:2] * up + v[..., 2:3] * view


def rotation_score_vector(curve: RotationCurve, omega: np.ndarray, az: float, el: float) -> float:
    """S_r from a precomputed integrated rotation ``omega [3]`` (body frame, radians)."""
    axes = camera_to_body(np.asarray(curve.normals), az, el)
    alpha = float(curve.angle)
    _, _, view = cam.camera_axes(az, el)
    seen = float(omega @ view)  # > 0: the joint turns counter-clockwise on screen
    if seen * alpha < 0 and abs(seen) > 1e-3:
        # it turns the other way on screen (whichever way the ellipse is tilted): Eq. 4 with the
        # signed angles, alpha_p = -|Omega|
        return float(np.clip(1.0 - (np.linalg.norm(omega) + abs(alpha)) / (2 * np.pi), 0.0, 1.0))
    dist = np.linalg.norm(abs(alpha) * axes - omega[None], axis=-1).min()
    return float(np.clip(1.0 - dist / (2 * np.pi), 0.0, 1.0))


def rotation_score(curve: RotationCurve, body_win: np.ndarray, az: float, el: float, swap: int = 0) -> float:
    """S_r of a sketched rotation curve against a candidate's window (see the module docstring)."""
    joint = matched_joint(curve.joint, swap)
    return rotation_score_vector(curve, integrated_rotation(body_win, joint), az, el)


def curve_joints(motion: tuple, rotation: tuple, swap: int = 0) -> np.ndarray:
    """Joint indices the curves of a sketch read under ``swap`` (for :func:`body_window`)."""
    out = set()
    for c in motion:
        out.add(CANONICAL_INDEX[matched_joint(c.joint, swap)])
    for c in rotation:
        for a, b in ROTATION_BONES[matched_joint(c.joint, swap)]:
            out.update((CANONICAL_INDEX[a], CANONICAL_INDEX[b]))
    return np.array(sorted(out), np.int64)


def curve_scores(motion: tuple, rotation: tuple, body_win: np.ndarray, az: float, el: float,
                 swap: int = 0) -> np.ndarray:
    """Scores ``[len(motion) + len(rotation)]`` of every curve of a sketch for one candidate."""
    out = [motion_score(c, body_win, az, el, swap) for c in motion]
    out += [rotation_score(c, body_win, az, el, swap) for c in rotation]
    return np.array(out, np.float64)


def combine(pose_score, curve_mean, w: float = 0.25):
    """Eq. 5: ``(1 - w) S_p + w mean(S_c)`` (``curve_mean`` already the mean over the curves)."""
    return (1.0 - w) * np.asarray(pose_score, np.float64) + w * np.asarray(curve_mean, np.float64)


# ---------------------------------------------------------------------------------------------
# Many candidates at once (numba)


@njit(cache=True, parallel=True, nogil=True)
def _batch_motion(traj, lens, pelvis, yaw, az, el, axes, bounds, codes, der, cur, n, m, sigma, min_fraction,
                  min_len, scale, kscale, max_mismatch, match_sigma):
    # candidates on every core: 3.1 -> 1.9 ms for the ~300 candidates of a query on 2 cores
    N = traj.shape[0]
    out = np.zeros(N)
    for q in prange(N):
        w = lens[q]
        if w < 3:
            continue
        c, s = math.cos(-yaw[q]), math.sin(-yaw[q])
        ca, sa, ce, se = math.cos(az[q]), math.sin(az[q]), math.cos(el[q]), math.sin(el[q])
        xy = np.empty((w, 2))
        L = 0.0
        for i in range(w):
            px = traj[q, i, 0] - pelvis[q, 0]
            py = traj[q, i, 1] - pelvis[q, 1]
            pz = traj[q, i, 2] - pelvis[q, 2]
            bx = c * px + s * pz
            bz = -s * px + c * pz
            xy[i, 0] = ca * bx - sa * bz
            xy[i, 1] = sa * se * bx - ce * py + ca * se * bz
            if i > 0:
                L += math.hypot(xy[i, 0] - xy[i - 1, 0], xy[i, 1] - xy[i - 1, 1])
        if L < min_len:
            continue
        xy *= scale
        k, d, kk, bb = _trajectory_features(xy, axes, n, m, sigma, min_fraction, match_sigma)
        if k.shape[0] > 0 and codes.shape[0] > 0:
            out[q] = _soft_eq3(bounds, codes, der, cur, bb, k, d, kk, kscale, max_mismatch)
    return out


def motion_scores_batch(curve: MotionCurve, worlds: list, frames, fps, az, el, swap) -> np.ndarray:
    """S_m of one sketched curve for many candidates at once (numba; same values as
    :func:`motion_score` on each candidate's :func:`body_window`).

    Parameters
    ----------
    worlds : list of arrays [F_q, 18, 3]
        Each candidate's clip world positions.
    frames, fps, az, el, swap : arrays [N]
        Candidate frame, clip frame rate, camera (radians, body frame), swap index.
    """
    N = len(worlds)
    if N == 0:
        return np.zeros(0)
    halves = [max(1, int(round(WINDOW_S * float(r)))) for r in np.broadcast_to(fps, (N,))]
    wmax = 2 * max(halves) + 1
    traj = np.zeros((N, wmax, 3))
    lens = np.zeros(N, np.int64)
    pel = np.empty((N, 3))
    hips = np.empty((N, 2, 3))
    jidx = {s: CANONICAL_INDEX[matched_joint(curve.joint, s)] for s in range(4)}
    for q, (W, f, s, h) in enumerate(zip(worlds, frames, swap, halves)):
        f = int(f)
        lo, hi = max(0, f - h), min(len(W), f + h + 1)
        traj[q, : hi - lo] = W[lo:hi, jidx[int(s)]]
        lens[q] = hi - lo
        pel[q] = W[f, 0]
        hips[q, 0], hips[q, 1] = W[f, _L_HIP], W[f, _R_HIP]
    side = hips[:, 0] - hips[:, 1]
    fx, fz = -side[:, 2], side[:, 0]
    yaw = np.arctan2(fx, fz)
    bad = ~((np.hypot(fx, fz) > 0.1 * np.linalg.norm(side, axis=-1)) & (np.hypot(fx, fz) > 1e-9))
    for q in np.flatnonzero(bad):  # the rare vertical hip line: body_yaw's fallback (shoulders)
        yaw[q] = float(body_yaw(np.asarray(worlds[q][int(frames[q])], np.float64)[None])[0])
    m = curve.derivative.shape[1] if curve.derivative.ndim == 2 and curve.derivative.shape[1] else 8
    sf = sketch_matching_features(curve)
    return _batch_motion(traj, lens, pel, yaw, np.asarray(az, np.float64), np.asarray(el, np.float64),
                         np.ascontiguousarray(curve.axes, np.float64), sf.block_bounds(), np.asarray(sf.codes, np.int64),
                         np.ascontiguousarray(sf.derivative, np.float64), np.ascontiguousarray(sf.curvature, np.float64),
                         len(curve.points), m, _SMOOTH_SIGMA, MATCH_MIN_FRACTION, MIN_TRAJECTORY, _PROJ_SCALE, KAPPA_SCALE,
                         MAX_MISMATCH, MATCH_SIGMA)
