"""The 2D query pose (``sketchanim.pose2d/1``): joints dict <-> arrays, derived joints, partial poses.

A :class:`Pose2D` holds image points in the canonical joint order (``CANONICAL_NAMES``), pixels,
x to the right and y DOWN (FORMATS.md), with a mask of the joints present. Joints that the
format allows to be missing are derived where their neighbours are there: the two spine joints
evenly between pelvis and collar (the paper, Sect. 4.2), the neck between collar and head.
Anything else missing stays missing, and the matcher then scores only the bones present.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .skeleton import CANONICAL_INDEX, CANONICAL_NAMES, N_CANONICAL

POSE2D_FORMAT = "sketchanim.pose2d/1"

# Where the neck sits between collar (0) and head (1) when a pose omits it; the canonical rest
# pose puts it at 0.08 / (0.08 + 0.17) of the way.
NECK_FRACTION = 0.32


class Pose2DError(ValueError):
    """A ``sketchanim.pose2d/1`` document (or arrays) that cannot be used; the message names the item."""


#: Largest image coordinate accepted (pixels): a canvas is at most a few thousand pixels; bone
#: vectors of coordinates near 1e308 overflow to inf in the matcher's arithmetic.
MAX_COORD_PX = 1e7
#: Characters of a value quoted in a message: a hostile document can hold megabytes in one field.
_SHOW_CHARS = 80


def _show(value) -> str:
    """``repr(value)``, cut to :data:`_SHOW_CHARS` characters."""
    text = repr(value)
    return text if len(text) <= _SHOW_CHARS else text[: _SHOW_CHARS - 1] + "…"


@dataclass(frozen=True, eq=False)
class Pose2D:
    """A sketched 2D pose.

    Attributes
    ----------
    points : float array [18, 2]
        Image coordinates (pixels, x right, y down) in ``CANONICAL_NAMES`` order; NaN where absent.
    present : bool array [18]
        Which joints are known (given or derived).
    lr_known : bool
        When False (the default) the l_/r_ labels only group the limbs: all four left/right
        assignments of arms and legs are searched.
    time : float or None
        Seconds, for multi-pose queries.
    """

    points: np.ndarray
    present: np.ndarray
    lr_known: bool = False
    time: float | None = None

    def __post_init__(self):
        pts = np.array(self.points, dtype=np.float64)
        if pts.shape != (N_CANONICAL, 2):
            raise Pose2DError(f"points must have shape ({N_CANONICAL}, 2), got {pts.shape}")
        pres = np.array(self.present, dtype=bool)
        if pres.shape != (N_CANONICAL,):
            raise Pose2DError(f"present must have shape ({N_CANONICAL},), got {pres.shape}")
        if not np.all(np.isfinite(pts[pres])):
            bad = [CANONICAL_NAMES[i] for i in np.nonzero(pres & ~np.isfinite(pts).all(1))[0]]
            raise Pose2DError(f"joints marked present have non-finite coordinates: {bad}")
        pts[~pres] = np.nan
        pts.setflags(write=False)
        pres.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "present", pres)
        object.__setattr__(self, "lr_known", bool(self.lr_known))

    @classmethod
    def from_joints(cls, joints: dict, lr_known: bool = False, time: float | None = None,
                    where: str = "pose") -> "Pose2D":
        """Build from ``{joint name: (x, y)}``, deriving spine and neck joints where possible.

        Raises :class:`Pose2DError` naming ``where`` and the joint for unknown names or bad values.
        """
        pts = np.full((N_CANONICAL, 2), np.nan)
        pres = np.zeros(N_CANONICAL, bool)
        for name, xy in joints.items():
            if name not in CANONICAL_INDEX:
                raise Pose2DError(f"{where}: unknown joint {_show(name)} (expected one of the canonical names)")
            try:
                v = np.asarray(xy, dtype=np.float64)
            except (TypeError, ValueError, OverflowError):  # OverflowError: an int beyond float range
                raise Pose2DError(f"{where}: joint {_show(name)} is not a pair of numbers: {_show(xy)}") from None
            if v.shape != (2,) or not np.all(np.isfinite(v)):
                raise Pose2DError(f"{where}: joint {_show(name)} must be [x, y] with finite numbers, got {_show(xy)}")
            if np.any(np.abs(v) > MAX_COORD_PX):
                raise Pose2DError(f"{where}: joint {_show(name)} at {_show(xy)} is more than {MAX_COORD_PX:g} pixels "
                                  "from the origin")
            pts[CANONICAL_INDEX[name]] = v
            pres[CANONICAL_INDEX[name]] = True
        _derive(pts, pres)
        if not pres.any():
            raise Pose2DError(f"{where}: no joints")
        return cls(pts, pres, lr_known, time)

    @classmethod
    def from_dict(cls, doc: dict, where: str = "pose") -> "Pose2D":
        """Parse a ``sketchanim.pose2d/1`` document (already decoded from JSON)."""
        if not isinstance(doc, dict):
            raise Pose2DError(f"{where}: expected a JSON object, got {type(doc).__name__}")
        fmt = doc.get("format")
        if fmt != POSE2D_FORMAT:
            raise Pose2DError(f"{where}: format must be {POSE2D_FORMAT!r}, got {_show(fmt)}")
        joints = doc.get("joints")
        if not isinstance(joints, dict):
            raise Pose2DError(f"{where}: 'joints' must be an object of name -> [x, y]")
        lr = doc.get("lr_known", False)
        if not isinstance(lr, bool):
            raise Pose2DError(f"{where}: 'lr_known' must be true or false, got {_show(lr)}")
        t = doc.get("time")
        if t is not None and (not isinstance(t, (int, float)) or isinstance(t, bool) or not -1e308 <= t <= 1e308):
            raise Pose2DError(f"{where}: 'time' must be a finite number, got {_show(t)}")  # NaN fails the range too
        return cls.from_joints(joints, lr, None if t is None else float(t), where)

    def to_dict(self) -> dict:
        """The ``sketchanim.pose2d/1`` document (derived spine joints are left out)."""
        skip = {"spine_lower", "spine_upper"}
        joints = {n: [float(self.points[i, 0]), float(self.points[i, 1])]
                  for i, n in enumerate(CANONICAL_NAMES) if self.present[i] and n not in skip}
        doc = {"format": POSE2D_FORMAT, "joints": joints, "lr_known": self.lr_known}
        if self.time is not None:
            doc["time"] = self.time
        return doc

    def swapped(self, arms: bool, legs: bool) -> "Pose2D":
        """The same drawing with the l_/r_ labels of arms and/or legs exchanged."""
        perm = np.arange(N_CANONICAL)
        for side_pairs, on in ((("shoulder", "elbow", "hand"), arms), (("hip", "knee", "foot"), legs)):
            if on:
                for j in side_pairs:
                    a, b = CANONICAL_INDEX["l_" + j], CANONICAL_INDEX["r_" + j]
                    perm[a], perm[b] = b, a
        return Pose2D(self.points[perm], self.present[perm], self.lr_known, self.time)


def _derive(pts: np.ndarray, pres: np.ndarray) -> None:
    """Fill the joints the format lets a pose omit, in place."""
    J = CANONICAL_INDEX
    p, c, h, n = J["pelvis"], J["collar"], J["head"], J["neck"]
    if pres[p] and pres[c]:
        for name, f in (("spine_lower", 1 / 3), ("spine_upper", 2 / 3)):
            if not pres[J[name]]:
                pts[J[name]] = pts[p] + f * (pts[c] - pts[p])
                pres[J[name]] = True
    if not pres[n] and pres[c] and pres[h]:
        pts[n] = pts[c] + NECK_FRACTION * (pts[h] - pts[c])
        pres[n] = True


def from_points(points: np.ndarray, lr_known: bool = False, time: float | None = None) -> Pose2D:
    """A Pose2D from image points [18, 2] (NaN rows absent), deriving omitted spine/neck joints."""
    pts = np.array(points, dtype=np.float64)
    if pts.shape != (N_CANONICAL, 2):
        raise Pose2DError(f"points must have shape ({N_CANONICAL}, 2), got {pts.shape}")
    pres = np.isfinite(pts).all(axis=1)
    _derive(pts, pres)
    return Pose2D(pts, pres, lr_known, time)
