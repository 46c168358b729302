"""The sketch document, its strokes, and the reconstructed 2D pose (data types only).

A :class:`Sketch` (``sketchanim.sketch/1`` in memory) is six body strokes in the fixed order
spine, head, arm, arm, leg, leg (plus optional ``motion`` and ``rotation`` strokes), in image
pixels with y DOWN. :func:`sketchanim.core.sketch_reconstruct.reconstruct` turns it into a
:class:`SketchPose`; :mod:`sketchanim.core.sketch_curves` holds the curve features it carries.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .pose2d import Pose2D
from .skeleton import CANONICAL_INDEX, CANONICAL_NAMES

if TYPE_CHECKING:  # annotations only: sketch_curves imports this module
    from .sketch_curves import MotionCurve, RotationCurve

BODY_ORDER: tuple[str, ...] = ("spine", "head", "arm", "arm", "leg", "leg")
CURVE_ROLES: tuple[str, ...] = ("motion", "rotation")
ROLES: tuple[str, ...] = ("spine", "head", "arm", "leg") + CURVE_ROLES

# Joints of the sketchanim.pose2d/1 document, plus the derived spine joints.
POSE2D_JOINTS: tuple[str, ...] = (
    "pelvis", "spine_lower", "spine_upper", "collar", "neck", "head",
    "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow", "r_hand",
    "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot",
)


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
