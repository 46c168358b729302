"""A mapped figure's up axis, units and stature, and the check that it moves like a standing
human."""

from __future__ import annotations

import math
from dataclasses import dataclass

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


# A declared length unit is taken when the stature it implies lies in this range (metres).
HINT_STATURE_RANGE = (1.0, 2.6)


@dataclass(frozen=True)
class UnitChoice:
    """The source unit chosen for a figure, with what the file declared and why it was (not) used.

    Attributes
    ----------
    units : str
        The unit chosen: a key of :data:`UNIT_SCALES`, or ``"inch/<v>"`` for an ASF length
        unit ``v`` other than CMU's 0.45.
    scale_to_m : float
        Metres per file unit.
    height : float
        The figure's stature in file units (:func:`stature`).
    length_unit : float or None
        The length unit considered as a hint (an ASF's ``:units length``), None when none was.
    length_declared : bool
        Whether the file declared ``length_unit`` (False: it is the reader's default for a
        file that declares none, or there is no hint at all).
    hint_used : bool
        True when ``length_unit`` gave the unit; False when the unit was inferred from the
        figure's height (no hint, or a hint whose implied stature is outside
        :data:`HINT_STATURE_RANGE`).
    hint_stature_m : float or None
        The stature in metres ``length_unit`` implies (``height * 0.0254 / length_unit``);
        None when there is no hint or it is zero.
    rule : str
        Which rule decided: ``"file"`` (this file's own evidence), ``"import"`` (the median
        stature of ``group_files`` files of the same skeleton in one import), ``"stored"``
        (the decision recorded for this skeleton by an earlier import of ``group_files``
        files) or ``"override"`` (given by the user: ``--units``).
    group_files : int
        The files whose evidence the decision rests on (1 for ``"file"``).
    group_height : float or None
        The stature in file units the decision was taken on (the group's median for
        ``"import"``, the recorded one for ``"stored"``); None for ``"file"``.
    signature : str or None
        The skeleton's :func:`skeleton_signature`, None when it was not computed.
    """

    units: str
    scale_to_m: float
    height: float
    length_unit: float | None = None
    length_declared: bool = False
    hint_used: bool = False
    hint_stature_m: float | None = None
    rule: str = "file"
    group_files: int = 1
    group_height: float | None = None
    signature: str | None = None

    @property
    def stature_m(self) -> float:
        """The figure's stature in metres with the chosen unit."""
        return self.height * self.scale_to_m


def choose_units(height: float, length_unit: float | None = None, *, length_declared: bool = True) -> UnitChoice:
    """Source unit and its scale to metres from a figure's height in source units, with the reason.

    Picks the candidate of :data:`UNIT_SCALES` whose stature is closest to 1.7 m in log space.
    ``length_unit`` (an ASF's ``:units length``) is a strong hint: ``0.45`` means CMU
    units (metres = value * 0.0254 / 0.45); any hint is taken when it gives a stature in
    :data:`HINT_STATURE_RANGE` (1.0-2.6 m), and ignored otherwise (NaturalMotion declares 0.01
    and writes metres). ``length_declared`` says whether the file declared ``length_unit``
    (False: a reader's default for a file that declares none); it changes only the record,
    never the choice.

    Raises
    ------
    ValueError
        ``height`` is not a positive finite number.
    """
    if not (np.isfinite(height) and height > 0):
        raise ValueError(f"cannot infer units from a figure of height {height!r}")
    hint = None if length_unit is None else float(length_unit)
    declared = bool(length_declared) and hint is not None
    implied = None
    if hint:
        scale = 0.0254 / hint
        implied = float(height * scale)
        lo, hi = HINT_STATURE_RANGE
        if lo <= implied <= hi:
            name = "cmu" if abs(hint - 0.45) < 1e-9 else f"inch/{hint:g}"
            scale = UNIT_SCALES["cmu"] if name == "cmu" else scale
            return UnitChoice(name, scale, float(height), hint, declared, True, implied)
    name = min(UNIT_SCALES, key=lambda u: abs(math.log(height * UNIT_SCALES[u] / _TYPICAL_STATURE)))
    return UnitChoice(name, UNIT_SCALES[name], float(height), hint, declared, False, implied)


#: The units ``--units`` accepts, a subset of :data:`UNIT_SCALES`.
OVERRIDE_UNITS = ("cm", "inch", "cmu", "m")
# Offsets are compared after rounding to this many decimals (file units): exporters write the
# same skeleton with float noise in the last digits.
_SIGNATURE_DECIMALS = 2


def skeleton_signature(skeleton, length_unit: float | None = None) -> str:
    """A hex sha256 naming a skeleton: its joint names, parents and rest offsets.

    The canonical text is one line per joint, ``name<TAB>parent index<TAB>x y z``, the offsets
    rounded to 2 decimals in file units (``-0.00`` written ``0.00``). The root's offset is left
    out (it is where the figure stands, which exporters write per take). ``length_unit`` (an
    ASF's ``:units length``) is part of the skeleton's description and so of the signature.

    Parameters
    ----------
    skeleton : Skeleton
        ``names [J]``, ``parents [J]``, ``offsets [J, 3]`` (file units).
    length_unit : float or None
    """
    import hashlib

    lines = [f"length_unit\t{'' if length_unit is None else repr(float(length_unit))}"]
    offsets = np.asarray(skeleton.offsets, dtype=np.float64)
    for j, (name, parent) in enumerate(zip(skeleton.names, np.asarray(skeleton.parents).tolist())):
        if j == 0:
            xyz = "root"
        else:
            xyz = " ".join(f"{(round(float(v), _SIGNATURE_DECIMALS) + 0.0):.{_SIGNATURE_DECIMALS}f}" for v in offsets[j])
        lines.append(f"{name}\t{int(parent)}\t{xyz}")
    return hashlib.sha256("\n".join(lines).encode("utf-8")).hexdigest()


def unit_candidates(height: float) -> dict[str, float]:
    """The stature in metres a figure ``height`` file units tall has in each candidate unit of
    :data:`UNIT_SCALES` (``{"cm": 1.71, "inch": 4.34, ...}``, rounded to 4 decimals)."""
    return {u: round(float(height) * s, 4) for u, s in UNIT_SCALES.items()}


def scale_of(units: str) -> float:
    """Metres per file unit for a unit name: a key of :data:`UNIT_SCALES` or ``"inch/<v>"``.

    Raises
    ------
    ValueError
        An unknown name, or an ``inch/<v>`` whose ``v`` is not a positive finite number.
    """
    if units in UNIT_SCALES:
        return UNIT_SCALES[units]
    if isinstance(units, str) and units.startswith("inch/"):
        try:
            v = float(units[5:])
        except ValueError:
            v = float("nan")
        if math.isfinite(v) and v > 0:
            return 0.0254 / v
    raise ValueError(f"unknown unit {units!r} (expected one of {', '.join(UNIT_SCALES)} or inch/<length unit>)")


def decided_units(own: UnitChoice, units: str, rule: str, *, group_files: int = 1,
                  group_height: float | None = None, signature: str | None = None) -> UnitChoice:
    """``own`` (a file's :func:`choose_units`) with the unit replaced by a decision taken for its
    skeleton (``rule`` ``"import"`` or ``"stored"``) or by the user (``"override"``).

    Raises
    ------
    ValueError
        ``units`` is not a unit name :func:`scale_of` knows.
    """
    from dataclasses import replace

    scale = scale_of(units)
    return replace(own, units=units, scale_to_m=scale, hint_used=own.hint_used and units == own.units, rule=rule,
                   group_files=int(group_files), group_height=group_height, signature=signature or own.signature)


def detect_units(height: float, length_unit: float | None = None) -> tuple[str, float]:
    """Source unit and its scale to metres from a figure's height in source units.

    The choice of :func:`choose_units` (which also says why): the candidate of
    :data:`UNIT_SCALES` whose stature is closest to 1.7 m in log space, unless ``length_unit``
    (an ASF's declared ``:units length``) gives a stature between 1.0 and 2.6 m.

    Returns
    -------
    (units, scale_to_m)
    """
    c = choose_units(height, length_unit)
    return c.units, c.scale_to_m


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
