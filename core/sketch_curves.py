"""Motion and rotation curve features of a sketch (Yoo et al. 2013, section 5.3).

A sketched ``motion`` curve becomes a :class:`MotionCurve`: resampled and smoothed, expressed in
its own feature frame (PCA axes, y up), split into blocks monotone in x and y, with the tangent
direction and curvature sampled per block. A ``rotation`` curve becomes a
:class:`RotationCurve`: a fitted ellipse read as a projected circle (rotation axis and swept
angle). Points are image pixels with y DOWN.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .skeleton import CANONICAL_NAMES
from .sketch_types import SketchError, _freeze_arrays
from .strokes import StrokeError, arc_length, clean_stroke


@dataclass(frozen=True, eq=False)
class MotionCurve:
    """Features of a sketched motion curve (paper section 5.3).

    Coordinates: ``points`` are image pixels (y down). The feature frame is y UP (screen up):
    origin at the first sample, x along the curve's principal axis, oriented so that the
    curve's end lies at x >= 0, y the principal axis turned 90 degrees counter-clockwise.

    Attributes
    ----------
    joint : str
        Canonical joint the curve belongs to.
    joint_given : bool
        True when the sketch named it, False when it was the nearest to the bounding-box centre.
    points : float array [n, 2]
        Resampled, smoothed curve in pixels (y down), n = 100 by default.
    origin : float array [2]
        First sample, pixels (y down).
    axes : float array [2, 2]
        Rows: the frame's x and y unit axes in y-up screen coordinates ``(x, -y_image)``.
    aligned : float array [n, 2]
        ``points`` in the feature frame (pixels, y up).
    length : float
        Arc length in pixels.
    blocks : int array [b, 2]
        ``[start, end]`` sample indices (inclusive) of each monotone block.
    codes : int array [b]
        Direction of each block: ``UP_LEFT``, ``UP_RIGHT``, ``DOWN_LEFT``, ``DOWN_RIGHT``.
    derivative : float array [b, m]
        Tangent direction (radians, in the feature frame) at ``m`` evenly spaced samples per block.
    curvature : float array [b, m]
        Signed curvature at those samples times the curve's length (dimensionless, so the same
        curve drawn larger has the same values).
    """

    joint: str
    joint_given: bool
    points: np.ndarray
    origin: np.ndarray
    axes: np.ndarray
    aligned: np.ndarray
    length: float
    blocks: np.ndarray
    codes: np.ndarray
    derivative: np.ndarray
    curvature: np.ndarray

    def __post_init__(self):
        _freeze_arrays(self)

    def to_frame(self, xy: np.ndarray) -> np.ndarray:
        """Express other image points ``[k, 2]`` (pixels, y down) in this curve's feature frame."""
        return to_frame(xy, self.origin, self.axes)


@dataclass(frozen=True, eq=False)
class RotationCurve:
    """Features of a sketched rotation curve: an arc of a projected circle (section 5.3).

    Attributes
    ----------
    joint : str
    joint_given : bool
    points : float array [n, 2]
        Resampled, smoothed curve in pixels (y down).
    centre : float array [2]
        Centre of the fitted ellipse, pixels (y down).
    radii : float array [2]
        Major and minor radius (pixels), major >= minor.
    axis_angle : float
        Direction of the major axis on screen, radians counter-clockwise from screen-right in
        y-up screen coordinates, in [0, pi).
    tilt : float
        ``arccos(minor / major)``: angle between the circle's plane normal (the rotation axis)
        and the viewing direction, radians.
    normals : float array [2, 3]
        The two possible unit rotation axes in camera coordinates (x right, y up, z towards
        the viewer); they differ in the sign of the tilt (a projected ellipse cannot tell).
        Each is oriented so that the drawn direction is a positive (right-handed) rotation.
    angle : float
        Swept angle (radians) measured on the unprojected circle from the first to the last
        sample; positive = counter-clockwise on screen. Can exceed 2 pi for several turns.
    """

    joint: str
    joint_given: bool
    points: np.ndarray
    centre: np.ndarray
    radii: np.ndarray
    axis_angle: float
    tilt: float
    normals: np.ndarray
    angle: float

    def __post_init__(self):
        _freeze_arrays(self)


UP_LEFT, UP_RIGHT, DOWN_LEFT, DOWN_RIGHT = 0, 1, 2, 3
DIRECTION_NAMES = ("up-left", "up-right", "down-left", "down-right")


def nearest_joint(point: np.ndarray, positions: np.ndarray, present: np.ndarray) -> str:
    """Name of the present joint nearest to ``point`` ``[2]`` (positions ``[18, 2]``)."""
    d = np.where(present, np.hypot(*(positions - point).T), np.inf)
    if not np.isfinite(d).any():
        raise SketchError("no joint to attach a curve to")
    return CANONICAL_NAMES[int(np.argmin(d))]


def _curve_points(pts, name: str, n: int) -> np.ndarray:
    try:
        cs = clean_stroke(pts, n=n, smooth_sigma=1.5, name=name)
    except StrokeError as e:
        raise SketchError(str(e)) from None
    if cs.length <= 0:
        raise SketchError(f"{name}: zero-length curve")
    return cs.points


def to_frame(xy: np.ndarray, origin: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Image points ``[k, 2]`` (pixels, y down) in a feature frame (origin pixels, axes y-up)."""
    d = np.asarray(xy, dtype=np.float64) - origin
    d = d * np.array([1.0, -1.0])  # screen up
    return d @ axes.T


def curve_frame(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PCA frame of a curve ``[n, 2]`` (pixels, y down): origin (first point) and axes ``[2, 2]``.

    Axis 0 is the principal direction, oriented so that the last point has x >= 0; axis 1 is
    axis 0 turned 90 degrees counter-clockwise (on screen). Axes are in y-up coordinates.
    """
    up = xy * np.array([1.0, -1.0])
    c = up - up.mean(axis=0)
    w, v = np.linalg.eigh(c.T @ c)
    e1 = v[:, np.argmax(w)]
    if (up[-1] - up[0]) @ e1 < 0:
        e1 = -e1
    e2 = np.array([-e1[1], e1[0]])
    return xy[0].astype(np.float64).copy(), np.stack([e1, e2])


def monotone_blocks(aligned: np.ndarray, min_fraction: float = 0.04) -> tuple[np.ndarray, np.ndarray]:
    """Split a curve ``[n, 2]`` (feature frame, y up) into blocks monotone in x and in y.

    Blocks shorter than ``min_fraction`` of the arc length are merged into a neighbour (pen
    jitter must not create blocks).

    Returns
    -------
    blocks : int array [b, 2]
        Inclusive ``[start, end]`` sample indices; consecutive blocks share their boundary.
    codes : int array [b]
        ``UP_LEFT`` (0), ``UP_RIGHT`` (1), ``DOWN_LEFT`` (2), ``DOWN_RIGHT`` (3).
    """
    d = np.diff(aligned, axis=0)
    n = len(d)
    if n == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    seg = np.hypot(*d.T)
    total = seg.sum()
    eps = 1e-9 + 1e-4 * total
    sx, sy = np.sign(np.where(np.abs(d[:, 0]) > eps, d[:, 0], 0)), np.sign(
        np.where(np.abs(d[:, 1]) > eps, d[:, 1], 0))
    # A flat stretch keeps the previous sign (first nonzero sign fills the start).
    for sgn in (sx, sy):
        nz = np.flatnonzero(sgn)
        if nz.size == 0:
            sgn[:] = 1
            continue
        sgn[: nz[0]] = sgn[nz[0]]
        for k in range(nz[0] + 1, n):
            if sgn[k] == 0:
                sgn[k] = sgn[k - 1]
    code = np.where(sy > 0, np.where(sx < 0, UP_LEFT, UP_RIGHT), np.where(sx < 0, DOWN_LEFT, DOWN_RIGHT))
    runs = []  # [start_seg, end_seg_exclusive, code]
    for k in range(n):
        if runs and runs[-1][2] == code[k]:
            runs[-1][1] = k + 1
        else:
            runs.append([k, k + 1, int(code[k])])
    # Merge short runs into their longer neighbour, shortest first.
    while len(runs) > 1:
        lens = [seg[r[0]:r[1]].sum() for r in runs]
        j = int(np.argmin(lens))
        if lens[j] >= min_fraction * total:
            break
        if j == 0:
            nb = 1
        elif j == len(runs) - 1:
            nb = j - 1
        else:
            nb = j - 1 if lens[j - 1] >= lens[j + 1] else j + 1
        lo, hi = min(j, nb), max(j, nb)
        runs[lo] = [runs[lo][0], runs[hi][1], runs[nb][2]]
        del runs[hi]
        # Neighbours with equal codes fuse.
        k = 0
        while k < len(runs) - 1:
            if runs[k][2] == runs[k + 1][2]:
                runs[k][1] = runs[k + 1][1]
                del runs[k + 1]
            else:
                k += 1
    blocks = np.array([[r[0], r[1]] for r in runs], dtype=np.int64)
    return blocks, np.array([r[2] for r in runs], dtype=np.int64)


def block_features(aligned: np.ndarray, blocks: np.ndarray, m: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Tangent direction and curvature at ``m`` samples per block.

    Parameters
    ----------
    aligned : float array [n, 2]
        Curve in its feature frame.
    blocks : int array [b, 2]
        From :func:`monotone_blocks`.

    Returns
    -------
    derivative : float array [b, m]
        Tangent angle (radians) in the feature frame.
    curvature : float array [b, m]
        Signed curvature times the whole curve's arc length (dimensionless).
    """
    s = arc_length(aligned)
    total = max(s[-1], 1e-12)
    d = np.gradient(aligned, s if np.all(np.diff(s) > 0) else np.arange(len(s)), axis=0)
    theta = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    ds = np.gradient(s) if len(s) > 1 else np.ones(1)
    kappa = np.gradient(theta) / np.maximum(ds, 1e-12) * total
    der = np.zeros((len(blocks), m))
    cur = np.zeros((len(blocks), m))
    for k, (a, b) in enumerate(blocks):
        u = np.linspace(s[a], s[b], m)
        der[k] = np.interp(u, s, theta)
        cur[k] = np.interp(u, s, kappa)
    return der, cur


def motion_curve_features(xy, n: int = 100, samples_per_block: int = 8,
                          frame: tuple[np.ndarray, np.ndarray] | None = None,
                          name: str = "motion curve") -> tuple:
    """Features of any 2D curve (a sketched one, or a projected joint trajectory).

    Parameters
    ----------
    xy : array [k, 2+]
        Curve in pixels (y down); extra columns are ignored.
    n : int
        Resampled length (about 100 in the paper).
    frame : (origin [2], axes [2, 2]) or None
        Express the curve in this frame (e.g. the sketched curve's) instead of its own PCA frame.

    Returns
    -------
    (points [n, 2], origin [2], axes [2, 2], aligned [n, 2], length, blocks [b, 2], codes [b],
    derivative [b, m], curvature [b, m])
    """
    pts = _curve_points(np.asarray(xy, dtype=np.float64)[:, :2], name, n)
    origin, axes = curve_frame(pts) if frame is None else (np.asarray(frame[0], float),
                                                           np.asarray(frame[1], float))
    aligned = to_frame(pts, origin, axes)
    blocks, codes = monotone_blocks(aligned)
    der, cur = block_features(aligned, blocks, samples_per_block)
    return pts, origin, axes, aligned, float(arc_length(pts)[-1]), blocks, codes, der, cur


def motion_curve(points, positions: np.ndarray, present: np.ndarray, joint: str | None = None,
                 n: int = 100, samples_per_block: int = 8, name: str = "motion curve") -> MotionCurve:
    """A sketched motion curve's :class:`MotionCurve`; the joint defaults to the one nearest
    the centre of the curve's bounding box (``positions [18, 2]``, ``present [18]``)."""
    raw = np.asarray(points, dtype=np.float64)
    pts, origin, axes, aligned, length, blocks, codes, der, cur = motion_curve_features(
        raw, n, samples_per_block, name=name)
    given = joint is not None
    if not given:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        joint = nearest_joint(0.5 * (lo + hi), positions, present)
    return MotionCurve(joint, given, pts, origin, axes, aligned, length, blocks, codes, der, cur)


def rotation_curve(points, positions: np.ndarray, present: np.ndarray, joint: str | None = None,
                   n: int = 100, name: str = "rotation curve") -> RotationCurve:
    """A sketched rotation curve's :class:`RotationCurve` (ellipse radii, axis and angle).

    The ellipse comes from a least-squares fit (``cv2.fitEllipse``) when that is sound, else
    from PCA (a full turn sampled evenly has variance r^2/2 along each axis). The joint
    defaults to the one nearest the ellipse centre.
    """
    pts = _curve_points(np.asarray(points, dtype=np.float64)[:, :2], name, n)
    up = pts * np.array([1.0, -1.0])
    ext = float(np.ptp(pts, axis=0).max())
    centre_up = None
    if len(up) >= 5:
        try:
            (cx, cy), (w, h), ang = cv2.fitEllipse(up.astype(np.float32))
            if (np.isfinite([cx, cy, w, h]).all() and min(w, h) > 1e-6
                    and max(w, h) < 4 * ext):
                centre_up = np.array([cx, cy])
                # OpenCV: width is along `ang` degrees (from x towards y in its coordinates).
                a = np.deg2rad(ang)
                ax_w = np.array([np.cos(a), np.sin(a)])
                if w >= h:
                    radii, major = np.array([w, h]) / 2, ax_w
                else:
                    radii, major = np.array([h, w]) / 2, np.array([-ax_w[1], ax_w[0]])
        except cv2.error:
            centre_up = None
    if centre_up is None:
        centre_up = up.mean(axis=0)
        c = up - centre_up
        wv, v = np.linalg.eigh(c.T @ c / len(c))
        order = np.argsort(wv)[::-1]
        radii = np.sqrt(2 * np.maximum(wv[order], 0))
        major = v[:, order[0]]
    if radii[0] <= 0:
        raise SketchError(f"{name}: degenerate rotation curve (no extent)")
    minor_dir = np.array([-major[1], major[0]])
    axis_angle = float(np.arctan2(major[1], major[0]) % np.pi)
    ratio = float(np.clip(radii[1] / radii[0], 0.0, 1.0))
    tilt = float(np.arccos(ratio))
    # Unproject to a circle: coordinates along the axes, the minor one stretched.
    rel = up - centre_up
    u = rel @ major / radii[0]
    # A circle seen nearly edge-on is a line: stretching its noise by 1/ratio would invent
    # turns, so the stretch is capped at 20x.
    v = rel @ minor_dir / max(radii[1], 0.05 * radii[0])
    phi = np.unwrap(np.arctan2(v, u))
    angle = float(phi[-1] - phi[0])
    # Normal of the circle's plane in camera coordinates: tilted from the view axis (z) about
    # the major axis by +-tilt; oriented so the drawn direction is a positive rotation.
    z = np.cos(tilt)
    normals = np.array([[minor_dir[0] * np.sin(tilt) * sg, minor_dir[1] * np.sin(tilt) * sg, z]
                        for sg in (1.0, -1.0)])
    if angle < 0:
        normals = -normals
    centre = centre_up * np.array([1.0, -1.0])
    given = joint is not None
    if not given:
        joint = nearest_joint(centre, positions, present)
    return RotationCurve(joint, given, pts, centre, np.asarray(radii, float), axis_angle, tilt,
                         normals, angle)
