"""Reconstruction of the 2D pose from a stick-figure sketch (Yoo et al. 2013, section 4.2).

The sketch is six body strokes in the fixed order spine, head, arm, arm, leg, leg (plus
optional ``motion`` and ``rotation`` strokes), in image pixels with y DOWN. :func:`reconstruct` turns them into joint positions of the canonical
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
- limb thresholds are fractions of a yardstick ``Y = max(L, FIGURE_SCALE x D)``, D the
  diagonal of the bounding box of all body strokes (a spine seen end-on is short while the
  limbs are not).
- arm (leg likewise, with pelvis and hip): the end nearer the collar (pelvis) is the
  shoulder (hip) end, so either drawing direction works; "nearer" also weighs how far the
  end lies along the spine (shoulders sit beside the collar, a hand on the chest below it),
  ends about equally near keep the drawing direction (``DRAW_OUTWARDS_MARGIN``), and the two
  arms (legs) are read together: the reading whose shoulders (hips) lie on either side of the
  collar (pelvis) wins (``SHOULDER_SYMMETRY``). If that end starts at the collar (within
  ``ANCHOR_RADIUS * Y``), the stroke includes the collar-to-shoulder segment and the shoulder
  is its first sharp corner close to the collar (within ``SHOULDER_MAX_FRACTION`` of the
  stroke; ``SHOULDER_MAX_FRACTION_TWO`` when a second corner follows, or when the stroke is
  straight before that corner and bends after it); otherwise the shoulder is the end point.
  The elbow (knee) is the sharp corner between shoulder and hand farthest from the
  shoulder-hand line; with no sharp corner, the point of a gentle but clear bend (farthest
  from that line, ``kind="bend"``), and for a straight stroke the middle of that part of
  the stroke (``kind="middle"``). The far end is the hand (foot).
"""

from __future__ import annotations

import cv2
import numpy as np

from .skeleton import CANONICAL_INDEX, N_CANONICAL
from .sketch_curves import motion_curve, rotation_curve
from .sketch_types import BODY_ORDER, CURVE_ROLES, ROLES, Sketch, SketchError, SketchPose, Stroke, StrokeReport, _label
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

# Thresholds, as fractions of the spine length L, or of the limbs' yardstick Y (below) where stated.
ANCHOR_RADIUS = 0.1          # (Y) a limb stroke starting this close to collar/pelvis includes that segment
# (Y) A shoulder (hip) corner lies at most this far from the collar (pelvis), along the stroke
# and in a straight line: an adult's collar-shoulder is ~0.4 L, pelvis-hip ~0.2 L, plus slack.
SHOULDER_MAX_DIST = {"arm": 0.65, "leg": 0.4}
SHOULDER_MAX_FRACTION = 0.42  # ... and within this fraction of the limb stroke's length
# (Y) Anchored stroke without a shoulder (hip) corner: the segment is seen end-on (or the
# stroke starts at the shoulder itself, close to the collar), so the joint is this far along.
DEFAULT_SHOULDER_DIST = {"arm": 0.3, "leg": 0.0}
CORNER_MIN_DEG = 25.0         # a "sharp angle" (turning angle) for elbows and knees
MIN_SPINE_PX = 2.0            # a shorter spine is degenerate
ALONG_SPINE_WEIGHT = 2.0      # limb direction: weight of an end's offset along the spine
SOFT_BEND_MIN = 0.04          # no sharp corner: a bend this far off the limb line (x its length) ...
SOFT_BEND_DEG = 8.0           # ... and turning at least this much is the elbow/knee
# The limb thresholds above (ANCHOR_RADIUS, SHOULDER_MAX_DIST, DEFAULT_SHOULDER_DIST) are
# fractions of the yardstick Y = max(L, FIGURE_SCALE x D), D the diagonal of the bounding box
# of all body strokes: a spine seen end-on (camera above, figure bent towards the viewer) is
# short on screen while the limbs are not, and L alone then rejects every shoulder corner.
# 0 gives Y = L.
FIGURE_SCALE = 0.4
# An anchored stroke with two or more sharp corners: its first corner is the shoulder (hip)
# when it lies within this fraction of the stroke (the elbow comes after it).
SHOULDER_MAX_FRACTION_TWO = 0.6
# A limb stroke whose ends are about equally near the collar (pelvis) -- their proximity
# differs by less than this x Y -- starts at the body: people draw limbs outwards.
DRAW_OUTWARDS_MARGIN = 0.15
# Two arm (leg) strokes are read together: the reading whose shoulders (hips) have their
# midpoint nearest the collar (pelvis), weighted by this against the ends' proximity.
SHOULDER_SYMMETRY = 2.0
# ANCHOR_RADIUS is a fraction of the yardstick Y (True) or of the spine's length L (False).
ANCHOR_BY_FIGURE = True
# The last END_TRIM x Y of every limb stroke (in drawing order) is left out: a pen lifted on
# the move runs on past the joint it was drawn to.
END_TRIM = 0.0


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
    Y = _yardstick(L, [spine] + [cs for role in ("arm", "leg") for _, cs in limbs[role]]
                   + ([head[1]] if head is not None else []))
    R = ANCHOR_RADIUS * (Y if ANCHOR_BY_FIGURE else L)
    if END_TRIM > 0:  # the pen runs on past the last joint: overshoot
        limbs = {role: [(i, _trim_end(cs, END_TRIM * Y)) for i, cs in limbs[role]] for role in limbs}
    for role in ("arm", "leg"):
        anchor = collar if role == "arm" else pelvis
        axis = (collar - pelvis) / L
        revs = _limb_directions(role, [cs for _, cs in limbs[role]], anchor, Y, axis, R)
        for k, (i, cs) in enumerate(limbs[role]):
            group = "lr"[k]
            j0, j1, j2, rep = _limb(i, role, group, cs, anchor, Y, axis, rev=revs[k], anchor_px=R)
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


def _yardstick(L: float, strokes) -> float:
    """The limb thresholds' unit (pixels): ``max(L, FIGURE_SCALE x D)``, D the diagonal of the
    bounding box of the cleaned body strokes (``CleanStroke`` list)."""
    if FIGURE_SCALE <= 0:
        return L
    xy = np.vstack([cs.points for cs in strokes])
    return max(L, FIGURE_SCALE * float(np.hypot(*np.ptp(xy, axis=0))))


def _trim_end(cs: CleanStroke, cut: float) -> CleanStroke:
    """``cs`` without its last ``cut`` pixels of arc length (never more than a tenth of it),
    evenly resampled again."""
    cut = min(cut, 0.1 * cs.length)
    if cut <= 0:
        return cs
    s = arc_length(cs.points)
    u = np.linspace(0.0, s[-1] - cut, len(s))
    cols = [np.interp(u, s, c) for c in (cs.points[:, 0], cs.points[:, 1], cs.t, cs.pressure)]
    xy = np.stack(cols[:2], axis=1)
    return CleanStroke(points=xy, t=cols[2], pressure=cols[3], length=float(arc_length(xy)[-1]),
                       hooks=cs.hooks, n_raw=cs.n_raw)


def _proximity(e: np.ndarray, anchor: np.ndarray, axis: np.ndarray) -> float:
    """Distance of a stroke end from the collar/pelvis, plus its offset along the spine axis."""
    d = e - anchor
    return float(np.hypot(*d) + ALONG_SPINE_WEIGHT * abs(d @ axis))


def _own_direction(xy: np.ndarray, anchor: np.ndarray, L: float, axis: np.ndarray) -> bool:
    """Is a limb stroke drawn towards the body (its last point the shoulder / hip)?

    The end nearer the collar (pelvis) is the shoulder (hip), where "nearer" also counts how
    far the end lies along the spine: shoulders sit beside the collar, at its height, while a
    hand resting on the chest lies down the spine (hips and a folded-back foot likewise). Ends
    about equally near (within ``DRAW_OUTWARDS_MARGIN x L``) keep the drawing direction:
    people draw limbs outwards.
    """
    return _proximity(xy[-1], anchor, axis) < _proximity(xy[0], anchor, axis) - DRAW_OUTWARDS_MARGIN * L


def _limb_directions(role: str, strokes, anchor: np.ndarray, L: float, axis: np.ndarray,
                     anchor_px: float) -> list[bool]:
    """Which of the (one or two) limb strokes of ``role`` are drawn towards the body.

    One stroke, or ``SHOULDER_SYMMETRY == 0``: each by :func:`_own_direction`. Two strokes: the
    pair of readings that minimises the ends' proximity (:func:`_proximity`) plus
    ``SHOULDER_SYMMETRY`` x how far the two shoulders' (hips') midpoint lies from the collar
    (pelvis): the shoulders sit on either side of the collar, a hand resting near it has the
    other shoulder on the same side. A stroke that starts (ends) at the collar within
    ``ANCHOR_RADIUS x L`` keeps that reading.
    """
    own = [_own_direction(cs.points, anchor, L, axis) for cs in strokes]
    if len(strokes) != 2 or SHOULDER_SYMMETRY <= 0:
        return own
    options = []
    for cs in strokes:
        ends = cs.points[[0, -1]]
        near = np.hypot(*(ends - anchor).T) < anchor_px
        allowed = [False, True] if near[0] == near[1] else [bool(near[1])]
        options.append(allowed)
    best, best_cost = own, None
    for r0 in options[0]:
        for r1 in options[1]:
            cost, sh = 0.0, []
            for cs, r in zip(strokes, (r0, r1)):
                xy = cs.points[::-1] if r else cs.points
                cost += _proximity(xy[0], anchor, axis) - (0.0 if r else DRAW_OUTWARDS_MARGIN * L)
                sh.append(_limb(0, role, "", cs, anchor, L, axis, rev=r, anchor_px=anchor_px)[0])
            cost += SHOULDER_SYMMETRY * float(np.hypot(*(sh[0] + sh[1] - 2 * anchor)))
            if best_cost is None or cost < best_cost:
                best, best_cost = [r0, r1], cost
    return best


def _limb(i: int, role: str, group: str, cs: CleanStroke, anchor: np.ndarray, L: float,
          axis: np.ndarray, rev: bool | None = None, anchor_px: float | None = None):
    """Shoulder/elbow/hand (hip/knee/foot) of one limb stroke; see the module docstring.

    ``L`` is the thresholds' yardstick (pixels), ``axis`` the unit spine direction (pelvis to
    collar); ``rev``: the stroke is drawn towards the body (None: :func:`_own_direction`).
    """
    xy = cs.points
    if rev is None:
        rev = _own_direction(xy, anchor, L, axis)
    p = xy[::-1] if rev else xy  # proximal -> distal
    corners = find_corners(p, min_angle_deg=CORNER_MIN_DEG)
    s = arc_length(p)
    total = s[-1]
    anchored = np.hypot(*(p[0] - anchor)) < (ANCHOR_RADIUS * L if anchor_px is None else anchor_px)
    start_i = 0
    rest = list(range(len(corners.index)))
    if anchored:
        # Only the first corner along the stroke can be the shoulder, and only close to the collar.
        ci = int(corners.index[0]) if rest else -1
        max_fraction = SHOULDER_MAX_FRACTION_TWO if len(rest) >= 2 else SHOULDER_MAX_FRACTION
        if (ci >= 0 and len(rest) == 1 and SHOULDER_MAX_FRACTION <= corners.fraction[0] < SHOULDER_MAX_FRACTION_TWO
                and _soft_bend(p[ci:], p[ci], p[-1])[0] is not None and _soft_bend(p[:ci + 1], p[0], p[ci])[0] is None):
            # One corner past the usual shoulder share: still the shoulder when the stroke before
            # it is straight (the collar segment) and the part after it bends (the elbow).
            max_fraction = SHOULDER_MAX_FRACTION_TWO
        if (ci >= 0 and np.hypot(*(p[ci] - anchor)) < SHOULDER_MAX_DIST[role] * L
                and corners.fraction[0] < max_fraction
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
