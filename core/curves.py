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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from scipy.spatial.transform import Rotation

from . import camera as cam
from .sketch import MotionCurve, RotationCurve, curve_frame, motion_curve_features, to_frame
from .skeleton import CANONICAL_INDEX, MIRROR_INDEX
from .snapshots import body_yaw

WINDOW_S = 0.5
"""Half the window around a candidate frame (the paper's one-second interval)."""
KAPPA_SCALE = math.pi
"""Curvature difference (curvature x curve length) that counts as a full mismatch: half a turn.
Measured with bench/curves.py (200 curves, 3 copies, per-vertex jitter 1 / 2 / 5 %, matching
scale): 2 pi retrieved 0.945 / 0.837 / 0.565, pi 0.968 / 0.870 / 0.578, pi / 2 0.978 / 0.872 /
0.540, 4 pi 0.925 / 0.797 / 0.540, curvature ignored 0.838 / 0.702 / 0.438."""
MAX_MISMATCH = 0.5
"""Share of block samples whose prevailing direction may differ before S_m is 0 (the curves then
do not go the same way)."""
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


class CurveError(ValueError):
    """Curve input that cannot be scored (wrong shapes, unknown joint)."""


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


@dataclass(frozen=True)
class CurveFeatures:
    """Blocks and per-block samples of a curve in some feature frame (see ``core.sketch``).

    ``bounds`` [b + 1] are the blocks' ends as fractions of the arc length (0 ... 1); None reads
    as equal blocks.
    """

    codes: np.ndarray       # int [b]
    derivative: np.ndarray  # float [b, m], radians
    curvature: np.ndarray   # float [b, m], curvature x length
    bounds: np.ndarray | None = None  # float [b + 1]

    def block_bounds(self) -> np.ndarray:
        if self.bounds is not None:
            return np.ascontiguousarray(self.bounds, np.float64)
        return np.linspace(0.0, 1.0, len(self.codes) + 1)


def arc_bounds(points: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """Arc-length fractions [b + 1] of the ends of ``blocks`` ([b, 2] inclusive point indices)."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(np.asarray(points, np.float64), axis=0).T))])
    blocks = np.asarray(blocks, np.int64)
    if len(blocks) == 0 or s[-1] <= 0:
        return np.linspace(0.0, 1.0, len(blocks) + 1)
    return np.concatenate([s[blocks[:, 0]], s[blocks[-1:, 1]]]) / s[-1]


def sketch_features(c: MotionCurve) -> CurveFeatures:
    return CurveFeatures(np.asarray(c.codes), np.asarray(c.derivative), np.asarray(c.curvature),
                         arc_bounds(c.aligned, c.blocks))


def curve_features(xy: np.ndarray, frame: tuple[np.ndarray, np.ndarray] | None = None,
                   n: int = 100, samples_per_block: int = 8) -> CurveFeatures:
    """Features of a 2D curve ``[k, 2]`` (y down), in ``frame`` (origin, axes) or its own PCA frame."""
    _, _, _, aligned, _, blocks, codes, der, cur = motion_curve_features(xy, n, samples_per_block, frame=frame)
    return CurveFeatures(codes, der, cur, arc_bounds(aligned, blocks))


def compare_features(a: CurveFeatures, b: CurveFeatures) -> float:
    """S_m between two curves' features (Eq. 3 with blocks aligned by arc length), in [0, 1].

    Every block sample of one curve is compared with the other curve at the same fraction of
    the arc length: where the block there has the same prevailing direction, by Eq. 3's terms
    (tangent angle difference / pi and curvature difference / :data:`KAPPA_SCALE`, capped at 1,
    averaged); where it has another direction, at the full cost 1. The score is one minus the
    mean cost over the samples of both curves (symmetric). When more than
    :data:`MAX_MISMATCH` of the samples disagree in direction the curves do not go the same way
    and ``S_m = 0`` (the paper's rule). With equal blocks this is Eq. 3 exactly; per-vertex jitter
    that shifts a block end or leaves a small block costs in proportion to the length it
    affects, instead of zeroing the score (the paper's hard rule, see ``bench/curves.py``).
    """
    if a.derivative.shape[1:] != b.derivative.shape[1:]:
        raise CurveError("curves sampled with different samples per block")
    if a.derivative.size == 0 or b.derivative.size == 0:
        return 0.0
    return _soft_eq3(a.block_bounds(), np.ascontiguousarray(a.codes, np.int64),
                     np.ascontiguousarray(a.derivative, np.float64), np.ascontiguousarray(a.curvature, np.float64),
                     b.block_bounds(), np.ascontiguousarray(b.codes, np.int64),
                     np.ascontiguousarray(b.derivative, np.float64), np.ascontiguousarray(b.curvature, np.float64),
                     KAPPA_SCALE, MAX_MISMATCH)


def pack_features(feats) -> tuple:
    """Many curves' features in flat arrays for :func:`compare_packed` (bounds, codes, samples
    and per-curve offsets)."""
    feats = list(feats)
    nb = np.array([len(f.codes) for f in feats], np.int64)
    off = np.concatenate([[0], np.cumsum(nb)])
    m = feats[0].derivative.shape[1] if feats else 8
    bounds = np.concatenate([f.block_bounds() for f in feats]) if feats else np.zeros(0)
    codes = np.concatenate([np.asarray(f.codes, np.int64) for f in feats]) if feats else np.zeros(0, np.int64)
    der = np.concatenate([np.asarray(f.derivative, np.float64).reshape(-1, m) for f in feats]) if feats else np.zeros((0, m))
    cur = np.concatenate([np.asarray(f.curvature, np.float64).reshape(-1, m) for f in feats]) if feats else np.zeros((0, m))
    return off, bounds, codes, der, cur


def compare_packed(a: CurveFeatures, packed: tuple) -> np.ndarray:
    """:func:`compare_features` of ``a`` against every curve of :func:`pack_features` ([G])."""
    off, bounds, codes, der, cur = packed
    if a.derivative.size == 0:
        return np.zeros(len(off) - 1)
    return _compare_packed(a.block_bounds(), np.ascontiguousarray(a.codes, np.int64),
                           np.ascontiguousarray(a.derivative, np.float64), np.ascontiguousarray(a.curvature, np.float64),
                           off, bounds, codes, der, cur, KAPPA_SCALE, MAX_MISMATCH)


@njit(cache=True)
def _compare_packed(ba, ca, da, ka, off, bounds, codes, der, cur, kscale, max_mismatch):
    G = off.shape[0] - 1
    out = np.zeros(G)
    for g in range(G):
        lo, hi = off[g], off[g + 1]
        if hi > lo:
            out[g] = _soft_eq3(ba, ca, da, ka, bounds[lo + g:hi + g + 1], codes[lo:hi], der[lo:hi], cur[lo:hi],
                               kscale, max_mismatch)
    return out


def compare_features_strict(a: CurveFeatures, b: CurveFeatures) -> float:
    """The paper's Eq. 3 with its hard rule: 0 unless both curves have the same block directions
    (what :func:`compare_features` did before; kept for ``bench/curves.py``)."""
    if a.codes.shape != b.codes.shape or not np.array_equal(a.codes, b.codes):
        return 0.0
    if a.derivative.shape != b.derivative.shape:
        raise CurveError("curves sampled with different samples per block")
    if a.derivative.size == 0:
        return 0.0
    return _eq3(np.ascontiguousarray(a.derivative, np.float64), np.ascontiguousarray(b.derivative, np.float64),
                np.ascontiguousarray(a.curvature, np.float64), np.ascontiguousarray(b.curvature, np.float64),
                KAPPA_SCALE)


_SLACK = 0.02  # arc-length fraction by which block ends of two curves may differ for free


@njit(cache=True)
def _half_cost(ba, ca, da, ka, bb, cb, db, kb, kscale):
    """Summed cost of ``a``'s block samples against ``b`` read at the same arc fractions, and the
    number of those samples whose direction differs. ``ba`` [na + 1] bounds, ``ca`` [na] codes,
    ``da``/``ka`` [na, m] samples (likewise for ``b``)."""
    na, m = da.shape
    nb = cb.shape[0]
    q = 0
    tot = 0.0
    mis = 0
    for p in range(na):
        for s in range(m):
            u = ba[p] + (ba[p + 1] - ba[p]) * (s / (m - 1) if m > 1 else 0.0)
            while q + 1 < nb and bb[q + 1] < u:
                q += 1
            qq = q
            # near a block end (within _SLACK of the length), read the neighbour that has this
            # sample's direction: block ends of two curves never coincide exactly
            if cb[qq] != ca[p]:
                if qq + 1 < nb and cb[qq + 1] == ca[p] and bb[qq + 1] - u <= _SLACK:
                    qq += 1
                elif qq > 0 and cb[qq - 1] == ca[p] and u - bb[qq] <= _SLACK:
                    qq -= 1
            if cb[qq] != ca[p]:
                tot += 1.0
                mis += 1
                continue
            w = bb[qq + 1] - bb[qq]
            x = (u - bb[qq]) / w * (m - 1) if w > 0 else 0.0
            x = min(max(x, 0.0), m - 1.0)
            i0 = min(int(x), max(m - 2, 0))
            f = x - i0
            i1 = min(i0 + 1, m - 1)
            dv = db[qq, i0] * (1.0 - f) + db[qq, i1] * f
            kv = kb[qq, i0] * (1.0 - f) + kb[qq, i1] * f
            d = abs(da[p, s] - dv) % (2 * math.pi)
            d = min(d, 2 * math.pi - d) / math.pi
            tot += 0.5 * (d + min(abs(ka[p, s] - kv) / kscale, 1.0))
    return tot, mis


@njit(cache=True)
def _soft_eq3(ba, ca, da, ka, bb, cb, db, kb, kscale, max_mismatch):
    t1, m1 = _half_cost(ba, ca, da, ka, bb, cb, db, kb, kscale)
    t2, m2 = _half_cost(bb, cb, db, kb, ba, ca, da, ka, kscale)
    n = da.size + db.size
    if m1 + m2 > max_mismatch * n:
        return 0.0
    return min(max(1.0 - (t1 + t2) / n, 0.0), 1.0)


@njit(cache=True)
def _eq3(da, db, ka, kb, kscale):
    tot = 0.0
    for i in range(da.shape[0]):
        for j in range(da.shape[1]):
            d = abs(da[i, j] - db[i, j]) % (2 * math.pi)
            d = min(d, 2 * math.pi - d) / math.pi  # wrapped to [0, pi], normalised
            tot += d + min(abs(ka[i, j] - kb[i, j]) / kscale, 1.0)
    return min(max(1.0 - tot / (2 * da.size), 0.0), 1.0)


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
# Comparing two free curves (the Fig. 15 protocol) and the DTW baseline


def own_features(xy: np.ndarray, n: int = 100, samples_per_block: int = 8) -> CurveFeatures:
    """Features of a curve ``[k, 2]`` (y down) in its own PCA frame (for curve-to-curve comparison)."""
    return curve_features(np.asarray(xy, np.float64), None, n, samples_per_block)


def compare_curves(a: np.ndarray, b: np.ndarray, n: int = 100, samples_per_block: int = 8) -> float:
    """S_m between two free 2D curves ``[k, 2]``: ``b`` is read in ``a``'s PCA frame."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    fa = own_features(a, n, samples_per_block)
    _, axes = curve_frame(a)
    fb = curve_features(b, (b[0], axes), n, samples_per_block)
    return compare_features(fa, fb)


def normalise_curve(xy: np.ndarray) -> np.ndarray:
    """A curve ``[k, 2]`` in its PCA frame (first point at the origin) divided by its arc length."""
    xy = np.asarray(xy, np.float64)
    origin, axes = curve_frame(xy)
    a = to_frame(xy, origin, axes)
    L = float(np.hypot(*np.diff(a, axis=0).T).sum())
    return a / max(L, 1e-12)


@njit(cache=True)
def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Dynamic time warping distance between curves ``a [n, 2]`` and ``b [m, 2]`` (Euclidean point
    cost, steps (1,0), (0,1), (1,1)), divided by ``n + m``. The O(n m) dynamic programme; the
    paper's recursive DTW (exponential) is the same distance computed without memoisation."""
    n, m = a.shape[0], b.shape[0]
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            dx = a[i - 1, 0] - b[j - 1, 0]
            dy = a[i - 1, 1] - b[j - 1, 1]
            c = math.sqrt(dx * dx + dy * dy)
            D[i, j] = c + min(D[i - 1, j], D[i, j - 1], D[i - 1, j - 1])
    return D[n, m] / (n + m)


# ---------------------------------------------------------------------------------------------
# Fast path for database trajectories (numba): the same features as ``core.sketch`` computes
# for a sketched curve (arc-length resampling, Gaussian smoothing of 1.5 samples with the ends
# kept, re-spacing, the feature frame, monotone blocks with short runs merged, tangent angle
# and curvature per block), without the pen-specific cleaning (duplicate points, hooks) that a
# sampled trajectory does not need. ``tests/core/test_curves.py`` checks it against
# ``core.sketch.motion_curve_features``.

_SMOOTH_SIGMA = 1.5
_MIN_FRACTION = 0.04
MATCH_SIGMA = 6.0
"""Gaussian smoothing (samples of the 100-point curve) of the features S_m compares. Measured
with bench/curves.py (per-vertex jitter of 50-vertex curves, 150 curves): 1.5 (the sketch's
own smoothing) retrieved 0.72 / 0.35 / 0.17 at 1 / 3 / 5 % jitter, 3: 0.89 / 0.53 / 0.42,
5: 0.95 / 0.74 / 0.51, 6: 0.95 / 0.75 / 0.55, 8: 0.91 / 0.78 / 0.58 (MATCH_MIN_FRACTION 0.08);
6 with 0.12: 0.95 / 0.78 / 0.58 (DTW on 12 points: 0.96 / 0.65 / 0.45)."""
MATCH_MIN_FRACTION = 0.12
"""Blocks shorter than this fraction of the length are merged before S_m compares blocks."""


@njit(cache=True)
def _arc(xy):
    n = xy.shape[0]
    s = np.zeros(n)
    for i in range(1, n):
        s[i] = s[i - 1] + math.hypot(xy[i, 0] - xy[i - 1, 0], xy[i, 1] - xy[i - 1, 1])
    return s


@njit(cache=True)
def _resample(xy, n):
    s = _arc(xy)
    out = np.empty((n, 2))
    if s[-1] <= 0:
        for i in range(n):
            out[i] = xy[0]
        return out
    u = np.linspace(0.0, s[-1], n)
    out[:, 0] = np.interp(u, s, xy[:, 0])
    out[:, 1] = np.interp(u, s, xy[:, 1])
    return out


@njit(cache=True)
def _smooth(xy, sigma, keep_ends=True):
    n = xy.shape[0]
    if sigma <= 0 or n < 3:
        return xy.copy()
    r = int(4.0 * sigma + 0.5)  # scipy's truncate=4
    w = np.empty(2 * r + 1)
    for k in range(-r, r + 1):
        w[k + r] = math.exp(-0.5 * (k / sigma) ** 2)
    w /= w.sum()
    out = np.empty_like(xy)
    for i in range(n):
        ax = 0.0
        ay = 0.0
        for k in range(-r, r + 1):
            j = min(max(i + k, 0), n - 1)  # mode "nearest"
            ax += w[k + r] * xy[j, 0]
            ay += w[k + r] * xy[j, 1]
        out[i, 0] = ax
        out[i, 1] = ay
    if keep_ends:
        out[0] = xy[0]
        out[-1] = xy[-1]
    return out


@njit(cache=True)
def _blocks(al, min_fraction):
    """``core.sketch.monotone_blocks`` (same rules): returns blocks [b, 2], codes [b]."""
    n = al.shape[0] - 1
    dx = np.empty(n)
    dy = np.empty(n)
    seg = np.empty(n)
    for k in range(n):
        dx[k] = al[k + 1, 0] - al[k, 0]
        dy[k] = al[k + 1, 1] - al[k, 1]
        seg[k] = math.hypot(dx[k], dy[k])
    total = seg.sum()
    eps = 1e-9 + 1e-4 * total
    sx = np.zeros(n)
    sy = np.zeros(n)
    for k in range(n):
        if abs(dx[k]) > eps:
            sx[k] = 1.0 if dx[k] > 0 else -1.0
        if abs(dy[k]) > eps:
            sy[k] = 1.0 if dy[k] > 0 else -1.0
    for sgn in (sx, sy):
        first = -1
        for k in range(n):
            if sgn[k] != 0:
                first = k
                break
        if first < 0:
            sgn[:] = 1.0
            continue
        for k in range(first):
            sgn[k] = sgn[first]
        for k in range(first + 1, n):
            if sgn[k] == 0:
                sgn[k] = sgn[k - 1]
    rs = []
    re = []
    rc = []
    for k in range(n):
        if sy[k] > 0:
            c = 0 if sx[k] < 0 else 1
        else:
            c = 2 if sx[k] < 0 else 3
        if len(rc) > 0 and rc[-1] == c:
            re[-1] = k + 1
        else:
            rs.append(k)
            re.append(k + 1)
            rc.append(c)
    while len(rc) > 1:
        nr = len(rc)
        lens = np.empty(nr)
        for q in range(nr):
            lens[q] = seg[rs[q]:re[q]].sum()
        j = int(np.argmin(lens))
        if lens[j] >= min_fraction * total:
            break
        if j == 0:
            nb = 1
        elif j == nr - 1:
            nb = j - 1
        else:
            nb = j - 1 if lens[j - 1] >= lens[j + 1] else j + 1
        lo = min(j, nb)
        hi = max(j, nb)
        code = rc[nb]
        re[lo] = re[hi]
        rc[lo] = code
        rs.pop(hi)
        re.pop(hi)
        rc.pop(hi)
        k = 0
        while k < len(rc) - 1:
            if rc[k] == rc[k + 1]:
                re[k] = re[k + 1]
                rs.pop(k + 1)
                re.pop(k + 1)
                rc.pop(k + 1)
            else:
                k += 1
    b = len(rc)
    blocks = np.empty((b, 2), np.int64)
    codes = np.empty(b, np.int64)
    for q in range(b):
        blocks[q, 0] = rs[q]
        blocks[q, 1] = re[q]
        codes[q] = rc[q]
    return blocks, codes


@njit(cache=True)
def _grad_nonuniform(f, x):
    n = f.shape[0]
    g = np.empty(n)
    if n < 2:
        g[:] = 0.0
        return g
    g[0] = (f[1] - f[0]) / (x[1] - x[0])
    g[-1] = (f[-1] - f[-2]) / (x[-1] - x[-2])
    for i in range(1, n - 1):
        hs = x[i] - x[i - 1]
        hd = x[i + 1] - x[i]
        g[i] = (hs * hs * f[i + 1] + (hd * hd - hs * hs) * f[i] - hd * hd * f[i - 1]) / (hs * hd * (hd + hs))
    return g


@njit(cache=True)
def _features(al, blocks, m):
    """``core.sketch.block_features``: derivative, curvature [b, m], and the blocks' ends as arc
    fractions [b + 1]."""
    n = al.shape[0]
    s = _arc(al)
    total = max(s[-1], 1e-12)
    inc = True
    for i in range(n - 1):
        if not s[i + 1] - s[i] > 0:
            inc = False
    x = s if inc else np.arange(n).astype(np.float64)
    gx = _grad_nonuniform(al[:, 0], x)
    gy = _grad_nonuniform(al[:, 1], x)
    theta = np.empty(n)
    for i in range(n):
        theta[i] = math.atan2(gy[i], gx[i])
    for i in range(1, n):  # unwrap
        d = theta[i] - theta[i - 1]
        while d > math.pi:
            theta[i] -= 2 * math.pi
            d -= 2 * math.pi
        while d < -math.pi:
            theta[i] += 2 * math.pi
            d += 2 * math.pi
    one = np.arange(n).astype(np.float64)
    dth = _grad_nonuniform(theta, one)
    ds = _grad_nonuniform(s, one)
    kappa = np.empty(n)
    for i in range(n):
        kappa[i] = dth[i] / max(ds[i], 1e-12) * total
    b = blocks.shape[0]
    der = np.empty((b, m))
    cur = np.empty((b, m))
    bounds = np.empty(b + 1)
    for k in range(b):
        u = np.linspace(s[blocks[k, 0]], s[blocks[k, 1]], m)
        der[k] = np.interp(u, s, theta)
        cur[k] = np.interp(u, s, kappa)
        bounds[k] = s[blocks[k, 0]] / total
    bounds[b] = s[blocks[b - 1, 1]] / total if b > 0 else 1.0
    return der, cur, bounds


@njit(cache=True)
def _trajectory_features(xy, axes, n, m, sigma, min_fraction, match_sigma=0.0):
    even = _resample(xy, n)
    sm = _smooth(even, sigma)
    rs = _resample(sm, n)
    if match_sigma > 0:  # the matching scale (see matching_features)
        rs = _resample(_smooth(rs, match_sigma, False), n)
    al = np.empty((n, 2))
    for i in range(n):
        px = rs[i, 0] - xy[0, 0]
        py = -(rs[i, 1] - xy[0, 1])  # screen up
        al[i, 0] = px * axes[0, 0] + py * axes[0, 1]
        al[i, 1] = px * axes[1, 0] + py * axes[1, 1]
    blocks, codes = _blocks(al, min_fraction)
    der, cur, bounds = _features(al, blocks, m)
    return codes, der, cur, bounds


def trajectory_features(xy: np.ndarray, axes: np.ndarray, n: int = 100, samples_per_block: int = 8) -> CurveFeatures:
    """Features of a sampled trajectory ``[k, 2]`` (y down) in a curve frame's ``axes [2, 2]``
    (numba; the same features as :func:`curve_features` gives for a clean curve)."""
    xy = np.ascontiguousarray(xy, np.float64)
    codes, der, cur, bounds = _trajectory_features(xy, np.ascontiguousarray(axes, np.float64), int(n),
                                                   int(samples_per_block), _SMOOTH_SIGMA, _MIN_FRACTION)
    return CurveFeatures(codes, der, cur, bounds)


def matching_features(xy: np.ndarray, axes: np.ndarray, n: int = 100, samples_per_block: int = 8,
                      sketched: bool = False) -> CurveFeatures:
    """The features S_m compares: :func:`trajectory_features` at the matching scale
    (:data:`MATCH_SIGMA` samples of smoothing, blocks under :data:`MATCH_MIN_FRACTION` of the
    length merged), so that jitter at the scale of a curve's vertices makes neither blocks nor
    tangent noise (``bench/curves.py``). The ends are not pinned (at this scale a pinned end
    makes a kink whose curvature is noise). A raw curve first gets the sketch's own resampling
    and smoothing; ``sketched=True``: ``xy`` are a sketched curve's points, which had them."""
    xy = np.ascontiguousarray(xy, np.float64)
    codes, der, cur, bounds = _trajectory_features(xy, np.ascontiguousarray(axes, np.float64), int(n),
                                                   int(samples_per_block), 0.0 if sketched else _SMOOTH_SIGMA,
                                                   MATCH_MIN_FRACTION, MATCH_SIGMA)
    return CurveFeatures(codes, der, cur, bounds)


def sketch_matching_features(c: MotionCurve) -> CurveFeatures:
    """:func:`matching_features` of a sketched curve (its cleaned, resampled points in its own
    feature frame), cached on the curve object's id for the many candidates of one query."""
    key = id(c)
    hit = _SKETCH_CACHE.get(key)
    if hit is not None and hit[0] is c:
        return hit[1]
    m = c.derivative.shape[1] if c.derivative.ndim == 2 and c.derivative.shape[1] else 8
    f = matching_features(np.asarray(c.points, np.float64)[:, :2], np.asarray(c.axes), len(c.points), m, sketched=True)
    if len(_SKETCH_CACHE) > 64:
        _SKETCH_CACHE.clear()
    _SKETCH_CACHE[key] = (c, f)
    return f


_SKETCH_CACHE: dict = {}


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
