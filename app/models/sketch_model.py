"""The sketch document behind the canvas: strokes, redraw, curves, undo/redo (no Qt).

The stroke type and roles are in :mod:`~sketchanim.app.models.sketch_stroke`, reading a
document in :mod:`~sketchanim.app.models.sketch_document`, the pose reconstruction in
:mod:`~sketchanim.app.models.sketch_pose`; their public names are importable from here too.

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
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from psygnal import Signal

from sketchanim.app.models.sketch_document import SketchState as _State
from sketchanim.app.models.sketch_document import as_points as _as_points
from sketchanim.app.models.sketch_document import read_sketch_dict, state_from_dict
from sketchanim.app.models.sketch_pose import bones_of, reconstruct_pose
from sketchanim.app.models.sketch_stroke import (
    ALL_ROLES,
    BODY_ROLES,
    CURVE_ROLES,
    DEFAULT_CANVAS,
    FORMAT,
    JOINT_NAMES,
    N_BODY,
    SLOT_LABELS,
    SketchModelError,
    Stroke,
)
from sketchanim.core.skeleton import CANONICAL_INDEX
from sketchanim.storage.sketchfile import atomic_write_text

__all__ = [
    "ALL_ROLES", "BODY_ROLES", "CURVE_ROLES", "DEFAULT_CANVAS", "FORMAT", "JOINT_NAMES", "N_BODY",
    "SLOT_LABELS", "SketchModel", "SketchModelError", "Stroke", "bones_of", "read_sketch_dict",
    "reconstruct_pose", "state_from_dict",
]


@dataclass
class _Wet:
    """The stroke being drawn (not yet part of the document)."""

    t0: float
    rows: list[tuple[float, float, float, float]] = field(default_factory=list)
    tilt: list[tuple[float, float]] = field(default_factory=list)
    has_tilt: bool = False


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
        A tap within this many pixels of a joint attaches the selected (else the last) curve to
        that joint; one within this many pixels of a curve's ink selects that curve.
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
            if self._state.curves:
                return "Tap a joint to re-attach the last curve; M / R curve, 1-6 redraw"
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
        attached a curve to a joint), ``"curve"`` (a tap on a curve's ink selected it),
        ``"ignored"`` (a tap that hit nothing, or nothing to draw)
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
            return self._tap(float(pts[0, 0]), float(pts[0, 1])) or "ignored"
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

    def _tap(self, x: float, y: float) -> str | None:
        """A tap on a curve's ink selects that curve; a tap on a joint attaches the selected
        curve (else the last one drawn) to that joint (undoable) and clears the selection.

        Returns ``"curve"``, ``"joint"`` or ``None`` (nothing hit, no curve, or a body slot is
        selected for redraw: the tap is then not meant for a curve). The nearer of the two hits
        wins, so a curve drawn close around its joint can still be re-attached.
        """
        curves = self._state.curves
        if not curves or (self._selected is not None and self._selected < N_BODY):
            return None
        joint = self.nearest_joint(x, y, self.pick_radius)
        d_joint = np.inf if joint is None else float(np.hypot(*np.subtract(self._pose[joint], (x, y))))
        curve, d_curve = self.nearest_curve(x, y)
        if curve is not None and d_curve < d_joint:
            self.select_stroke(None if self._selected == N_BODY + curve else N_BODY + curve)
            return "curve"
        if joint is None:
            return None
        target = self._selected - N_BODY if (self._selected or 0) >= N_BODY else len(curves) - 1
        self.set_curve_joint(target, joint)
        self.select_stroke(None)  # the curve was selected to be attached, not to be redrawn
        return "joint"

    def nearest_curve(self, x: float, y: float) -> tuple[int | None, float]:
        """``(curve index, distance in pixels)`` of the curve whose ink passes nearest ``(x, y)``
        within :attr:`pick_radius`; ``(None, inf)`` when none does."""
        best, best_d = None, np.inf
        for k, c in enumerate(self._state.curves):
            d = float(np.hypot(c.xy[:, 0] - x, c.xy[:, 1] - y).min())
            if d <= self.pick_radius and d < best_d:
                best, best_d = k, d
        return best, best_d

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
