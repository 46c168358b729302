"""Measurements on a composed animation: joint-to-joint and joint-to-ground distances at a frame.

Positions are the forward kinematics of the motion (joint centres, metres, Y up). The ground is
the horizontal plane ``y = ground_y`` (the scene's floor, 0 by default); a joint's distance to
the ground is its height above that plane (negative below it). A :class:`Measurement` is a
plain record that goes into the forensic report as a dict (:meth:`Measurement.to_dict`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .skeleton import CANONICAL_INDEX, Motion, forward_kinematics

__all__ = ["Measurement", "MeasureError", "joint_distance", "ground_distance", "measure", "measure_all"]

KINDS = ("joint_joint", "joint_ground")


class MeasureError(ValueError):
    """A measurement that cannot be made (unknown joint, frame out of range)."""


@dataclass(frozen=True)
class Measurement:
    """One measurement.

    Attributes
    ----------
    kind : str
        ``joint_joint`` or ``joint_ground``.
    frame : int
        Composed frame (0-based); ``time_s = frame / fps``.
    time_s : float
    a : str
        Joint name.
    b : str or None
        Second joint (``joint_joint``), None for ``joint_ground``.
    distance_m : float
        Euclidean distance between the two joint centres, or the height of ``a`` above the ground.
    ground_y : float or None
        Height of the ground plane used (``joint_ground``).
    label : str
        Free text (what the investigator measured).
    """

    kind: str
    frame: int
    time_s: float
    a: str
    b: str | None
    distance_m: float
    ground_y: float | None = None
    label: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def _joint(name: str) -> int:
    if name not in CANONICAL_INDEX:
        raise MeasureError(f"unknown joint {name!r} (one of {', '.join(CANONICAL_INDEX)})")
    return CANONICAL_INDEX[name]


def _frame(positions: np.ndarray, frame: int) -> int:
    f = int(frame)
    if f != frame or not 0 <= f < len(positions):
        raise MeasureError(f"frame {frame!r} is out of range (0..{len(positions) - 1})")
    return f


def joint_distance(positions: np.ndarray, frame: int, a: str, b: str) -> float:
    """Distance (metres) between joints ``a`` and ``b`` at ``frame`` of ``positions [F, 18, 3]``."""
    f = _frame(positions, frame)
    return float(np.linalg.norm(positions[f, _joint(a)] - positions[f, _joint(b)]))


def ground_distance(positions: np.ndarray, frame: int, a: str, ground_y: float = 0.0) -> float:
    """Height (metres) of joint ``a`` above the plane ``y = ground_y`` at ``frame``."""
    f = _frame(positions, frame)
    return float(positions[f, _joint(a), 1] - float(ground_y))


def measure(motion: Motion | np.ndarray, frame: int, a: str, b: str | None = None, *, fps: float | None = None,
            ground_y: float = 0.0, label: str = "") -> Measurement:
    """One :class:`Measurement`: ``a`` to ``b`` when ``b`` is given, else ``a`` to the ground.

    ``motion`` is a canonical Motion or its positions ``[F, 18, 3]`` (then ``fps`` is needed for
    ``time_s``).
    """
    pos, rate = _positions(motion, fps)
    if b is None:
        d = ground_distance(pos, frame, a, ground_y)
        return Measurement("joint_ground", int(frame), int(frame) / rate, a, None, d, float(ground_y), label)
    return Measurement("joint_joint", int(frame), int(frame) / rate, a, b, joint_distance(pos, frame, a, b), None, label)


def measure_all(motion: Motion | np.ndarray, requests, *, fps: float | None = None,
                ground_y: float = 0.0) -> list[Measurement]:
    """Measurements for a list of requests ``{"frame": int, "a": str, "b": str|None, "label": str}``
    (forward kinematics done once)."""
    pos, rate = _positions(motion, fps)
    out = []
    for i, r in enumerate(requests):
        try:
            out.append(measure(pos, r["frame"], r["a"], r.get("b"), fps=rate, ground_y=r.get("ground_y", ground_y),
                               label=str(r.get("label", ""))))
        except KeyError as exc:
            raise MeasureError(f"measurement {i}: missing {exc.args[0]!r}") from None
        except MeasureError as exc:
            raise MeasureError(f"measurement {i}: {exc}") from None
    return out


def _positions(motion, fps):
    if isinstance(motion, Motion):
        return forward_kinematics(motion)[1], motion.fps if fps is None else float(fps)
    pos = np.asarray(motion, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (len(CANONICAL_INDEX), 3):
        raise MeasureError(f"positions must have shape (F, {len(CANONICAL_INDEX)}, 3), got {pos.shape}")
    return pos, 1.0 if fps is None else float(fps)
