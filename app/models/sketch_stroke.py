"""The strokes of a sketch document: roles, slots and the immutable :class:`Stroke` (no Qt).

``sketchanim.sketch/1`` holds six body strokes in a fixed order (:data:`BODY_ROLES`) followed
by any number of ``motion`` / ``rotation`` curves. Points are ``[x, y, t, pressure]`` rows: image
pixels (x right, y down), seconds since the stroke began, pressure in ``[0, 1]``; optional pen
tilt is an ``[N, 2]`` array of degrees beside them (see :mod:`sketchanim.app.models.sketch_model`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sketchanim.core.skeleton import CANONICAL_NAMES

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

