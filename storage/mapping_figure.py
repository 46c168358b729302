"""A mapped figure's up axis, units and stature, and the check that it moves like a standing
human."""

from __future__ import annotations

import math

import numpy as np

from sketchanim.core.skeleton import CANONICAL_INDEX

# --------------------------------------------------------------------------------------------
# Up axis, units

# Candidate source units -> metres per unit.
UNIT_SCALES: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,
    "feet": 0.3048,
}
_TYPICAL_STATURE = 1.7  # metres
# Foot joint (ankle) to head joint (skull base) along the bones, as a fraction of stature:
# calibrated on the canonical default proportions and the CMU conversions.
_CHAIN_TO_STATURE = 1.0 / 0.88


def detect_up_axis(canonical: np.ndarray) -> str:
    """Source up axis from canonical positions ``[F, 18, 3]`` in the source's axes.

    The median over frames of head minus mid-feet is the body's up direction; its dominant
    of Y and Z names the axis: ``"y"``, ``"z"``, ``"-y"`` or ``"-z"``.
    """
    c = np.asarray(canonical, dtype=np.float64)
    head = c[:, CANONICAL_INDEX["head"]]
    feet = 0.5 * (c[:, CANONICAL_INDEX["l_foot"]] + c[:, CANONICAL_INDEX["r_foot"]])
    v = np.median(head - feet, axis=0)
    # Only Y and Z: a long animal (the elephant) would otherwise read as X-up and hide what is
    # wrong with it behind a tipped-over frame.
    k = 1 if abs(v[1]) >= abs(v[2]) else 2
    return ("-" if v[k] < 0 else "") + "xyz"[k]


def up_rotation(up_axis: str) -> np.ndarray:
    """Proper rotation matrix ``[3, 3]`` taking the source's ``up_axis`` onto +Y.

    A rotation, not an axis swap, so the character's left stays its left: Z-up ``(x, y, z)``
    becomes ``(x, z, -y)``.
    """
    table = {
        "y": np.eye(3),
        "z": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
        "-y": np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]]),
        "-z": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
        "x": np.array([[0, 1.0, 0], [-1, 0, 0], [0, 0, 1]]),
        "-x": np.array([[0, -1.0, 0], [1, 0, 0], [0, 0, 1]]),
    }
    try:
        return table[up_axis]
    except KeyError:
        raise ValueError(f"unknown up axis {up_axis!r}") from None


def _bone(c: np.ndarray, a: str, b: str) -> float:
    return float(np.median(np.linalg.norm(c[:, CANONICAL_INDEX[a]] - c[:, CANONICAL_INDEX[b]], axis=-1)))


def stature(canonical: np.ndarray) -> float:
    """Estimated standing height, in the positions' units, from canonical positions ``[F, 18, 3]``.

    The median bone lengths from a foot up through the leg, pelvis and trunk to the head
    (independent of the pose), scaled by a fixed head-and-foot allowance.
    """
    c = np.asarray(canonical, dtype=np.float64)
    leg = 0.5 * (_bone(c, "l_foot", "l_knee") + _bone(c, "l_knee", "l_hip")
                 + _bone(c, "r_foot", "r_knee") + _bone(c, "r_knee", "r_hip"))
    # Hip joints sit below the pelvis: count only the vertical-ish part (half the bone).
    hip = 0.25 * (_bone(c, "l_hip", "pelvis") + _bone(c, "r_hip", "pelvis"))
    trunk = sum(_bone(c, a, b) for a, b in (("pelvis", "spine_lower"), ("spine_lower", "spine_upper"),
                                            ("spine_upper", "collar"), ("collar", "neck"), ("neck", "head")))
    return (leg + hip + trunk) * _CHAIN_TO_STATURE


def detect_units(height: float, length_unit: float | None = None) -> tuple[str, float]:
    """Source unit and its scale to metres from a figure's height in source units.

    Picks the candidate of :data:`UNIT_SCALES` whose stature is closest to 1.7 m in log space.
    ``length_unit`` (an ASF's declared ``:units length``) is a strong hint: ``0.45`` means CMU
    units (metres = value * 0.0254 / 0.45); any hint is taken when it gives a stature between
    1.0 and 2.6 m, and ignored otherwise (NaturalMotion declares 0.01 and writes metres).

    Returns
    -------
    (units, scale_to_m)
    """
    if not (np.isfinite(height) and height > 0):
        raise ValueError(f"cannot infer units from a figure of height {height!r}")
    if length_unit:
        scale = 0.0254 / float(length_unit)
        if 1.0 <= height * scale <= 2.6:
            if abs(float(length_unit) - 0.45) < 1e-9:
                return "cmu", UNIT_SCALES["cmu"]
            return f"inch/{float(length_unit):g}", scale
    name = min(UNIT_SCALES, key=lambda u: abs(math.log(height * UNIT_SCALES[u] / _TYPICAL_STATURE)))
    return name, UNIT_SCALES[name]


# --------------------------------------------------------------------------------------------
# Does it move like a human?


def check_human(canonical_m: np.ndarray) -> list[str]:
    """Reasons why canonical positions ``[F, 18, 3]`` (metres, Y up) are not a human figure.

    Each test must hold in most frames (acrobatics turn a body over for a while, not for most
    of a take): the head well above the pelvis, the pelvis above the feet, the torso within
    50 degrees of vertical, the hands off the floor (arms acting as legs), and a stature
    between 0.8 and 2.6 m. An empty list means plausible.
    """
    c = np.asarray(canonical_m, dtype=np.float64)
    idx = CANONICAL_INDEX
    h = stature(c)
    problems = []
    if not (0.8 <= h <= 2.6):
        problems.append(f"estimated stature {h:.2f} m is outside 0.8-2.6 m")
    y = c[..., 1]
    feet_y = 0.5 * (y[:, idx["l_foot"]] + y[:, idx["r_foot"]])
    floor = np.minimum(y[:, idx["l_foot"]], y[:, idx["r_foot"]])
    checks = [
        ("head above the pelvis", y[:, idx["head"]] - y[:, idx["pelvis"]] > 0.15 * h),
        ("pelvis above the feet", y[:, idx["pelvis"]] - feet_y > 0.15 * h),
    ]
    torso = c[:, idx["collar"]] - c[:, idx["pelvis"]]
    cosang = torso[:, 1] / np.maximum(np.linalg.norm(torso, axis=-1), 1e-9)
    checks.append(("torso within 50 degrees of vertical", cosang > math.cos(math.radians(50))))
    hands_low = (y[:, idx["l_hand"]] - floor < 0.12 * h) & (y[:, idx["r_hand"]] - floor < 0.12 * h)
    checks.append(("hands off the floor", ~hands_low))
    for what, ok in checks:
        frac = float(np.mean(ok))
        if frac < 0.5:
            problems.append(f"{what} in only {100 * frac:.0f}% of frames")
    return problems
