"""2D pose reconstruction from a stick-figure sketch, and motion / rotation curve features.

Yoo et al. 2013, section 4.2 and 5.3. The sketch is six body strokes in the fixed order
spine, head, arm, arm, leg, leg (plus optional ``motion`` and ``rotation`` strokes), in image
pixels with y DOWN. :func:`reconstruct` turns them into joint positions of the canonical
skeleton (``CANONICAL_NAMES``), with left/right unknown (``lr_known=False``): the first arm
stroke is labelled ``l_`` and the second ``r_`` only as a grouping.

How the joints are found (all distances relative to the spine's length ``L``):

- spine: its two ends are pelvis and collar; the collar is the end nearer the head stroke
  (strongest clue), the ends the arms start from, and away from where the legs start; with no
  other stroke, the upper end on screen. ``spine_lower``/``spine_upper`` sit at 1/3 and 2/3 of
  the spine's arc length.
- head: a loop (ends close together, or the stroke winds a full turn) gives the head as the
  fitted ellipse's centre and the neck where the line to the collar crosses the loop; a short
  open stroke is the neck-to-head bone: its end nearer the collar is the neck.
- arm (leg likewise, with pelvis and hip): the end nearer the collar (pelvis) is the
  shoulder (hip) end, so either drawing direction works; "nearer" also weighs how far the
  end lies along the spine (shoulders sit beside the collar, a hand on the chest below it). If that end starts at the collar
  (within ``ANCHOR_RADIUS * L``), the stroke includes the collar-to-shoulder segment and the
  shoulder is its first sharp corner close to the collar; otherwise the shoulder is the end
  point. The elbow (knee) is the sharp corner between shoulder and hand farthest from the
  shoulder-hand line; with no sharp corner, the point of a gentle but clear bend (farthest
  from that line, ``kind="bend"``), and for a straight stroke the middle of that part of
  the stroke (``kind="middle"``). The far end is the hand (foot).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import cv2
import numpy as np

from .skeleton import CANONICAL_INDEX, CANONICAL_NAMES, N_CANONICAL
from .strokes import (
    CleanStroke,
    StrokeError,
    arc_length,
    as_stroke_array,
    clean_stroke,
    find_corners,
    is_closed,
    point_at_fraction,
    point_at_length,
    resample,
)

BODY_ORDER: tuple[str, ...] = ("spine", "head", "arm", "arm", "leg", "leg")
CURVE_ROLES: tuple[str, ...] = ("motion", "rotation")
ROLES: tuple[str, ...] = ("spine", "head", "arm", "leg") + CURVE_ROLES

# Joints of the sketchanim.pose2d/1 document, plus the derived spine joints.
POSE2D_JOINTS: tuple[str, ...] = (
    "pelvis", "spine_lower", "spine_upper", "collar", "neck", "head",
    "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow", "r_hand",
    "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot",
)

# Thresholds, as fractions of the spine length L unless stated.
ANCHOR_RADIUS = 0.1          # a limb stroke starting this close to collar/pelvis includes that segment
# A shoulder (hip) corner lies at most this far from the collar (pelvis), along the stroke and
# in a straight line: an adult's collar-shoulder is ~0.4 L, pelvis-hip ~0.2 L, plus slack.
SHOULDER_MAX_DIST = {"arm": 0.65, "leg": 0.4}
SHOULDER_MAX_FRACTION = 0.42  # ... and within this fraction of the limb stroke's length
# Anchored stroke without a shoulder (hip) corner: the segment is seen end-on (or the stroke
# starts at the shoulder itself, close to the collar), so the joint is this far along.
DEFAULT_SHOULDER_DIST = {"arm": 0.3, "leg": 0.0}
CORNER_MIN_DEG = 25.0         # a "sharp angle" (turning angle) for elbows and knees
MIN_SPINE_PX = 2.0            # a shorter spine is degenerate
ALONG_SPINE_WEIGHT = 2.0      # limb direction: weight of an end's offset along the spine
SOFT_BEND_MIN = 0.04          # no sharp corner: a bend this far off the limb line (x its length) ...
SOFT_BEND_DEG = 8.0           # ... and turning at least this much is the elbow/knee


class SketchError(ValueError):
    """A sketch that cannot be reconstructed; the message names the stroke (index and role).

    Attributes
    ----------
    index : int or None
        0-based position of the offending stroke in the sketch, when one stroke is at fault.
    role : str or None
        Its role.
    """

    def __init__(self, message: str, index: int | None = None, role: str | None = None):
        super().__init__(message)
        self.index = index
        self.role = role


def _freeze_arrays(obj) -> None:
    """Make every ndarray field of a frozen dataclass read-only (results are shared, not copied)."""
    for name, v in vars(obj).items():
        if isinstance(v, np.ndarray):
            a = np.array(v)
            a.setflags(write=False)
            object.__setattr__(obj, name, a)


def _label(index: int, role: str) -> str:
    return f"stroke {index} ({role})"


@dataclass(frozen=True, eq=False)
class Stroke:
    """One pen stroke.

    Attributes
    ----------
    role : str
        One of ``ROLES``.
    points : float array [n, 4]
        ``(x, y, t, pressure)``: pixels (y down), seconds since the stroke began, 0..1.
    joint : str or None
        For ``motion``/``rotation`` strokes, the canonical joint it belongs to (None: nearest).
    """

    role: str
    points: np.ndarray
    joint: str | None = None

    def __post_init__(self):
        try:
            a = np.asarray(self.points, dtype=np.float64)
        except (TypeError, ValueError):
            raise SketchError(f"{self.role} stroke: points are not an array of numbers",
                              None, self.role) from None
        if a.ndim == 2 and a.shape[1] in (2, 3):
            a = np.hstack([a, np.zeros((len(a), 1)) if a.shape[1] == 2 else np.zeros((len(a), 0)),
                           np.ones((len(a), 1))])
        a = np.ascontiguousarray(a)
        a.setflags(write=False)
        object.__setattr__(self, "points", a)


@dataclass(frozen=True, eq=False)
class Sketch:
    """A ``sketchanim.sketch/1`` document in memory.

    Attributes
    ----------
    strokes : tuple of Stroke
        In drawing order.
    canvas : (int, int) or None
        Canvas width and height in pixels.
    time : float or None
        Time of this pose in a multi-pose query (seconds).
    """

    strokes: tuple[Stroke, ...]
    canvas: tuple[int, int] | None = None
    time: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "strokes", tuple(self.strokes))


@dataclass(frozen=True, eq=False)
class StrokeReport:
    """What reconstruction made of one stroke (for the canvas overlay and for debugging).

    Attributes
    ----------
    index : int
        Position of the stroke in the sketch.
    role : str
    group : str
        ``"l"``/``"r"`` for arms and legs (grouping only), ``""`` otherwise.
    reversed : bool
        The stroke was drawn towards the body (hand to shoulder, foot to hip, collar to
        pelvis for the spine, ...).
    anchored : bool
        Arm/leg stroke that includes the collar-to-shoulder (pelvis-to-hip) segment.
    kind : str
        Head: ``"loop"`` or ``"short"``; limbs: ``"corner"`` (elbow/knee at a sharp corner),
        ``"bend"`` (at a gentle bend) or ``"middle"`` (straight stroke); spine: ``""``.
    n_raw : int
        Raw points given.
    hooks : (int, int)
        Raw points cut as pen hooks at the start and end.
    corners : float array [c, 2]
        Sharp corners found (pixels), along the stroke in drawing order.
    corner_angles_deg : float array [c]
    points : float array [m, 2]
        The cleaned, resampled stroke (pixels, drawing order).
    """

    index: int
    role: str
    group: str = ""
    reversed: bool = False
    anchored: bool = False
    kind: str = ""
    n_raw: int = 0
    hooks: tuple[int, int] = (0, 0)
    corners: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    corner_angles_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def __post_init__(self):
        _freeze_arrays(self)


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


@dataclass(frozen=True, eq=False)
class SketchPose:
    """A reconstructed 2D pose.

    Attributes
    ----------
    positions : float array [18, 2]
        Joint positions in pixels (y down) in ``CANONICAL_NAMES`` order; NaN where absent.
    present : bool array [18]
        Which joints the sketch defined (partial sketches give partial poses).
    lr_known : bool
        Always False for sketches: ``l_``/``r_`` only group the strokes (first arm/leg = ``l_``).
    time : float or None
        The sketch's ``time``.
    strokes : tuple of StrokeReport
        Per body stroke, in sketch order.
    motion_curves : tuple of MotionCurve
    rotation_curves : tuple of RotationCurve
    """

    positions: np.ndarray
    present: np.ndarray
    lr_known: bool = False
    time: float | None = None
    strokes: tuple[StrokeReport, ...] = ()
    motion_curves: tuple[MotionCurve, ...] = ()
    rotation_curves: tuple[RotationCurve, ...] = ()

    def __post_init__(self):
        for name in ("positions", "present"):
            a = np.array(getattr(self, name))
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def joint(self, name: str) -> np.ndarray:
        """Position ``[2]`` of a present joint; KeyError naming it when absent."""
        i = CANONICAL_INDEX[name]
        if not self.present[i]:
            raise KeyError(f"joint {name!r} is not in this sketch")
        return self.positions[i].copy()

    @property
    def joints(self) -> dict[str, tuple[float, float]]:
        """Present joints: name -> (x, y) pixels."""
        return {n: (float(self.positions[i, 0]), float(self.positions[i, 1]))
                for i, n in enumerate(CANONICAL_NAMES) if self.present[i]}

    def to_pose2d(self):
        """The same pose as the matcher's :class:`sketchanim.core.pose2d.Pose2D`."""
        from .pose2d import Pose2D  # the matcher's query type; imported late, only when asked

        return Pose2D(self.positions, self.present, self.lr_known, self.time)

    def to_pose2d_dict(self) -> dict:
        """The ``sketchanim.pose2d/1`` JSON document (plain Python types).

        Holds every present joint, the spine joints included (they follow a curved spine
        stroke, which a reader deriving them from pelvis and collar could not know).
        """
        doc = {"format": "sketchanim.pose2d/1",
               "joints": {n: list(xy) for n, xy in self.joints.items()},
               "lr_known": bool(self.lr_known)}
        if self.time is not None:
            doc["time"] = float(self.time)
        return doc


# ----------------------------------------------------------------------------- input handling


def _normalise_input(strokes) -> tuple[list[tuple[int, str, object, str | None]], float | None]:
    """Accept a Sketch, Strokes, (role, points) pairs, or bare arrays in the fixed body order."""
    time = None
    if isinstance(strokes, Sketch):
        time = strokes.time
        strokes = strokes.strokes
    out = []
    for i, s in enumerate(strokes):
        if isinstance(s, Stroke):
            out.append((i, s.role, s.points, s.joint))
        elif isinstance(s, tuple) and len(s) in (2, 3) and isinstance(s[0], str):
            out.append((i, s[0], s[1], s[2] if len(s) == 3 else None))
        elif isinstance(s, dict):
            out.append((i, s.get("role"), s.get("points"), s.get("joint")))
        else:
            if i >= len(BODY_ORDER):
                raise SketchError(f"stroke {i}: a stroke without a role beyond the six body "
                                  "strokes (give motion/rotation strokes a role)", i, None)
            out.append((i, BODY_ORDER[i], s, None))
    for i, role, _, joint in out:
        if role not in ROLES:
            raise SketchError(f"stroke {i}: unknown role {role!r} (expected one of "
                              f"{', '.join(ROLES)})", i, role)
        if joint is not None and joint not in CANONICAL_INDEX:
            raise SketchError(f"{_label(i, role)}: unknown joint {joint!r}", i, role)
    return out, time


def _clean(i: int, role: str, pts, **kw) -> CleanStroke:
    try:
        return clean_stroke(pts, name=_label(i, role), **kw)
    except StrokeError as e:
        raise SketchError(str(e), i, role) from None


# ----------------------------------------------------------------------------- reconstruction


def reconstruct(strokes, *, allow_partial: bool = False) -> SketchPose:
    """Reconstruct the 2D pose of a stick-figure sketch (paper section 4.2).

    Parameters
    ----------
    strokes : Sketch, or sequence of Stroke / ``(role, points[, joint])`` / bare ``[n, 4]`` arrays
        Body strokes in the fixed order spine, head, arm, arm, leg, leg (bare arrays take
        their roles from that order), optionally followed by ``motion`` and ``rotation``
        strokes. Points are ``(x, y, t, pressure)`` in pixels, y down.
    allow_partial : bool
        False (default): all six body strokes are required. True: any subset that contains
        the spine gives a partial pose (e.g. spine + head + one arm, while drawing).

    Returns
    -------
    SketchPose

    Raises
    ------
    SketchError
        Naming the stroke (index and role): a dot, a two-point stroke, NaN coordinates, a
        zero-length spine, a missing or surplus body stroke, an unknown role or joint.
    """
    items, time = _normalise_input(strokes)
    by_role: dict[str, list[tuple[int, object, str | None]]] = {r: [] for r in ROLES}
    for i, role, pts, joint in items:
        by_role[role].append((i, pts, joint))
    limits = {"spine": 1, "head": 1, "arm": 2, "leg": 2}
    for role, lim in limits.items():
        if len(by_role[role]) > lim:
            i = by_role[role][lim][0]
            raise SketchError(f"{_label(i, role)}: a sketch has at most {lim} {role} "
                              f"stroke{'s' if lim > 1 else ''}, this is number {lim + 1}", i, role)
    if not by_role["spine"]:
        raise SketchError("stroke 0 (spine) is missing: every sketch starts with the spine",
                          0, "spine")
    if not allow_partial:
        counts = {r: 0 for r in limits}
        for k, role in enumerate(BODY_ORDER):
            counts[role] += 1
            if counts[role] > len(by_role[role]):
                n_body = sum(len(by_role[r]) for r in limits)
                raise SketchError(f"stroke {k} ({role}) is missing: a sketch needs the six body "
                                  f"strokes spine, head, arm, arm, leg, leg (got {n_body})",
                                  k, role)

    pos = np.full((N_CANONICAL, 2), np.nan)
    reports: dict[int, StrokeReport] = {}

    def put(name, xy):
        pos[CANONICAL_INDEX[name]] = xy

    # Clean every body stroke first: errors surface in stroke order.
    si, spts, _ = by_role["spine"][0]
    spine = _clean(si, "spine", spts)
    head = None
    if by_role["head"]:
        hi, hpts, _ = by_role["head"][0]
        try:
            raw = as_stroke_array(hpts, _label(hi, "head"))
        except StrokeError as e:
            raise SketchError(str(e), hi, "head") from None
        loop = _is_loop(raw)
        head = (hi, _clean(hi, "head", hpts, hooks=not loop, smooth_sigma=1.0), loop)
    limbs = {}
    for role in ("arm", "leg"):
        limbs[role] = [(i, _clean(i, role, p)) for i, p, _ in by_role[role]]

    s_xy = spine.points
    chord = float(np.hypot(*(s_xy[-1] - s_xy[0])))
    if spine.length < MIN_SPINE_PX or chord < MIN_SPINE_PX:
        raise SketchError(f"{_label(si, 'spine')}: zero-length spine (its ends are "
                          f"{chord:.2g} px apart); draw it from pelvis to collar", si, "spine")
    L = chord

    # Which end of the spine is the collar? Positive evidence means the last point.
    a, b = s_xy[0], s_xy[-1]
    score = 0.0
    if head is not None:
        hc = head[1].points.mean(axis=0)
        score += 3.0 * (np.hypot(*(a - hc)) - np.hypot(*(b - hc))) / L
    for role, sign in (("arm", 1.0), ("leg", -1.0)):
        for _, cs in limbs[role]:
            ends = cs.points[[0, -1]]
            da = np.hypot(*(ends - a).T).min()
            db = np.hypot(*(ends - b).T).min()
            score += sign * (da - db) / L
    if score == 0.0:
        score = a[1] - b[1]  # nothing else to go by: the collar is the upper end on screen
    spine_reversed = score < 0  # drawn collar -> pelvis
    s_up = s_xy[::-1] if spine_reversed else s_xy  # pelvis -> collar
    pelvis, collar = s_up[0].copy(), s_up[-1].copy()
    put("pelvis", pelvis)
    put("collar", collar)
    put("spine_lower", point_at_fraction(s_up, 1 / 3))
    put("spine_upper", point_at_fraction(s_up, 2 / 3))
    reports[si] = StrokeReport(si, "spine", reversed=bool(spine_reversed), n_raw=spine.n_raw,
                               hooks=spine.hooks, points=s_xy)

    if head is not None:
        hi, hs, loop = head
        h_xy = hs.points
        if loop:
            centre, radius = _loop_centre(h_xy)
            to_c = collar - centre
            dc = float(np.hypot(*to_c))
            neck = centre + to_c / dc * min(radius, dc) if dc > 0 else centre.copy()
            kind, rev = "loop", False
        else:
            d0 = np.hypot(*(h_xy[0] - collar))
            d1 = np.hypot(*(h_xy[-1] - collar))
            rev = d1 < d0
            neck, centre = (h_xy[-1], h_xy[0]) if rev else (h_xy[0], h_xy[-1])
            kind = "short"
        put("head", centre)
        put("neck", neck)
        reports[hi] = StrokeReport(hi, "head", reversed=bool(rev), kind=kind, n_raw=hs.n_raw,
                                   hooks=hs.hooks, points=h_xy)

    names = {"arm": ("shoulder", "elbow", "hand"), "leg": ("hip", "knee", "foot")}
    for role in ("arm", "leg"):
        anchor = collar if role == "arm" else pelvis
        for k, (i, cs) in enumerate(limbs[role]):
            group = "lr"[k]
            j0, j1, j2, rep = _limb(i, role, group, cs, anchor, L, (collar - pelvis) / L)
            n0, n1, n2 = (f"{group}_{n}" for n in names[role])
            put(n0, j0)
            put(n1, j1)
            put(n2, j2)
            reports[i] = rep

    present = np.isfinite(pos).all(axis=1)

    motion, rotation = [], []
    for i, role, pts, joint in items:
        if role not in CURVE_ROLES:
            continue
        if role == "motion":
            motion.append(motion_curve(pts, pos, present, joint=joint, name=_label(i, role)))
        else:
            rotation.append(rotation_curve(pts, pos, present, joint=joint, name=_label(i, role)))

    return SketchPose(positions=pos, present=present, lr_known=False, time=time,
                      strokes=tuple(reports[k] for k in sorted(reports)),
                      motion_curves=tuple(motion), rotation_curves=tuple(rotation))


def _is_loop(raw: np.ndarray) -> bool:
    """A head loop: the ends meet, or the stroke winds (nearly) a full turn."""
    xy = raw[:, :2]
    if len(xy) < 4:
        return False
    if is_closed(xy, 0.3):
        return True
    even = resample(xy, 64)
    d = np.diff(even, axis=0)
    ang = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return abs(ang[-1] - ang[0]) > 1.5 * np.pi


def _loop_centre(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre ``[2]`` and mean radius of a head loop (ellipse fit; mean as a fallback)."""
    centre = xy.mean(axis=0)
    if len(xy) >= 5:
        try:
            (cx, cy), (w, h), _ = cv2.fitEllipse(xy.astype(np.float32))
            c = np.array([cx, cy])
            ext = np.ptp(xy, axis=0).max()
            if np.isfinite(c).all() and max(w, h) < 3 * ext and np.hypot(*(c - centre)) < ext:
                centre = c
        except cv2.error:
            pass
    radius = float(np.hypot(*(xy - centre).T).mean())
    return centre, radius


def _proximity(e: np.ndarray, anchor: np.ndarray, axis: np.ndarray) -> float:
    """Distance of a stroke end from the collar/pelvis, plus its offset along the spine axis."""
    d = e - anchor
    return float(np.hypot(*d) + ALONG_SPINE_WEIGHT * abs(d @ axis))


def _limb(i: int, role: str, group: str, cs: CleanStroke, anchor: np.ndarray, L: float,
          axis: np.ndarray):
    """Shoulder/elbow/hand (hip/knee/foot) of one limb stroke; see the module docstring.

    ``axis`` is the unit spine direction (pelvis to collar) in pixels.
    """
    xy = cs.points
    # The end nearer the collar (pelvis) is the shoulder (hip), where "nearer" also counts how
    # far the end lies along the spine: shoulders sit beside the collar, at its height, while a
    # hand resting on the chest lies down the spine (hips and a folded-back foot likewise).
    rev = _proximity(xy[-1], anchor, axis) < _proximity(xy[0], anchor, axis)
    p = xy[::-1] if rev else xy  # proximal -> distal
    corners = find_corners(p, min_angle_deg=CORNER_MIN_DEG)
    s = arc_length(p)
    total = s[-1]
    anchored = np.hypot(*(p[0] - anchor)) < ANCHOR_RADIUS * L
    start_i = 0
    rest = list(range(len(corners.index)))
    if anchored:
        # Only the first corner along the stroke can be the shoulder, and only close to the collar.
        ci = int(corners.index[0]) if rest else -1
        if (ci >= 0 and np.hypot(*(p[ci] - anchor)) < SHOULDER_MAX_DIST[role] * L
                and corners.fraction[0] < SHOULDER_MAX_FRACTION
                and s[ci] < SHOULDER_MAX_DIST[role] * L):
            start_i = ci
            rest = rest[1:]
            shoulder = p[start_i].copy()
        else:
            # Collinear collar segment (or the shoulder seen end-on): a fixed short way in,
            # never beyond 40% of the way to the first corner.
            lim = s[corners.index[0]] * 0.4 if rest else total * 0.25
            u = min(DEFAULT_SHOULDER_DIST[role] * L, lim)
            shoulder = point_at_length(p, u)
            start_i = int(np.searchsorted(s, u))
    else:
        shoulder = p[0].copy()
    hand = p[-1].copy()
    if rest:
        # Of several sharp corners, the elbow is the one farthest from the shoulder-hand line:
        # for a bent limb that is the bend itself, while wobble near an end stays close to it.
        chord = hand - shoulder
        cn = max(float(np.hypot(*chord)), 1e-9)

        def off(c):
            q = p[corners.index[c]] - shoulder
            return abs(chord[0] * q[1] - chord[1] * q[0]) / cn

        best = max(rest, key=off)
        elbow = p[corners.index[best]].copy()
        kind = "corner"
    else:
        elbow, kind = _soft_bend(p[start_i:], shoulder, hand)
        if elbow is None:
            mid = 0.5 * (s[start_i] + total)
            elbow = point_at_length(p, mid)
    rep = StrokeReport(i, role, group=group, reversed=bool(rev), anchored=bool(anchored),
                       kind=kind, n_raw=cs.n_raw, hooks=cs.hooks,
                       corners=xy[np.sort(len(p) - 1 - corners.index) if rev else corners.index],
                       corner_angles_deg=np.rad2deg(corners.angle[::-1] if rev else corners.angle),
                       points=xy)
    return shoulder, elbow, hand, rep


def _soft_bend(p: np.ndarray, shoulder: np.ndarray, hand: np.ndarray):
    """A gentle but clear bend: the point farthest from the shoulder-hand line.

    Used when no corner is sharp enough. A drawn limb bent by a few degrees still has its
    elbow where the stroke leaves the straight line most; the middle of the stroke (the
    paper's fallback) is only right when both segments are drawn equally long. The bend
    counts when it deviates by ``SOFT_BEND_MIN`` of the line's length and turns by at least
    ``SOFT_BEND_DEG`` measured with long chords; otherwise ``(None, "middle")``.
    """
    chord = hand - shoulder
    cn = float(np.hypot(*chord))
    if cn <= 0 or len(p) < 5:
        return None, "middle"
    q = p - shoulder
    dev = np.abs(chord[0] * q[:, 1] - chord[1] * q[:, 0]) / cn
    i = int(np.argmax(dev))
    if dev[i] < SOFT_BEND_MIN * cn or i in (0, len(p) - 1):
        return None, "middle"
    a, b = p[i] - shoulder, hand - p[i]
    na, nb = np.hypot(*a), np.hypot(*b)
    if na < 0.07 * cn or nb < 0.07 * cn:
        return None, "middle"
    ang = np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1, 1)))
    if ang < SOFT_BEND_DEG:
        return None, "middle"
    return p[i].copy(), "bend"


# ----------------------------------------------------------------------------- curves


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
