"""Calibration of a canonical character to a stated subject: its stature and limb lengths.

Stature (the definition used everywhere in this module and in the forensic report) is
:func:`sketchanim.core.snapshots.stature` of the skeleton's offsets: the summed bone lengths of
the chain pelvis -> spine_lower -> spine_upper -> collar -> neck -> head plus the mean over both
legs of hip -> knee -> foot (thigh + shin; the pelvis-to-hip offset is sideways and not counted). It is the height of the head *joint* above the foot (ankle) joints
of the straight rest pose, not the height of the top of the skull above the soles (those two
depend on soft tissue and shoes that a stick skeleton does not have).

:func:`calibrate` scales every bone offset by one factor ``s = height / stature``; stated limb
lengths (metres, see :data:`LIMBS`) then replace those bones' lengths (direction kept), and the
bones of the stature chain that were not stated are scaled once more so that the stature is
again exactly ``height``. The root translation is scaled by the ratio of the new to the old
rest leg height (pelvis above the lower foot), so the feet stay on the floor; joint rotations
are not changed. Everything is plain arithmetic on the offsets: the calibrated stature equals
the stated height up to float rounding (about 1e-15 relative).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .skeleton import CANONICAL_INDEX, N_CANONICAL, Motion, Skeleton
from .snapshots import _LEG_CHAINS, _SPINE_CHAIN, stature

__all__ = ["LIMBS", "Calibration", "CalibrationError", "calibrate", "calibrated_skeleton", "limb_lengths",
           "root_scale", "STATURE_DEFINITION"]

STATURE_DEFINITION = (
    "sum of the bone lengths pelvis-spine_lower-spine_upper-collar-neck-head plus the mean over both legs of "
    "thigh (hip-knee) + shin (knee-foot): the head joint's height above the ankle joints standing straight"
)

# Limb name -> the joints whose offset (the bone from the parent to that joint) is the limb.
# ``l_<limb>`` / ``r_<limb>`` name one side only.
LIMBS: dict[str, tuple[str, ...]] = {
    "clavicle": ("l_shoulder", "r_shoulder"),
    "upper_arm": ("l_elbow", "r_elbow"),
    "forearm": ("l_hand", "r_hand"),
    "pelvis_half_width": ("l_hip", "r_hip"),
    "thigh": ("l_knee", "r_knee"),
    "shin": ("l_foot", "r_foot"),
    "neck": ("neck",),
    "head": ("head",),
}


class CalibrationError(ValueError):
    """A calibration that cannot be applied (bad height, unknown limb, impossible lengths)."""


@dataclass(frozen=True)
class Calibration:
    """A stated subject.

    Attributes
    ----------
    height_m : float
        Subject stature (metres, see :data:`STATURE_DEFINITION`).
    limbs_m : mapping str -> float
        Optional limb lengths in metres, by :data:`LIMBS` name (both sides) or ``l_``/``r_``
        prefixed name (one side).
    """

    height_m: float
    limbs_m: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        h = float(self.height_m)
        if not (np.isfinite(h) and 0.2 < h < 3.5):
            raise CalibrationError(f"subject height must be between 0.2 and 3.5 m, got {self.height_m!r}")
        object.__setattr__(self, "height_m", h)
        limbs = {}
        for k, v in dict(self.limbs_m).items():
            _limb_joints(k)
            v = float(v)
            if not (np.isfinite(v) and 0.0 < v < 2.0):
                raise CalibrationError(f"limb {k!r}: length must be between 0 and 2 m, got {v!r}")
            limbs[str(k)] = v
        object.__setattr__(self, "limbs_m", limbs)

    def to_dict(self) -> dict:
        return {"height_m": self.height_m, "limbs_m": dict(self.limbs_m)}

    @classmethod
    def from_dict(cls, d: Mapping) -> "Calibration":
        if not isinstance(d, Mapping) or "height_m" not in d:
            raise CalibrationError(f"a calibration needs height_m, got {d!r}")
        return cls(d["height_m"], d.get("limbs_m") or {})


def _limb_joints(name: str) -> tuple[int, ...]:
    side = None
    base = name
    if name[:2] in ("l_", "r_") and name[2:] in LIMBS:
        side, base = name[0], name[2:]
    if base not in LIMBS:
        raise CalibrationError(f"unknown limb {name!r} (one of {', '.join(LIMBS)}, optionally l_/r_ prefixed)")
    joints = LIMBS[base]
    if side is not None:
        joints = tuple(j for j in joints if j.startswith(side + "_")) or joints
    return tuple(CANONICAL_INDEX[j] for j in joints)


def limb_lengths(offsets: np.ndarray) -> dict[str, float]:
    """Every :data:`LIMBS` length (metres; the mean of both sides) of canonical ``offsets [18, 3]``."""
    n = np.linalg.norm(np.asarray(offsets, dtype=np.float64), axis=-1)
    return {k: float(np.mean([n[CANONICAL_INDEX[j]] for j in js])) for k, js in LIMBS.items()}


def _leg_height(sk: Skeleton) -> float:
    """Rest height (metres) of the pelvis above the lower foot joint."""
    rest = sk.rest_positions()
    return float(rest[0, 1] - min(rest[CANONICAL_INDEX["l_foot"], 1], rest[CANONICAL_INDEX["r_foot"], 1]))


def calibrated_skeleton(skeleton: Skeleton, calibration: Calibration) -> Skeleton:
    """``skeleton`` (canonical) with offsets calibrated to ``calibration`` (see the module doc)."""
    if skeleton.n_joints != N_CANONICAL:
        raise CalibrationError("calibration needs the canonical 18-joint skeleton")
    off = np.array(skeleton.offsets, dtype=np.float64)
    off *= calibration.height_m / stature(offsets=off)
    stated: set[int] = set()
    for name, length in calibration.limbs_m.items():
        for j in _limb_joints(name):
            n = np.linalg.norm(off[j])
            if n < 1e-12:
                raise CalibrationError(f"limb {name!r}: the skeleton's bone has no length to scale")
            off[j] *= length / n
            stated.add(j)
    if stated:
        # Stature = fixed (stated bones) + t * free (the others of the chain); solve for t.
        lengths = np.linalg.norm(off, axis=-1)
        # The chains of snapshots.stature: spine bones count once, each leg's bones a half.
        weight = {CANONICAL_INDEX[n]: 1.0 for n in _SPINE_CHAIN}
        for chain in _LEG_CHAINS:
            for n in chain:
                weight[CANONICAL_INDEX[n]] = 1.0 / len(_LEG_CHAINS)
        fixed = sum(weight[j] * lengths[j] for j in weight if j in stated)
        free = sum(weight[j] * lengths[j] for j in weight if j not in stated)
        if free <= 1e-12:
            if abs(fixed - calibration.height_m) > 1e-9 * calibration.height_m:
                raise CalibrationError(
                    f"the stated limbs give a stature of {fixed:.4f} m, not {calibration.height_m:.4f} m, "
                    "and no other bone of the stature chain is left to adjust")
        else:
            t = (calibration.height_m - fixed) / free
            if t <= 0.05:
                raise CalibrationError(
                    f"the stated limb lengths ({fixed:.3f} m of stature) leave no room for a subject of "
                    f"{calibration.height_m:.3f} m")
            for j in weight:
                if j not in stated:
                    off[j] *= t
    return Skeleton(skeleton.names, skeleton.parents, off, skeleton.orders)


def root_scale(skeleton: Skeleton, calibration: Calibration) -> float:
    """The factor :func:`calibrate` multiplies root translations by: the calibrated skeleton's
    rest leg height over ``skeleton``'s (so a position ``p / root_scale`` before calibrating is
    ``p`` after it, up to float rounding)."""
    sk = calibrated_skeleton(skeleton, calibration)
    return _leg_height(sk) / max(_leg_height(skeleton), 1e-12)


def calibrate(motion: Motion, calibration: Calibration) -> Motion:
    """``motion`` on a skeleton calibrated to ``calibration``; the root translation scaled by
    the ratio of rest leg heights so the feet keep their floor contact.

    Parameters
    ----------
    motion : Motion
        Canonical (18 joints), metres.
    calibration : Calibration

    Returns
    -------
    Motion
        Same rotations and frame rate; ``stature(offsets=result.skeleton.offsets)`` equals
        ``calibration.height_m``.
    """
    sk = calibrated_skeleton(motion.skeleton, calibration)
    ratio = _leg_height(sk) / max(_leg_height(motion.skeleton), 1e-12)
    tr = None if motion.translations is None else np.asarray(motion.translations) * ratio
    return Motion(sk, np.array(motion.rotations), np.asarray(motion.root_positions) * ratio, motion.fps, tr)
