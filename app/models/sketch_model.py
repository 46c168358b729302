"""The sketch document behind the canvas: strokes, redraw, curves, undo/redo (no Qt).

The model owns everything the canvas shows and records; the widget only turns input events into
calls on it and paints its state (napari style: models know nothing of Qt, widgets listen to
psygnal events).

Document
--------
Six body slots in the fixed drawing order of ``sketchanim.sketch/1``
(:data:`BODY_ROLES`: spine, head, arm, arm, leg, leg), each empty or holding one :class:`Stroke`,
followed by any number of ``motion`` / ``rotation`` curve strokes. Strokes are addressed by one
*stroke index*: ``0..5`` are the body slots, ``6 + k`` is curve ``k``.

Points are ``[x, y, t, pressure]`` rows: image pixels (x right, y down, origin top-left), ``t``
seconds since the stroke began, pressure in ``[0, 1]`` (1.0 for a device without pressure).
Pen tilt is kept beside the points as an optional ``[N, 2]`` array of ``(x_tilt, y_tilt)`` in
degrees (Qt's ``QTabletEvent.xTilt()/yTilt()`` convention, -60..60); in the JSON document it is an
extra per-stroke field ``"tilt": [[xt, yt], ...]`` (one row per point) so that ``points`` keeps its
``[x, y, t, p]`` shape and readers that know nothing of tilt are unaffected.

Every document action (add, replace, delete, clear, set curve joint, load) is undoable; the
undo stack holds immutable snapshots of the strokes, which share their (read-only) arrays.
The canvas size, the curve mode and the redraw selection are view state, not undoable.

Events (psygnal)
----------------
``changed()``
    after any change of the document (a finished stroke, undo, redo, clear, ...).
``pose_changed(pose)``
    after the reconstructed 2D pose changed; ``pose`` is ``dict[str, tuple[float, float]]``
    (pose2d joint names, image pixels) or ``None`` when no pose can be reconstructed yet.
``mode_changed()``
    after the curve mode or the redraw selection changed (the prompt changes).
``ink_changed()``
    while a stroke is being drawn (begin/extend/cancel), so a view can repaint the wet ink.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from psygnal import Signal

from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES, CANONICAL_PARENTS

FORMAT = "sketchanim.sketch/1"
BODY_ROLES: tuple[str, ...] = ("spine", "head", "arm", "arm", "leg", "leg")
CURVE_ROLES: tuple[str, ...] = ("motion", "rotation")
ALL_ROLES: frozenset[str] = frozenset(BODY_ROLES + CURVE_ROLES)
N_BODY = len(BODY_ROLES)

#: Human names of the six body slots, for prompts and legends (which arm/leg is the character's
#: left is not known from a sketch, hence "first"/"second").
SLOT_LABELS: tuple[str, ...] = ("spine", "head", "first arm", "second arm", "first leg", "second leg")

#: Joints a curve may be attached to: the canonical joints (a reconstructed pose holds a subset).
JOINT_NAMES: tuple[str, ...] = CANONICAL_NAMES

DEFAULT_CANVAS = (1200, 900)


class SketchModelError(ValueError):
    """An action the sketch model cannot perform, or a malformed sketch document.

    The message names the offending stroke (by index and role) or field.
    """


@dataclass(frozen=True, eq=False)
class Stroke:
    """One recorded stroke (immutable; its arrays are read-only).

    Attributes
    ----------
    role : str
        One of :data:`BODY_ROLES` or :data:`CURVE_ROLES`.
    points : numpy.ndarray
        ``[N, 4]`` float64 rows ``x, y, t, pressure`` (pixels, pixels, seconds, 0..1).
    tilt : numpy.ndarray or None
        ``[N, 2]`` float64 ``x_tilt, y_tilt`` in degrees, or ``None`` when not recorded.
    joint : str or None
        For curves only: the joint the user attached the curve to (an override); ``None`` means
        "the joint nearest the centre of the curve's bounding box".
    """

    role: str
    points: np.ndarray
    tilt: np.ndarray | None = None
    joint: str | None = None

    def __post_init__(self) -> None:
        pts = np.array(self.points, dtype=np.float64, copy=True)
        if pts.ndim != 2 or pts.shape[1] != 4 or len(pts) == 0:
            raise SketchModelError(
                f"{self.role} stroke: points must be a non-empty [N, 4] array of x, y, t, pressure,"
                f" got shape {pts.shape}"
            )
        if not np.isfinite(pts).all():
            raise SketchModelError(f"{self.role} stroke: points hold NaN or infinite values")
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)
        if self.tilt is not None:
            tilt = np.array(self.tilt, dtype=np.float64, copy=True)
            if tilt.shape != (len(pts), 2):
                raise SketchModelError(
                    f"{self.role} stroke: tilt must be [N, 2] with one row per point"
                    f" ({len(pts)}), got shape {tilt.shape}"
                )
            tilt.setflags(write=False)
            object.__setattr__(self, "tilt", tilt)
        if self.role not in ALL_ROLES:
            raise SketchModelError(f"unknown stroke role {self.role!r}")
        if self.joint is not None and self.role not in CURVE_ROLES:
            raise SketchModelError(f"{self.role} stroke: only motion/rotation curves have a joint")

    @property
    def xy(self) -> np.ndarray:
        """``[N, 2]`` pixel positions."""
        return self.points[:, :2]

    @property
    def bbox_centre(self) -> tuple[float, float]:
        """Centre of the axis-aligned bounding box of the points, pixels."""
        lo = self.xy.min(axis=0)
        hi = self.xy.max(axis=0)
        c = (lo + hi) / 2.0
        return float(c[0]), float(c[1])

    def with_joint(self, joint: str | None) -> Stroke:
        return Stroke(self.role, self.points, self.tilt, joint)

    def to_dict(self, joint: str | None = None) -> dict[str, Any]:
        """The stroke as a ``sketchanim.sketch/1`` stroke object (``joint`` overrides own)."""
        d: dict[str, Any] = {"role": self.role, "points": self.points.tolist()}
        j = joint if joint is not None else self.joint
        if j is not None:
            d["joint"] = j
        if self.tilt is not None:
            d["tilt"] = self.tilt.tolist()
        return d


@dataclass(frozen=True)
class _State:
    """An immutable snapshot of the document, one undo-stack entry."""

    body: tuple[Stroke | None, ...] = (None,) * N_BODY
    curves: tuple[Stroke, ...] = ()
    time: float | None = None


@dataclass
class _Wet:
    """The stroke being drawn (not yet part of the document)."""

    t0: float
    rows: list[tuple[float, float, float, float]] = field(default_factory=list)
    tilt: list[tuple[float, float]] = field(default_factory=list)
    has_tilt: bool = False


# -- reconstruction: the one place that talks to the core's sketch reconstruction ---------------


def reconstruct_pose(strokes: Sequence[Mapping[str, Any]]) -> tuple[dict | None, str | None]:
    """Reconstruct the 2D pose from ``sketchanim.sketch/1`` stroke dicts (body strokes only).

    Returns ``(pose, error)``: ``pose`` maps canonical joint names to ``(x, y)`` pixels (the
    joints the strokes define, partial while drawing) or is ``None``; ``error`` is the
    reconstruction's ``SketchError`` message (it names the stroke) when it refused the strokes.
    This is the one place that calls ``sketchanim.core.sketch.reconstruct``.
    """
    return _reconstruct_with_core(strokes)


def _reconstruct_with_core(strokes):
    try:
        from sketchanim.core.sketch import SketchError, reconstruct
    except ModuleNotFoundError as exc:  # a checkout without the reconstruction: ink only
        if exc.name != "sketchanim.core.sketch":
            raise
        return None, None

    strokes = list(strokes)
    first_error = None
    while any(s.get("role") == "spine" for s in strokes):
        try:
            result = reconstruct(strokes, allow_partial=True)
        except SketchError as exc:
            first_error = first_error or str(exc)
            if exc.index is None or not 0 <= exc.index < len(strokes) or exc.role == "spine":
                return None, first_error
            # show what the other strokes give while the faulty one waits to be redrawn
            strokes = strokes[: exc.index] + strokes[exc.index + 1:]
            continue
        return (result.joints or None), first_error
    return None, first_error  # no spine yet: nothing to reconstruct from, not an error


def bones_of(pose: Mapping[str, Sequence[float]]) -> list[tuple[str, str]]:
    """Bones ``(parent, child)`` to draw for a (partial) pose.

    Each present joint is joined to its nearest present ancestor in the canonical hierarchy,
    so a pose without spine_lower/spine_upper still draws pelvis-collar.
    """
    bones = []
    for name in pose:
        if name not in CANONICAL_INDEX:
            continue
        p = int(CANONICAL_PARENTS[CANONICAL_INDEX[name]])
        while p >= 0 and CANONICAL_NAMES[p] not in pose:
            p = int(CANONICAL_PARENTS[p])
        if p >= 0:
            bones.append((CANONICAL_NAMES[p], name))
    return bones


# -- the model ------------------------------------------------------------------------------------


class SketchModel:
    """The sketch document with redraw, curves and undo/redo.

    Parameters
    ----------
    canvas_size : (int, int)
        Width and height of the drawing area in pixels.
    tap_tolerance : float
        A stroke whose bounding-box diagonal is at most this many pixels is a *tap*, not ink.
    pick_radius : float
        A tap within this many pixels of a joint attaches the current curve to that joint.
    """

    changed = Signal()
    pose_changed = Signal(object)
    mode_changed = Signal()
    ink_changed = Signal()

    def __init__(
        self,
        canvas_size: tuple[int, int] = DEFAULT_CANVAS,
        *,
        tap_tolerance: float = 4.0,
        pick_radius: float = 24.0,
    ) -> None:
        self._canvas = (int(canvas_size[0]), int(canvas_size[1]))
        self.tap_tolerance = float(tap_tolerance)
        self.pick_radius = float(pick_radius)
        self._state = _State()
        self._undo: list[_State] = []
        self._redo: list[_State] = []
        self._curve_mode: str | None = None
        self._selected: int | None = None
        self._wet: _Wet | None = None
        self._pose: dict[str, tuple[float, float]] | None = None
        self._pose_error: str | None = None

    # -- read-only state --------------------------------------------------------------------------

    @property
    def canvas_size(self) -> tuple[int, int]:
        """``(width, height)`` of the drawing area, pixels."""
        return self._canvas

    def set_canvas_size(self, width: int, height: int) -> None:
        """Set the drawing area size (view state: not undoable, emits nothing)."""
        self._canvas = (int(width), int(height))

    @property
    def body(self) -> tuple[Stroke | None, ...]:
        """The six body slots in :data:`BODY_ROLES` order, ``None`` where not drawn."""
        return self._state.body

    @property
    def curves(self) -> tuple[Stroke, ...]:
        """The motion/rotation curves in drawing order."""
        return self._state.curves

    @property
    def strokes(self) -> tuple[Stroke, ...]:
        """The drawn strokes in document order: body strokes (slot order), then curves."""
        return tuple(s for s in self._state.body if s is not None) + self._state.curves

    @property
    def time(self) -> float | None:
        """The sketch's optional ``time`` (seconds) for multi-pose queries."""
        return self._state.time

    def stroke(self, index: int) -> Stroke | None:
        """The stroke at a stroke index (0..5 body slot, 6+k curve k)."""
        self._check_index(index)
        if index < N_BODY:
            return self._state.body[index]
        return self._state.curves[index - N_BODY]

    def is_empty(self) -> bool:
        return not self.strokes

    def is_body_complete(self) -> bool:
        return all(s is not None for s in self._state.body)

    @property
    def curve_mode(self) -> str | None:
        """``"motion"``, ``"rotation"`` or ``None`` (drawing body strokes)."""
        return self._curve_mode

    @property
    def selected(self) -> int | None:
        """The stroke index selected for redraw (the next stroke replaces it), or ``None``."""
        return self._selected

    @property
    def next_slot(self) -> int | None:
        """Stroke index the next finished stroke goes to (``6 + len(curves)``: a new curve).

        ``None`` when there is nothing to draw: all six body strokes are there, no curve mode is
        on and nothing is selected for redraw.
        """
        if self._selected is not None:
            return self._selected
        if self._curve_mode is not None:
            return N_BODY + len(self._state.curves)
        for i, s in enumerate(self._state.body):
            if s is None:
                return i
        return None

    @property
    def next_role(self) -> str | None:
        """Role of the next stroke (``"spine"`` ... ``"motion"``), ``None`` when nothing to draw."""
        slot = self.next_slot
        if slot is None:
            return None
        if slot < N_BODY:
            return BODY_ROLES[slot]
        if slot - N_BODY < len(self._state.curves):
            return self._state.curves[slot - N_BODY].role
        return self._curve_mode

    @property
    def prompt(self) -> str:
        """What the user is asked to do next, e.g. ``"Draw the spine"``."""
        slot = self.next_slot
        if slot is None:
            return "Figure complete: M motion curve, R rotation curve, 1-6 redraw a stroke"
        if self._selected is not None:
            if slot < N_BODY:
                return f"Redraw the {SLOT_LABELS[slot]}"
            return f"Redraw {self.next_role} curve {slot - N_BODY + 1}, or tap a joint to attach it"
        if slot < N_BODY:
            return f"Draw the {SLOT_LABELS[slot]}"
        tail = ", or tap a joint to attach the last one" if self._state.curves else ""
        return f"Draw a {self._curve_mode} curve{tail}"

    @property
    def pose(self) -> dict[str, tuple[float, float]] | None:
        """The reconstructed 2D pose (pose2d joint name -> ``(x, y)`` pixels) or ``None``."""
        return None if self._pose is None else dict(self._pose)

    @property
    def pose_error(self) -> str | None:
        """Why the current body strokes could not be reconstructed (``SketchError`` text)."""
        return self._pose_error

    def curve_joint(self, curve: int) -> str | None:
        """The joint curve ``curve`` is attached to: its override, else the nearest pose joint."""
        c = self._state.curves[curve]
        if c.joint is not None:
            return c.joint
        if not self._pose:
            return None
        return self.nearest_joint(*c.bbox_centre)

    def nearest_joint(self, x: float, y: float, radius: float | None = None) -> str | None:
        """Name of the pose joint nearest ``(x, y)``; ``None`` if no pose or none within radius."""
        if not self._pose:
            return None
        names = list(self._pose)
        xy = np.array([self._pose[n] for n in names], dtype=np.float64)
        d = np.hypot(xy[:, 0] - x, xy[:, 1] - y)
        i = int(np.argmin(d))
        if radius is not None and d[i] > radius:
            return None
        return names[i]

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    @property
    def wet_points(self) -> np.ndarray:
        """``[N, 4]`` points of the stroke being drawn (empty ``[0, 4]`` when none)."""
        if self._wet is None or not self._wet.rows:
            return np.zeros((0, 4))
        return np.array(self._wet.rows, dtype=np.float64)

    @property
    def drawing(self) -> bool:
        """True between :meth:`begin_stroke` and :meth:`end_stroke`/:meth:`cancel_stroke`."""
        return self._wet is not None

    # -- view state -------------------------------------------------------------------------------

    def set_curve_mode(self, mode: str | None) -> None:
        """Draw ``"motion"`` or ``"rotation"`` curves from now on, or body strokes (``None``)."""
        if mode is not None and mode not in CURVE_ROLES:
            raise SketchModelError(f"curve mode must be one of {CURVE_ROLES} or None, got {mode!r}")
        if mode != self._curve_mode or self._selected is not None:
            self._curve_mode = mode
            self._selected = None
            self.mode_changed.emit()

    def toggle_curve_mode(self, mode: str) -> None:
        """Switch ``mode`` on, or off when it is already on (the M / R keys)."""
        self.set_curve_mode(None if self._curve_mode == mode else mode)

    def select_stroke(self, index: int | None) -> None:
        """Select a stroke to redraw: the next finished stroke replaces it (``None`` deselects).

        A body slot may be selected even when empty (its stroke is then drawn next). For a
        selected curve, a tap on a joint attaches that curve to the joint.
        """
        if index is not None:
            self._check_index(index)
        if index != self._selected:
            self._selected = index
            self.mode_changed.emit()

    # -- drawing: begin / extend / end ------------------------------------------------------------

    def begin_stroke(
        self, x: float, y: float, t: float, pressure: float = 1.0, tilt: tuple[float, float] | None = None
    ) -> None:
        """Start a stroke at ``(x, y)`` pixels; ``t`` is any clock in seconds (kept relative)."""
        self._wet = _Wet(t0=float(t))
        self._append(x, y, t, pressure, tilt)
        self.ink_changed.emit()

    def extend_stroke(
        self, x: float, y: float, t: float, pressure: float = 1.0, tilt: tuple[float, float] | None = None
    ) -> None:
        """Add a point to the stroke being drawn (ignored when no stroke is in progress)."""
        if self._wet is None:
            return
        self._append(x, y, t, pressure, tilt)
        self.ink_changed.emit()

    def cancel_stroke(self) -> None:
        """Drop the stroke being drawn."""
        if self._wet is not None:
            self._wet = None
            self.ink_changed.emit()

    def end_stroke(
        self, x: float | None = None, y: float | None = None, t: float | None = None,
        pressure: float | None = None, tilt: tuple[float, float] | None = None,
    ) -> str | None:
        """Finish the stroke being drawn (optionally with a last point) and apply it.

        Returns what happened: ``"stroke"`` (added or replaced a stroke), ``"joint"`` (a tap
        attached a curve to a joint), ``"ignored"`` (a tap that hit nothing, or nothing to draw)
        or ``None`` when no stroke was in progress.
        """
        wet = self._wet
        if wet is None:
            return None
        if x is not None and y is not None and t is not None:
            last = wet.rows[-1]
            # a release at the last move position adds no information
            if (float(x), float(y)) != (last[0], last[1]):
                self._append(x, y, t, last[3] if pressure is None else pressure, tilt)
        self._wet = None
        pts = np.array(wet.rows, dtype=np.float64)
        tilt_arr = np.array(wet.tilt, dtype=np.float64) if wet.has_tilt else None
        ext = pts[:, :2].max(axis=0) - pts[:, :2].min(axis=0)
        self.ink_changed.emit()
        if float(np.hypot(*ext)) <= self.tap_tolerance:
            return "joint" if self._tap(float(pts[0, 0]), float(pts[0, 1])) else "ignored"
        if self.next_slot is None:
            return "ignored"
        self.add_stroke(pts, tilt_arr)
        return "stroke"

    def _append(self, x, y, t, pressure, tilt) -> None:
        wet = self._wet
        # microsecond rounding hides clock subtraction noise; never back in time
        rel = max(round(float(t) - wet.t0, 6), wet.rows[-1][2] if wet.rows else 0.0)
        p = 1.0 if pressure is None else min(max(float(pressure), 0.0), 1.0)
        wet.rows.append((float(x), float(y), rel, p))
        if tilt is not None:
            wet.has_tilt = True
            wet.tilt.append((float(tilt[0]), float(tilt[1])))
        else:
            wet.tilt.append((0.0, 0.0))

    def _tap(self, x: float, y: float) -> bool:
        """A tap attaches the selected (else the last) curve to the joint under it."""
        curves = self._state.curves
        if not curves or (self._curve_mode is None and (self._selected or 0) < N_BODY):
            return False
        joint = self.nearest_joint(x, y, self.pick_radius)
        if joint is None:
            return False
        target = self._selected - N_BODY if (self._selected or 0) >= N_BODY else len(curves) - 1
        self.set_curve_joint(target, joint)
        return True

    # -- document actions (undoable) --------------------------------------------------------------

    def add_stroke(self, points, tilt=None) -> int:
        """Put a finished stroke where :attr:`next_slot` says; returns its stroke index.

        ``points`` is ``[N, 4]`` (x, y, t, pressure) or ``[N, 2]`` (t = 0, pressure = 1).
        A selected stroke is replaced (and the selection cleared); in curve mode a new curve of
        that kind is appended; otherwise the first empty body slot is filled.
        """
        slot = self.next_slot
        if slot is None:
            raise SketchModelError(
                "all six body strokes are drawn: select one to redraw, or switch on a curve mode"
            )
        role = self.next_role
        stroke = Stroke(role, _as_points(points), tilt)
        if slot < N_BODY + len(self._state.curves):
            self._replace(slot, stroke)
        else:
            self._commit(_State(self._state.body, self._state.curves + (stroke,), self._state.time))
        if self._selected is not None:
            self._selected = None
            self.mode_changed.emit()
        return slot

    def replace_stroke(self, index: int, points, tilt=None) -> None:
        """Redraw the stroke at ``index`` (a body slot 0..5, possibly empty, or an existing curve).

        A redrawn curve keeps its role and falls back to the automatic (nearest) joint.
        """
        self._check_index(index)
        role = BODY_ROLES[index] if index < N_BODY else self._state.curves[index - N_BODY].role
        self._replace(index, Stroke(role, _as_points(points), tilt))

    def _replace(self, index: int, stroke: Stroke) -> None:
        body, curves = list(self._state.body), list(self._state.curves)
        if index < N_BODY:
            body[index] = stroke
        else:
            curves[index - N_BODY] = stroke
        self._commit(_State(tuple(body), tuple(curves), self._state.time))

    def delete_stroke(self, index: int) -> None:
        """Remove the stroke at ``index`` (a body slot becomes empty; later curves shift down)."""
        self._check_index(index)
        body, curves = list(self._state.body), list(self._state.curves)
        if index < N_BODY:
            if body[index] is None:
                return
            body[index] = None
        else:
            del curves[index - N_BODY]
        self._selected = None
        self._commit(_State(tuple(body), tuple(curves), self._state.time))

    def clear(self) -> None:
        """Remove every stroke (undoable)."""
        self.cancel_stroke()
        if self.is_empty():
            return
        self._selected = None
        self._commit(_State(time=self._state.time))

    def set_curve_joint(self, curve: int, joint: str | None) -> None:
        """Attach curve ``curve`` (0-based among curves) to ``joint`` (``None``: nearest, automatic)."""
        if not 0 <= curve < len(self._state.curves):
            raise SketchModelError(f"no curve {curve}: the sketch has {len(self._state.curves)} curves")
        if joint is not None and joint not in CANONICAL_INDEX:
            raise SketchModelError(f"curve {curve}: unknown joint {joint!r}")
        curves = list(self._state.curves)
        if curves[curve].joint == joint:
            return
        curves[curve] = curves[curve].with_joint(joint)
        self._commit(_State(self._state.body, tuple(curves), self._state.time))

    def set_time(self, time: float | None) -> None:
        """Set the sketch's optional ``time`` in seconds (undoable)."""
        self._commit(_State(self._state.body, self._state.curves, None if time is None else float(time)))

    def undo(self) -> bool:
        """Undo the last document action; returns False when there is nothing to undo."""
        if not self._undo:
            return False
        self.cancel_stroke()
        self._redo.append(self._state)
        self._set_state(self._undo.pop())
        return True

    def redo(self) -> bool:
        """Redo the last undone action; returns False when there is nothing to redo."""
        if not self._redo:
            return False
        self.cancel_stroke()
        self._undo.append(self._state)
        self._set_state(self._redo.pop())
        return True

    # -- sketchanim.sketch/1 ----------------------------------------------------------------------

    def to_dict(self, *, resolve_joints: bool = False) -> dict[str, Any]:
        """The document as a ``sketchanim.sketch/1`` dict.

        Curves carry ``joint`` only when the user attached them (the format's default is the
        nearest joint); with ``resolve_joints=True`` every curve carries its effective joint
        when one is known. Strokes with recorded tilt carry the extra ``tilt`` list.
        """
        strokes = [s.to_dict() for s in self._state.body if s is not None]
        for k, c in enumerate(self._state.curves):
            strokes.append(c.to_dict(self.curve_joint(k) if resolve_joints else None))
        d: dict[str, Any] = {"format": FORMAT, "canvas": list(self._canvas), "strokes": strokes}
        if self._state.time is not None:
            d["time"] = self._state.time
        return d

    def load_dict(self, doc: Mapping[str, Any]) -> None:
        """Replace the document with a ``sketchanim.sketch/1`` dict (undoable).

        Body strokes fill the slots in order of their roles (the n-th ``arm`` is the n-th arm
        slot), so a partial sketch keeps its gaps out of the way of the next strokes.
        """
        state, canvas = state_from_dict(doc)
        self.cancel_stroke()
        self._selected = None
        self._canvas = canvas
        self._commit(state)

    def save(self, path) -> None:
        """Write the document to a ``sketchanim.sketch/1`` JSON file, atomically (tilt kept)."""
        from sketchanim.storage.sketchfile import atomic_write_text

        atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    def load(self, path, index: int = 0) -> None:
        """Replace the document with the one in a sketch file (undoable).

        A file holding a JSON list (a multi-pose query) gives its ``index``-th document.
        The file is validated by :mod:`sketchanim.storage.sketchfile`, so a bad file raises its
        ``SketchFileError`` naming the file, document and stroke; nothing changes then.
        """
        self.load_dict(read_sketch_dict(path, index))

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], **kwargs) -> SketchModel:
        """A new model holding ``doc`` (nothing to undo)."""
        state, canvas = state_from_dict(doc)
        m = cls(canvas, **kwargs)
        m._set_state(state, emit=False)
        return m

    # -- internals --------------------------------------------------------------------------------

    def _check_index(self, index: int) -> None:
        n = N_BODY + len(self._state.curves)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < n:
            raise SketchModelError(
                f"no stroke at index {index!r}: 0..5 are the body slots,"
                f" {N_BODY}..{n - 1} the {len(self._state.curves)} curves"
            )

    def _commit(self, state: _State) -> None:
        self._undo.append(self._state)
        self._redo.clear()
        self._set_state(state)

    def _set_state(self, state: _State, emit: bool = True) -> None:
        body_changed = state.body != self._state.body
        self._state = state
        if self._selected is not None and self._selected >= N_BODY + len(state.curves):
            self._selected = None
        if body_changed or not emit:
            self._update_pose(emit)
        if emit:
            self.changed.emit()

    def _update_pose(self, emit: bool) -> None:
        strokes = [s.to_dict() for s in self._state.body if s is not None]
        pose, err = reconstruct_pose(strokes) if strokes else (None, None)
        old = self._pose
        self._pose, self._pose_error = pose, err
        if emit and pose != old:
            self.pose_changed.emit(self.pose)


def read_sketch_dict(path, index: int = 0) -> dict[str, Any]:
    """The raw ``index``-th ``sketchanim.sketch/1`` dict of a file, validated by the storage layer.

    The raw dict (not the storage's ``Sketch``) is returned so that extra per-stroke fields
    such as ``tilt`` survive.
    """
    from sketchanim.storage.sketchfile import SketchFileError, load_sketches

    sketches = load_sketches(path)  # validates the whole file, errors name file/document/stroke
    if not 0 <= index < len(sketches):
        raise SketchFileError(f"{path}: holds {len(sketches)} sketches, no document {index}")
    with open(path, encoding="utf-8") as fh:
        data = json.load(fh)
    return data[index] if isinstance(data, list) else data


def _as_points(points) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 2 and pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts)), np.ones(len(pts))])
    return pts


def state_from_dict(doc: Mapping[str, Any]) -> tuple[_State, tuple[int, int]]:
    """Validate a ``sketchanim.sketch/1`` dict; returns the model state and canvas size."""
    if not isinstance(doc, Mapping):
        raise SketchModelError(f"a sketch document must be a JSON object, got {type(doc).__name__}")
    if doc.get("format") != FORMAT:
        raise SketchModelError(f"not a {FORMAT} document (format = {doc.get('format')!r})")
    canvas = doc.get("canvas", DEFAULT_CANVAS)
    try:
        cw, ch = (int(canvas[0]), int(canvas[1]))
    except (TypeError, ValueError, IndexError):
        raise SketchModelError(f"canvas must be [width, height], got {canvas!r}") from None
    raw = doc.get("strokes", [])
    if not isinstance(raw, list):
        raise SketchModelError("strokes must be a list")
    body: list[Stroke | None] = [None] * N_BODY
    curves: list[Stroke] = []
    for i, s in enumerate(raw):
        if not isinstance(s, Mapping):
            raise SketchModelError(f"stroke {i}: must be an object")
        role = s.get("role")
        where = f"stroke {i} ({role})"
        if role not in ALL_ROLES:
            raise SketchModelError(f"stroke {i}: unknown role {role!r}")
        try:
            pts = np.asarray(s.get("points", []), dtype=np.float64)
        except (TypeError, ValueError):
            raise SketchModelError(f"{where}: points must be numbers [x, y, t, pressure]") from None
        if pts.ndim != 2 or pts.shape[1] not in (2, 3, 4) or len(pts) == 0:
            raise SketchModelError(f"{where}: points must be a non-empty list of [x, y, t, pressure]")
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
        if pts.shape[1] == 3:
            pts = np.column_stack([pts, np.ones(len(pts))])
        joint = s.get("joint")
        if joint is not None and joint not in CANONICAL_INDEX:
            raise SketchModelError(f"{where}: unknown joint {joint!r}")
        try:
            stroke = Stroke(role, pts, s.get("tilt"), joint if role in CURVE_ROLES else None)
        except SketchModelError as exc:
            raise SketchModelError(f"stroke {i}: {exc}") from None
        if role in CURVE_ROLES:
            curves.append(stroke)
            continue
        free = [k for k, r in enumerate(BODY_ROLES) if r == role and body[k] is None]
        if not free:
            raise SketchModelError(f"{where}: more {role} strokes than a figure has")
        if any(body[k] is not None for k in range(free[0] + 1, N_BODY)):
            raise SketchModelError(f"{where}: body strokes must come in the order {', '.join(BODY_ROLES)}")
        body[free[0]] = stroke
    t = doc.get("time")
    return _State(tuple(body), tuple(curves), None if t is None else float(t)), (cw, ch)
