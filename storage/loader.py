"""One entry point for every motion file: read, map, convert, retarget -> :class:`CanonicalClip`.

``load_clip(path)`` reads a ``.bvh`` (with :mod:`sketchanim.storage.bvh`) or an ``.amc``
(paired with its ASF by :func:`sketchanim.storage.asfamc.find_asf_for`), maps its skeleton onto
the canonical 18 joints (:mod:`sketchanim.storage.mapping`), turns the source's axes and units
into the project's world (metres, Y up) by a rotation and a scale, refuses what does not move
like a human, and retargets the positions onto canonical local rotations
(:func:`sketchanim.core.retarget.retarget`).

``describe(path)`` is what ``sketchanim inspect --json`` prints: the ``sketchanim.inspect/1``
document of FORMATS.md; ``conversion(clip)`` is the part of it that states how the file was
converted (units, scale, up axis, frame rate, mapping with its interpolated joints).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sketchanim.core.clip import CanonicalClip
from sketchanim.core.retarget import retarget
from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES, Motion, Skeleton, world_positions

from . import mapping as _mapping
from .asfamc import DEFAULT_FPS, load_amc
from .bvh import read_bvh
from .mapping import MappingError
from .mapping_figure import HINT_STATURE_RANGE, UnitChoice, choose_units, decided_units, skeleton_signature, unit_candidates

__all__ = ["load_clip", "describe", "conversion", "units_choice", "units_evidence", "unit_evidence", "UnitEvidence", "read_source", "SourceMotion", "MappingError", "LoadError", "SUFFIXES",
           "INSPECT_FORMAT"]

SUFFIXES = (".bvh", ".amc")
INSPECT_FORMAT = "sketchanim.inspect/1"


class LoadError(ValueError):
    """A file that is not a motion file this loader knows (the message names it)."""


@dataclass(frozen=True, eq=False)
class SourceMotion:
    """A motion file as read, before mapping: source skeleton and motion in file units and axes.

    Attributes
    ----------
    skeleton : Skeleton
    motion : Motion
    kind : str
        ``"bvh"`` or ``"amc"``.
    warnings : tuple of str
    length_unit : float or None
        An ASF's ``:units length`` (a hint for the unit detection; the reader's default 1.0
        when the ASF declares none), None for BVH.
    source : str
    root_offset : float array [3] or None
        A BVH root's non-zero OFFSET when the root also has position channels (file units):
        exporters disagree whether those channels replace the OFFSET or add to it.
    length_declared : bool
        True when the ASF declares ``:units length`` (``length_unit`` is its value); False
        for BVH and for an ASF without one.
    """

    skeleton: Skeleton
    motion: Motion
    kind: str
    warnings: tuple
    length_unit: float | None
    source: str
    root_offset: np.ndarray | None = None
    length_declared: bool = False


def read_source(path, *, fps: float | None = None) -> SourceMotion:
    """Read a ``.bvh`` or ``.amc`` file (the AMC with its ASF) without mapping it.

    ``fps`` overrides the file's frame rate (BVH) or the CMU default of 120 (AMC).

    Raises
    ------
    LoadError
        Unknown suffix. The readers' own errors (:class:`~sketchanim.storage.bvh.BvhError`,
        :class:`~sketchanim.storage.asfamc.AsfAmcError`, both ``ValueError``) and ``OSError``
        pass through; each names the file.
    """
    source = str(path)
    suffix = Path(path).suffix.lower()
    if suffix == ".bvh":
        doc = read_bvh(path)
        motion = doc.motion
        if fps is not None:
            motion = Motion(motion.skeleton, motion.rotations, motion.root_positions, fps, motion.translations)
        root_offset = np.asarray(doc.skeleton.offsets[0], dtype=np.float64)
        has_pos = any(c.endswith("position") for c in doc.channels[0]) if doc.channels else False
        if not (has_pos and np.any(root_offset != 0)):
            root_offset = None
        return SourceMotion(doc.skeleton, motion, "bvh", tuple(doc.warnings), None, source, root_offset)
    if suffix == ".amc":
        doc = load_amc(path, fps=DEFAULT_FPS if fps is None else fps)
        declared = "length" in doc.asf.units
        return SourceMotion(doc.skeleton, doc.motion, "amc", tuple(doc.warnings), float(doc.length_unit), source,
                            length_declared=declared)
    raise LoadError(f"{source}: not a motion file this program reads (expected one of {', '.join(SUFFIXES)})")


def _resolve_override(mapping_override, source: str, names=()) -> dict | None:
    if mapping_override is None:
        return None
    if isinstance(mapping_override, _mapping.SharedMapping):  # import --mapping: only where its joints exist
        return mapping_override.for_names(names)
    if isinstance(mapping_override, dict):
        return dict(mapping_override)
    return _mapping.read_mapping_file(mapping_override)


@dataclass(frozen=True)
class UnitEvidence:
    """What a file says about its unit, before anything is converted.

    Attributes
    ----------
    source : str
    signature : str
        :func:`~sketchanim.storage.mapping_figure.skeleton_signature` of its skeleton.
    choice : UnitChoice
        The unit the file's own figure height (and declared length unit) gives.
    """

    source: str
    signature: str
    choice: UnitChoice

    @property
    def height(self) -> float:
        """The figure's stature in file units."""
        return self.choice.height


def _read_mapped(path, mapping_override, fps):
    """``(src, jm, world, canon, choice)``: the file read and mapped, and its own unit choice
    (``choice.signature`` set)."""
    source = str(path)
    src = read_source(path, fps=fps)
    override = _resolve_override(mapping_override, source, src.skeleton.names)
    world = world_positions(src.motion)
    jm = _mapping.map_skeleton(src.skeleton, world, override=override, source=source)
    canon = jm.apply(world)
    height = _mapping.stature(canon)
    try:
        choice = choose_units(height, src.length_unit, length_declared=src.length_declared)
    except ValueError as exc:  # a height of inf or nan: offsets near 1e308 overflow in FK
        raise MappingError(source, problems=[str(exc)]) from None
    sig = skeleton_signature(src.skeleton, src.length_unit if src.length_declared else None)
    return src, jm, world, canon, replace(choice, signature=sig)


def unit_evidence(path, *, mapping_override=None, fps: float | None = None) -> UnitEvidence:
    """The skeleton signature and the figure's own unit choice of a motion file (read and
    mapped, not converted). Raises what :func:`load_clip` raises for a file it cannot map."""
    _, _, _, _, choice = _read_mapped(path, mapping_override, fps)
    return UnitEvidence(str(path), choice.signature, choice)


def _apply_units(own: UnitChoice, units, source: str) -> UnitChoice:
    if units is None:
        return own
    if isinstance(units, str):
        try:
            return decided_units(own, units, "override")
        except ValueError as exc:
            raise LoadError(f"{source}: {exc}") from None
    if units.units == own.units and units.rule != "override":
        return own  # the skeleton's decision is what this file alone gives: its own reason stands
    return decided_units(own, units.units, units.rule, group_files=units.group_files,
                         group_height=units.group_height)


def load_clip(path, *, mapping_override=None, fps: float | None = None, units=None,
              skeleton_units=None) -> CanonicalClip:
    """Load any supported motion file as a clip on the canonical skeleton.

    Parameters
    ----------
    path : str or Path
        A ``.bvh`` or ``.amc`` file.
    mapping_override : dict, path or SharedMapping, optional
        Canonical name -> source joint name (or a JSON file holding that, see
        :func:`sketchanim.storage.mapping.read_mapping_file`); replaces the heuristics for the
        joints it names. A :class:`~sketchanim.storage.mapping.SharedMapping` applies only
        when the skeleton has every joint it names (``import --mapping``).
    fps : float, optional
        Frame rate to use instead of the file's (AMC files store none: 120 by default).
    units : str or UnitChoice, optional
        The source unit instead of the one the figure's height gives: a unit name (``"cm"``,
        ``"inch"``, ``"cmu"``, ``"m"``, any key of
        :data:`~sketchanim.storage.mapping_figure.UNIT_SCALES` or ``"inch/<v>"``; recorded as
        the user's override), or a decision taken for the file's skeleton (a
        :class:`UnitChoice` whose ``units``, ``rule``, ``group_files`` and ``group_height``
        are used; the importer's per-skeleton rule).
    skeleton_units : mapping, optional
        Signature -> recorded unit (what
        :meth:`~sketchanim.storage.db.Database.skeleton_units` returns): when ``units`` is
        None and the file's skeleton is recorded, its unit is used (rule ``"stored"``), so a
        file is read again as its import read it.

    Returns
    -------
    CanonicalClip
        ``positions [F, 18, 3]`` metres, Y up, one row per source frame; ``motion`` the
        retargeted canonical motion; ``mapping``, ``units``, ``scale_to_m``, ``up_axis`` as
        detected; ``warnings`` from the reader plus the retargeting error when it is large.
        How the units were chosen (the declared length unit, used or ignored, and the
        figure's height) stays with the clip: :func:`units_choice`.

    Raises
    ------
    MappingError
        The skeleton lacks canonical joints (they are listed) or does not move like a human.
    LoadError, ValueError, OSError
        The file cannot be read (see :func:`read_source`).
    """
    source = str(path)
    src, jm, world, canon, own = _read_mapped(path, mapping_override, fps)
    up = _mapping.detect_up_axis(canon)
    rec = (skeleton_units or {}).get(own.signature) if units is None else None
    if rec is not None:
        units = replace(own, units=rec["units"], scale_to_m=rec["scale_to_m"], rule="stored",
                        group_files=rec["n_files"], group_height=rec["stature"])
    choice = _apply_units(own, units, source)
    units, scale = choice.units, choice.scale_to_m
    rot = _mapping.up_rotation(up)
    positions = (canon @ rot.T) * scale
    warnings = list(src.warnings)
    if src.root_offset is not None:
        positions = _root_offset_convention(positions, (rot @ src.root_offset) * scale, source, warnings)
    problems = _mapping.check_human(positions)
    if problems:
        raise MappingError(source, problems=["it does not look like a standing human figure (" + "; ".join(problems) + ")"])
    rt = retarget(positions, src.motion.fps)
    if rt.mean_error > 0.02:
        warnings.append(f"{source}: canonical rotations reproduce the positions only to {100 * rt.mean_error:.1f} cm on average")
    clip = CanonicalClip(
        positions=positions,
        fps=src.motion.fps,
        source=source,
        kind=src.kind,
        motion=rt.motion,
        mapping=dict(jm.names),
        units=units,
        scale_to_m=float(scale),
        up_axis=up,
        warnings=tuple(warnings),
    )
    _UNIT_CHOICES[clip] = choice
    return clip


# What load_clip chose for each clip it made, and why; held by the clip object (weakly: it goes
# with the clip), so conversion() states what the file declared, not what the unit name suggests.
_UNIT_CHOICES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def units_choice(clip: CanonicalClip) -> UnitChoice | None:
    """How :func:`load_clip` chose ``clip``'s units (declared value, used or ignored, stature),
    or None for a clip it did not make (the starter library, a database read)."""
    return _UNIT_CHOICES.get(clip)


def _root_offset_convention(positions: np.ndarray, shift: np.ndarray, source: str, warnings: list) -> np.ndarray:
    """Read root position channels as relative to a non-zero root OFFSET when that is what
    puts the figure on the floor.

    The BVH reader substitutes the channels for the OFFSET (most exporters); iClone's
    Character Creator exports add them to it (``OFFSET 0 105 0`` with ``Yposition`` about 7):
    read as absolute, those figures stand about a metre below the floor. ``shift [3]`` is the
    OFFSET in metres, Y up.
    """
    feet = positions[:, [CANONICAL_INDEX["l_foot"], CANONICAL_INDEX["r_foot"]], 1].min(axis=1)
    floor_abs = float(np.percentile(feet, 5))
    floor_rel = floor_abs + float(shift[1])
    if floor_abs < -0.15 and abs(floor_rel) < abs(floor_abs) - 0.1:
        warnings.append(
            f"{source}: root position channels read as relative to the root OFFSET "
            f"(as absolute values the feet would be {-floor_abs:.2f} m below the floor)"
        )
        return positions + shift
    return positions


def parse_frames(spec: str | None, n_frames: int) -> range:
    """Frames selected by ``"A:B"`` (B exclusive, Python slice rules, negatives allowed), ``"A"``
    (one frame) or None (frame 0).

    Raises
    ------
    ValueError
        A malformed spec, or one that selects no frame of ``n_frames``.
    """
    if spec is None or str(spec).strip() == "":
        return range(0, min(1, n_frames))
    s = str(spec).strip()
    try:
        if ":" in s:
            parts = s.split(":")
            if len(parts) > 3:
                raise ValueError
            vals = [int(x) if x.strip() else None for x in parts]
            sel = range(n_frames)[slice(*vals)]
        else:
            i = int(s)
            sel = range(n_frames)[i : i + 1] if i >= 0 else range(n_frames)[i:][:1]
    except ValueError:
        raise ValueError(f"--frames must look like A:B or A (integers), got {spec!r}") from None
    if len(sel) == 0:
        raise ValueError(f"--frames {spec} selects no frame of the {n_frames} in the file")
    return sel


def describe(path, frames=None, *, mapping_override=None, fps: float | None = None, clip: CanonicalClip | None = None) -> dict:
    """The ``sketchanim.inspect/1`` document of a motion file.

    Parameters
    ----------
    path : str or Path
    frames : slice, range, str or None
        Frames whose canonical positions are listed: a slice/range of frame indices, an
        ``"A:B"`` string (see :func:`parse_frames`) or None for frame 0 only.
    mapping_override, fps
        As for :func:`load_clip`.
    clip : CanonicalClip, optional
        An already loaded clip of ``path`` (saves loading it again).

    Returns
    -------
    dict
        ``format``, ``source``, ``kind``, ``fps``, ``frames`` (count), ``units``,
        ``scale_to_m``, ``up_axis``, ``mapping``, ``warnings``, and ``positions``:
        ``{"<frame>": {"<joint>": [x, y, z]}}`` in metres, Y up.
    """
    if clip is None:
        clip = load_clip(path, mapping_override=mapping_override, fps=fps)
    n = clip.n_frames
    if isinstance(frames, slice):
        sel = range(n)[frames]
    elif isinstance(frames, range):
        sel = [i for i in frames if 0 <= i < n]
    else:
        sel = parse_frames(frames, n)
    positions = {
        str(i): {name: [round(float(v), 6) for v in clip.positions[i, k]] for k, name in enumerate(CANONICAL_NAMES)}
        for i in sel
    }
    doc = {
        "format": INSPECT_FORMAT,
        "source": str(path),
        "kind": clip.kind,
        "fps": float(clip.fps),
        "frames": int(n),
        "units": clip.units,
        "scale_to_m": float(clip.scale_to_m),
        "up_axis": clip.up_axis,
        "mapping": dict(clip.mapping),
        "warnings": list(clip.warnings),
        "positions": positions,
    }
    doc.update(units_evidence(clip))
    return doc


def units_evidence(clip: CanonicalClip) -> dict:
    """The evidence for ``clip``'s unit, as ``inspect`` shows it.

    Returns
    -------
    dict
        ``skeleton_signature`` (hex sha256, None for a clip :func:`load_clip` did not make),
        ``stature_file_units`` (the figure's stature in file units), ``unit_candidates``
        (unit -> the stature in metres it gives, every candidate unit), ``units_rule``
        (``"file"``, ``"import"``, ``"stored"`` or ``"override"``) and ``units_from`` (why, in
        words, as :func:`conversion` states it); empty when the choice was not recorded.
    """
    choice = units_choice(clip)
    if choice is None:
        return {}
    return {
        "skeleton_signature": choice.signature,
        "stature_file_units": round(float(choice.height), 6),
        "unit_candidates": unit_candidates(choice.height),
        "units_rule": choice.rule,
        "units_from": _units_statement(choice, clip.kind)[1],
    }


_UNIT_WORDS = {"m": "metres", "cm": "centimetres", "mm": "millimetres", "inch": "inches", "feet": "feet",
               "cmu": "CMU units (inches / 0.45)"}
_UP_WORDS = {"y": "Y up (kept)", "z": "Z up, turned onto Y up (x, y, z) -> (x, z, -y)",
             "-y": "-Y up, turned half a turn about X onto Y up", "-z": "-Z up, turned onto Y up (x, y, z) -> (x, -z, y)"}


def _unit_words(units: str, scale: float) -> str:
    """A unit and its factor in words: ``"centimetres × 0.01"``, ``"CMU units (× 0.0254 / 0.45)"``."""
    if units == "cmu":
        return "CMU units (× 0.0254 / 0.45)"
    if units.startswith("inch/"):
        return f"ASF length units of 1/{units[5:]} inch (× 0.0254 / {units[5:]})"
    return f"{_UNIT_WORDS.get(units, units)} × {scale:g}"


def _hint_effect(c: UnitChoice) -> str:
    """What the considered length unit would give: ``"it gives a 0.85 m figure, outside 1.0-2.6 m"``."""
    implied = c.hint_stature_m
    if implied is None or not math.isfinite(implied) or implied <= 0:
        return "it is not a positive length"
    lo, hi = HINT_STATURE_RANGE
    return f"it gives a {implied:.2f} m figure, outside {lo:.1f}-{hi:.1f} m"


def _rule_statement(c: UnitChoice) -> tuple[str, str] | None:
    """``(units_text, units_from)`` of a unit given by the user or decided for the skeleton;
    None for a unit the file's own evidence gave."""
    words = _unit_words(c.units, c.scale_to_m)
    this = f"this file's figure is {c.height:.4g} file units, {c.stature_m:.2f} m"
    if c.rule == "override":
        return words, f"given by the user (--units {c.units}): {this}"
    gh = c.group_height
    basis = "" if gh is None else f"; decided on a {gh:.4g} file-unit stature, {gh * c.scale_to_m:.2f} m"
    if c.rule == "stored":
        return words, f"same skeleton as {c.group_files} files imported before: {c.units} ({this}{basis})"
    if c.rule == "import":
        return words, (f"same skeleton as the {c.group_files} files of this import: {c.units}, the unit of their "
                       f"median stature ({this}{basis})")
    return None


def _units_statement(c: UnitChoice, kind: str) -> tuple[str, str]:
    """``(units_text, units_from)`` of a recorded unit choice, stating what the file declared,
    whether that was used, and otherwise the figure height the unit was inferred from."""
    ruled = _rule_statement(c)
    if ruled is not None:
        return ruled
    inferred = (f"{c.height:.4g} file units read as {_unit_words(c.units, c.scale_to_m)} give a "
                f"{c.stature_m:.2f} m figure, the candidate nearest a typical 1.7 m stature")
    if kind == "bvh" and c.length_unit is None:
        return (f"{_UNIT_WORDS.get(c.units, c.units)} × {c.scale_to_m:g}",
                f"the figure's height (a BVH declares no units): {inferred}")
    if c.length_unit is None:
        return _unit_words(c.units, c.scale_to_m), f"the figure's height: {inferred}"
    v = f"{c.length_unit:g}"
    if c.hint_used and c.length_declared:
        text = (f"CMU ASF length units (:units length {v}): × 0.0254 / {v}" if c.units == "cmu"
                else f"ASF length units (:units length {v}): × 0.0254 / {v}")
        return text, f"the ASF's declared :units length {v}, used: it gives a {c.hint_stature_m:.2f} m figure"
    if c.hint_used:
        return (f"ASF default length units (no :units length declared, read as {v}): × 0.0254 / {v}",
                f"the ASF's default :units length {v} (the file declares none): it gives a {c.hint_stature_m:.2f} m figure")
    if c.length_declared:
        what, short = (f"the ASF's declared :units length {v} was ignored ({_hint_effect(c)})",
                       f"declared :units length {v} ignored")
    else:
        what, short = (f"the ASF declares no :units length; its default {v} was ignored ({_hint_effect(c)})",
                       f"no :units length declared; default {v} ignored")
    return f"{_unit_words(c.units, c.scale_to_m)}, from the figure's height ({short})", f"the figure's height: {what}; {inferred}"


def conversion(clip: CanonicalClip) -> dict:
    """How a loaded clip was converted from its file: FORMATS.md's ``sources.*.conversion``.

    Returns
    -------
    dict
        ``units`` (as :func:`sketchanim.storage.mapping.detect_units` names them), ``scale_to_m``
        (metres per file unit), ``up_axis``, ``mapping`` (canonical joint -> source joint, or
        ``"A..B@t"`` for a point placed between two), the added ``kind``, ``fps`` (frames per
        second the clip is read at), ``fps_from`` (where that rate comes from),
        ``units_from`` (where the units came from: the file's declared length unit, used, or
        the figure's height, with the declared value that was ignored and why),
        ``units_declared`` (an ASF's declared ``:units length``, None when the file declares
        none), ``units_inferred`` (True when the unit was inferred from the figure's height,
        None when :func:`load_clip` did not record it), ``units_text`` and ``up_text`` (the
        same in words) and ``interpolated`` (the canonical joints that are no source joint, in
        canonical order).
    """
    units = str(clip.units)
    choice = units_choice(clip)
    declared = inferred = None
    if clip.kind == "amc":
        fps_from = "an AMC stores no frame rate: CMU's 120 fps unless given at import"
    elif clip.kind == "bvh":
        fps_from = "the file's Frame Time (1 / Frame Time)"
    else:  # the bundled starter clips: authored in metres, Y up, on the canonical skeleton
        fps_from = "the bundled keyframe asset"
    if choice is not None:
        words, units_from = _units_statement(choice, clip.kind)
        declared = choice.length_unit if choice.length_declared else None
        inferred = not choice.hint_used and choice.rule != "override"
    elif clip.kind in ("amc", "bvh"):
        # a clip load_clip did not make: only the unit name is known, not what the file declared
        words = _unit_words(units, float(clip.scale_to_m))
        units_from = f"not recorded with this clip (the unit is named {units!r})"
    else:
        words = f"{_UNIT_WORDS.get(units, units)} × {clip.scale_to_m:g}"
        units_from = "the bundled keyframe asset"
    names = dict(clip.mapping)
    return {
        "units": units,
        "scale_to_m": float(clip.scale_to_m),
        "up_axis": clip.up_axis,
        "mapping": names,
        "kind": clip.kind,
        "fps": float(clip.fps),
        "fps_from": fps_from,
        "units_from": units_from,
        "units_declared": declared,
        "units_inferred": inferred,
        "units_text": words,
        "up_text": _UP_WORDS.get(clip.up_axis, f"{clip.up_axis} up"),
        "interpolated": [k for k in CANONICAL_NAMES if _mapping.is_interpolated_name(names.get(k))],
    }
