"""The person's assignment of canonical joints to a file's joints, and the figure it gives.

:class:`MappingModel` is what the mapping dialog (:mod:`sketchanim.app.mapping_dialog`) shows
and edits, without Qt: the file's joint tree, one choice per canonical joint
(:data:`~sketchanim.core.skeleton.CANONICAL_NAMES`), and the canonical figure of the current
choices on one pose of the file, resolved as the import will resolve it:
:func:`sketchanim.storage.mapping.map_skeleton` with the chosen joints as its ``override``
(the joints left on "automatic" are found by its heuristics from those).

A choice is a source joint name, :data:`AUTO` (left to the heuristics) or, for the trunk joints
between two others (:data:`BETWEEN`), :data:`INTERPOLATE`: the file has no such joint, and it is
placed between its canonical neighbours. The mapping handed to the import
(:meth:`MappingModel.mapping`, FORMATS.md ``{canonical joint: source joint name}``) holds the
chosen source joints only; a joint it leaves out is placed by the import's heuristics, which
interpolate it where the file has no joint between its neighbours (an interpolated choice the
heuristics would give a file joint instead is reported, so the figure shown is always the one
the import makes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sketchanim.core.skeleton import (
    CANONICAL_INDEX,
    CANONICAL_NAMES,
    CANONICAL_PARENTS,
    Skeleton,
)
from sketchanim.storage.mapping import (
    MappingError,
    check_human,
    detect_units,
    detect_up_axis,
    is_interpolated_name,
    map_skeleton,
    stature,
    up_rotation,
)

__all__ = ["AUTO", "BETWEEN", "INTERPOLATE", "MAPPING_FAILURE", "MappingModel", "Resolution", "is_mapping_failure"]

AUTO = ""
INTERPOLATE = "<interpolate>"
# Trunk joints a file may lack, and the canonical neighbours they are placed between.
BETWEEN: dict[str, tuple[str, str]] = {
    "spine_lower": ("pelvis", "spine_upper"),
    "spine_upper": ("spine_lower", "collar"),
    "collar": ("spine_upper", "neck"),
    "neck": ("collar", "head"),
}

# What every MappingError message holds (storage.mapping): an import reason with it is a file
# whose skeleton could not be mapped (the reason is text: typed errors do not cross processes).
MAPPING_FAILURE = "cannot map onto the canonical skeleton"


def is_mapping_failure(reason: str) -> bool:
    """Whether an import failure's reason is a skeleton that could not be mapped."""
    return MAPPING_FAILURE in str(reason)


@dataclass(frozen=True)
class Resolution:
    """The canonical figure of the current choices.

    Attributes
    ----------
    positions : float array [18, 3]
        Canonical joints on the model's pose, in the file's units and axes; NaN rows for joints
        not placed (the mapping does not resolve yet).
    shown : dict str -> str
        Canonical name -> what it is: a source joint, or ``"A..B@0.50"`` for a point between
        two (:attr:`~sketchanim.storage.mapping.JointMapping.names`); absent when not placed.
    error : str or None
        Why the choices do not give a mapping the import accepts yet (the joints still missing,
        clashes, a figure that does not look human), None when they do.
    """

    positions: np.ndarray
    shown: dict
    error: str | None

    @property
    def ok(self) -> bool:
        return self.error is None


class MappingModel:
    """Choices of canonical joints for one source skeleton.

    Parameters
    ----------
    skeleton : Skeleton
        The file's hierarchy.
    positions : float array [F, J, 3]
        World positions of (a sample of) its frames, file units and axes; frame 0 is the pose
        previewed, all of them are what the heuristics measure.
    source : str
        The file (named in messages).
    initial : dict, optional
        Canonical name -> source joint name to start from (a saved mapping).

    Raises
    ------
    ValueError
        ``positions`` does not match ``skeleton``, or ``initial`` names unknown joints.
    """

    def __init__(self, skeleton: Skeleton, positions: np.ndarray, *, source: str = "<file>",
                 initial: dict | None = None) -> None:
        pos = np.asarray(positions, dtype=np.float64)
        if pos.ndim != 3 or pos.shape[1:] != (len(skeleton.names), 3) or len(pos) == 0:
            raise ValueError(f"positions must have shape (F, {len(skeleton.names)}, 3), got {pos.shape}")
        self.skeleton = skeleton
        self.names: tuple[str, ...] = tuple(skeleton.names)
        self.parents = np.asarray(skeleton.parents)
        self.positions = pos
        self.source = str(source)
        self.choices: dict[str, str] = {n: AUTO for n in CANONICAL_NAMES}
        self._resolution: Resolution | None = None
        for k, v in (initial or {}).items():
            self.set(k, v)

    # -- the tree and the options ---------------------------------------------------------------

    def tree(self) -> list[tuple[int, str, int]]:
        """The file's joints as ``(index, name, parent index or -1)``, parents first."""
        return [(j, n, int(self.parents[j])) for j, n in enumerate(self.names)]

    def options(self, canonical: str) -> list[tuple[str, str]]:
        """The choices of one canonical joint, ``(label, value)``: automatic, interpolate (the
        trunk joints of :data:`BETWEEN`), then every source joint in file order."""
        out = [("automatic", AUTO)]
        if canonical in BETWEEN:
            lo, hi = BETWEEN[canonical]
            out.append((f"not present: between {lo} and {hi}", INTERPOLATE))
        return out + [(n, n) for n in self.names]

    def set(self, canonical: str, value: str) -> None:
        """Choose ``value`` (a source joint name, :data:`AUTO` or :data:`INTERPOLATE`) for ``canonical``."""
        if canonical not in CANONICAL_INDEX:
            raise ValueError(f"{canonical!r} is not a canonical joint")
        if value == INTERPOLATE and canonical not in BETWEEN:
            raise ValueError(f"{canonical} cannot be interpolated (only {', '.join(BETWEEN)})")
        if value not in (AUTO, INTERPOLATE) and value not in self.names:
            raise ValueError(f"{value!r} is not a joint of {self.source}")
        if self.choices[canonical] != value:
            self.choices[canonical] = value
            self._resolution = None

    def mapping(self) -> dict:
        """FORMATS.md's mapping of the choices: ``{canonical joint: source joint name}`` for the
        joints chosen by hand (automatic and interpolated ones are left to the import)."""
        return {k: v for k, v in self.choices.items() if v not in (AUTO, INTERPOLATE)}

    # -- the figure -----------------------------------------------------------------------------

    def resolve(self) -> Resolution:
        """The canonical figure of the current choices (cached until a choice changes)."""
        if self._resolution is None:
            self._resolution = self._resolve()
        return self._resolution

    def _resolve(self) -> Resolution:
        idx = {n: j for j, n in enumerate(self.names)}
        pos = np.full((len(CANONICAL_NAMES), 3), np.nan)
        shown: dict[str, str] = {}
        error = None
        try:
            jm = map_skeleton(self.skeleton, self.positions, override=self.mapping(), source=self.source)
        except MappingError as exc:
            error = str(exc).removeprefix(f"{self.source}: ")
            for k, v in self.mapping().items():  # what is chosen by hand is drawn anyway
                pos[CANONICAL_INDEX[k]] = self.positions[0, idx[v]]
                shown[k] = v
        else:
            pos = jm.apply(self.positions[:1])[0]
            shown = dict(jm.names)
            # "Not present" is the import's own rule (a trunk joint the file lacks goes between
            # its neighbours): a file joint the heuristics take instead must be chosen or changed.
            taken = [f"{n} is the file's {shown[n]!r}, not a point between {' and '.join(BETWEEN[n])}"
                     for n in CANONICAL_NAMES if self.choices[n] == INTERPOLATE and not is_interpolated_name(shown[n])]
            if taken:
                error = "; ".join(taken) + " (choose that joint, or automatic)"
            else:
                error = self._not_human(jm)
        return Resolution(pos, shown, error)

    def _not_human(self, jm) -> str | None:
        """The import's human-figure check on the mapped take (metres, Y up), None when it passes."""
        canon = jm.apply(self.positions)
        try:
            _, scale = detect_units(stature(canon))
        except ValueError as exc:  # a figure of no height
            return str(exc)
        problems = check_human((canon @ up_rotation(detect_up_axis(canon)).T) * scale)
        if problems:
            return "it does not look like a standing human figure (" + "; ".join(problems) + ")"
        return None

    def preview_segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the preview draws, seen from the front with the figure's up axis up.

        Returns
        -------
        source : float array [S, 2, 2]
            The file's bones (parent, child) in the figure's frame.
        canonical : float array [B, 2, 2]
            The canonical bones whose two joints are placed.
        joints : float array [18, 2]
            Canonical joints, NaN where not placed.

        All in one 2-D frame, x right, y up, units of the file; the caller fits it to its image.
        """
        r = self.resolve()
        canon = r.positions
        up = "y"
        need = [CANONICAL_INDEX[n] for n in ("head", "l_foot", "r_foot")]
        if np.all(np.isfinite(canon[need])):
            up = detect_up_axis(canon[None])
        rot = up_rotation(up)
        src = self.positions[0] @ rot.T
        can = canon @ rot.T
        bones = [(int(self.parents[j]), j) for j in range(len(self.names)) if self.parents[j] >= 0]
        source = np.array([[src[p, :2], src[c, :2]] for p, c in bones]).reshape(-1, 2, 2)
        cb = [(int(CANONICAL_PARENTS[k]), k) for k in range(len(CANONICAL_NAMES)) if CANONICAL_PARENTS[k] >= 0]
        canonical = np.array([[can[p, :2], can[c, :2]] for p, c in cb
                              if np.all(np.isfinite(can[[p, c]]))]).reshape(-1, 2, 2)
        return source, canonical, can[:, :2]
