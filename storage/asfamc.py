"""Acclaim ASF (skeleton) and AMC (motion) files, as written by CMU's mocap database and others.

Reading an AMC needs its ASF: :func:`read_asf` parses the skeleton into an :class:`AsfSkeleton`,
:func:`read_amc` turns a motion file into an :class:`AmcDocument` holding a
:class:`~sketchanim.core.skeleton.Skeleton` and a :class:`~sketchanim.core.skeleton.Motion`
(the same shapes the BVH reader produces), and :func:`find_asf_for` pairs an AMC with the ASF
next to it. :func:`load_amc` does all three.

Conventions (checked against CMU takes that also exist as BVH conversions, see
tests/storage/test_asfamc.py):

* **Joints.** The skeleton has one joint per ASF bone, placed at the bone's *start*, which is
  the end of its parent bone (bones hanging from the root start at the root). Joint 0 is
  ``"root"``, joints ``1..B`` are the bones in :attr:`AsfSkeleton.names` order, and every leaf
  bone gets one more joint, an *end site* named ``"<bone>_end"``, at the leaf's end. So a
  bone's start is joint ``AmcDocument.bone_joint[b]`` and its end is joint
  ``AmcDocument.bone_end_joint[b]`` (a child's start, or the leaf's end site). The offset of a
  bone's joint is its parent bone's ``length * direction``; bones hanging from the root have a
  zero offset (e.g. CMU's ``lhipjoint`` coincides with ``root``; ``lfemur`` is the hip).
* **Rotations.** ``direction`` is given in the ASF's world frame; ``axis a b c XYZ`` is the
  bone's local frame ``C``; the AMC dof values make ``M`` about the local axes. The bone's
  rotation relative to its parent is ``L = C @ M @ C^-1`` and it turns the bone itself (its
  ``direction``), so it is the local rotation of the bone's joint. Angles listed in an order
  compose with the *first listed applied first*: dofs ``rx ry rz`` give ``M = Rz @ Ry @ Rx``
  and ``axis a b c XYZ`` gives ``C = Rz(c) @ Ry(b) @ Rx(a)`` (the numbers are the angles about
  the listed axes, in order). This is what CMU's own viewer does.
* **Root.** ``order`` lists the root's AMC values (``TX TY TZ RX RY RZ``, any case, any
  order). Its rotation is ``C_root @ M @ C_root^-1`` with ``C_root`` from ``orientation`` in the
  root's ``axis`` order, and its position is the AMC translation; a translation axis the
  ``order`` leaves out keeps the ASF ``position`` value. (Every file met so far has a zero
  ``position`` and ``orientation``, so these two rules are untested against real data.)
* **Translation dofs.** ``tx ty tz`` on a bone move its start by ``C @ t`` in its parent's
  frame (before the bone's own rotation); ``l`` adds to the bone's length. Both go to
  ``Motion.translations``; files without them leave it ``None``.
* **Units.** Lengths stay in the file's own units (the mapping module infers the real unit
  from the skeleton's size). The declared ``:units length`` value is kept in
  :attr:`AsfSkeleton.units` and :attr:`AmcDocument.length_unit`: file values divided by it
  give the exporter's base unit, which is inches for CMU (``length 0.45``: metres =
  value * 0.0254 / 0.45) but not for every exporter (NaturalMotion's ``length 0.01`` files
  hold values that are already metres). Angles follow ``:units angle`` (``deg`` or ``rad``)
  in the ASF and ``:DEGREES``/``:RADIANS`` in the AMC header.
* **Frames.** AMC frames are numbered from 1 and store no rate: ``fps`` defaults to 120 (CMU)
  and can be overridden. Motion row ``i`` is the ``i``-th frame block in the file;
  :attr:`AmcDocument.frame_ids` keeps the numbers as written.

``limits`` are read past and ignored. Lines may end in LF or CRLF; ``#`` starts a comment.

This module is the entry point and holds :func:`read_amc` with its frame budget and the pairing
of files; the documents and their error are in ``asfamc_document``, the bone rotations in
``asfamc_rotations``, the ASF reader in ``asfamc_asf``, the AMC frame parsers in ``asfamc_frames``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from sketchanim.core import quat
from sketchanim.core.skeleton import Motion

from ._numscan import MAX_MOTION_CELLS, MAX_MOTION_VALUES
# The names below are re-exported: ``sketchanim.storage.asfamc`` is the public entry point of
# the ASF/AMC reader. :func:`read_amc` and its frame budget stay in this module (the tests switch
# the AMC parser and the budgets here, by name).
from .asfamc_asf import MAX_BONES, MAX_FILE_BYTES, MAX_LINE_BYTES, _read_lines, _read_text, read_asf  # noqa: F401
from .asfamc_document import _ROT_DOFS, _TRANS_DOFS, AmcDocument, AsfAmcError, AsfSkeleton
from .asfamc_frames import (  # noqa: F401
    MAX_FRAME_DIGITS,
    _amc_header,
    _amc_scan,
    _bone_counts,
    _LazyLines,
    _parse_lines,
    _parse_regular,
    _parse_regular_fast,
    _parse_regular_py,
    _parse_regular_text,
)
from .asfamc_rotations import _bone_rotations, _compose, _conjugate  # noqa: F401


__all__ = [
    "AsfAmcError",
    "AsfSkeleton",
    "AmcDocument",
    "read_asf",
    "read_amc",
    "find_asf_for",
    "load_amc",
    "DEFAULT_FPS",
]

DEFAULT_FPS = 120.0
"""CMU captured at 120 frames per second; AMC files store no rate."""

# MAX_MOTION_CELLS (frames x joints) and MAX_MOTION_VALUES (frames x dof values) are shared with
# the BVH reader (storage/_numscan.py says why their values): the frame lines are counted, and
# a file with more frames refused, before the body is parsed.
# Line ends as str.splitlines sees them in latin-1 text (the text _read_text gives).
_SEPARATORS = "\n\r\x0b\x0c\x1c\x1d\x1e\x85"
# A frame line as _parse_lines sees one (an integer alone, maybe a comment after it), matched
# from the line end before it.
_FRAME_LINE = re.compile(
    rf"[{_SEPARATORS}][^\S{_SEPARATORS}]*[+-]?\d+[^\S{_SEPARATORS}]*(?:#[^{_SEPARATORS}]*)?(?=[{_SEPARATORS}]|\Z)"
)


def _max_frames(n_joints: int, n_values: int) -> int:
    """Most frames a motion of ``n_joints`` joints and ``n_values`` dof values a frame may hold
    (:data:`MAX_MOTION_CELLS`, :data:`MAX_MOTION_VALUES`)."""
    cap = MAX_MOTION_CELLS // max(n_joints, 1)
    return min(cap, MAX_MOTION_VALUES // n_values) if n_values else cap


def _budget_reason(max_frames: int, n_joints: int, n_values: int) -> str:
    return (f"more than {max_frames:,} frames of {n_joints} joints and {n_values} values: over the "
            f"{MAX_MOTION_CELLS:,} joint poses or {MAX_MOTION_VALUES:,} values this reader holds")


def _check_frame_count(path, text: str, body: int, max_frames: int, n_joints: int, n_values: int) -> None:
    """Refuse ``text`` when it holds more than ``max_frames`` frame lines from offset ``body``
    (the first frame line), naming the first line past the budget. Real files have fewer lines
    than the budget allows frames and are never searched."""
    n_ends = sum(text.count(c, body) for c in _SEPARATORS)
    if n_ends < max_frames:  # at most n_ends + 1 lines, hence frames
        return
    seen = 1  # the first frame line, found by the header scan
    for m in _FRAME_LINE.finditer(text, body):
        seen += 1
        if seen > max_frames:
            q = m.start() + 1  # the frame line starts after the separator matched
            line = sum(text.count(c, 0, q) for c in _SEPARATORS) - text.count("\r\n", 0, q) + 1
            raise AsfAmcError(path, _budget_reason(max_frames, n_joints, n_values), line)


def read_amc(path, asf, fps: float = DEFAULT_FPS) -> AmcDocument:
    """Read an AMC motion with its skeleton.

    Parameters
    ----------
    path : str or Path
        The ``.amc`` file.
    asf : AsfSkeleton or str or Path
        Its skeleton, or the path of its ASF (see :func:`find_asf_for` to pair them).
    fps : float
        Frame rate; AMC files store none (CMU: 120).

    Returns
    -------
    AmcDocument
        Skeleton, motion (``F`` frames), frame numbers, warnings and the declared length unit.

    Raises
    ------
    AsfAmcError
        Unknown bone, wrong number of values, non-numeric value, no frames, more frames than
        :data:`MAX_MOTION_CELLS` / :data:`MAX_MOTION_VALUES` allow (refused before the body
        is parsed); the message names the file and line.
    """
    path = Path(path)
    if not isinstance(asf, AsfSkeleton):
        asf = read_asf(asf)
    if not (np.isfinite(fps) and fps > 0):
        raise AsfAmcError(path, f"fps must be a positive number, got {fps}")
    text = _read_text(path)
    head = _LazyLines(text)
    start, degrees = _amc_header(path, head)
    warnings = list(asf.warnings)
    counts = _bone_counts(asf)
    sk, bone_joint, bone_end_joint = asf.skeleton()
    n_joints, n_values = sk.n_joints, sum(counts.values())
    max_frames = _max_frames(n_joints, n_values)
    _check_frame_count(path, text, head.starts[start], max_frames, n_joints, n_values)
    # The compiled scanner reads the body straight from the text; only a file it is unsure of
    # is split into lines for the reference parsers.
    lines = None
    parsed = None if _amc_scan.get() is None else _parse_regular_text(text[head.starts[start]:], counts)
    if parsed is None:
        lines = text.splitlines()
        parsed = _parse_regular_py(lines, start, counts)
    if parsed is not None and not all(np.isfinite(v).all() for v in parsed[1].values()):
        parsed = None  # nan/inf: the line parser names the line
    if parsed is None:
        parsed = _parse_lines(path, text.splitlines() if lines is None else lines, start, counts, asf.source, warnings)
    ids, values, _ = parsed
    f = len(ids)
    if f > max_frames:  # frame lines the count missed (odd line ends): still before the arrays
        raise AsfAmcError(path, _budget_reason(max_frames, n_joints, n_values) + f" (frame {ids[max_frames]})")
    if f > 1 and not np.all(np.diff(ids) == 1):
        warnings.append(f"{path}: frame numbers are not consecutive ({ids[0]}..{ids[-1]} over {f} frames)")
    if degrees is None:
        degrees = asf.units.get("angle", "deg") == "deg"
    to_rad = np.radians if degrees else (lambda a: a)

    absent = [n for n, d in zip(asf.names, asf.dofs) if d and n not in values]
    if absent:
        warnings.append(f"{path}: bones with dofs never given, held at rest: {', '.join(absent)}")
    if "root" not in values:
        warnings.append(f"{path}: no root values, root held at its ASF position")

    j = sk.n_joints
    rot = quat.identity((f, j))
    # Root: translation from its t* values, rotation from its r* values in order.
    rv = values.get("root", np.zeros((f, len(asf.root_order))))
    root_pos = np.broadcast_to(asf.root_position, (f, 3)).copy()
    raxes, rcols = [], []
    for k, tok in enumerate(asf.root_order):
        if tok in _TRANS_DOFS:
            root_pos[:, _TRANS_DOFS.index(tok)] = rv[:, k]
        else:
            raxes.append(tok[1])
            rcols.append(k)
    rot[:, 0] = _bone_rotations(asf.root_rotation(), "".join(raxes), to_rad(rv[:, rcols]))

    frames_c = asf.axis_rotations()
    translations = None
    for b, (name, dof) in enumerate(zip(asf.names, asf.dofs)):
        v = values.get(name)
        if v is None or not dof:
            continue
        axes = "".join(d[1] for d in dof if d in _ROT_DOFS)
        cols = [k for k, d in enumerate(dof) if d in _ROT_DOFS]
        if axes:
            rot[:, bone_joint[b]] = _bone_rotations(frames_c[b], axes, to_rad(v[:, cols]))
        tcols = [k for k, d in enumerate(dof) if d in _TRANS_DOFS]
        if tcols or "l" in dof:
            if translations is None:
                translations = np.broadcast_to(sk.offsets, (f, j, 3)).copy()
            if tcols:
                t = np.zeros((f, 3))
                for k in tcols:
                    t[:, _TRANS_DOFS.index(dof[k])] = v[:, k]
                translations[:, bone_joint[b]] += quat.rotate(frames_c[b], t)
            if "l" in dof:
                dl = v[:, dof.index("l")][:, None] * asf.directions[b]
                # Every joint hanging off this bone's end moves along its direction.
                for c in np.nonzero(sk.parents == bone_joint[b])[0]:
                    translations[:, c] += dl
    motion = Motion(sk, rot, root_pos, fps, translations)
    return AmcDocument(
        skeleton=sk,
        motion=motion,
        frame_ids=ids,
        warnings=tuple(warnings),
        source=str(path),
        length_unit=asf.length_unit,
        asf=asf,
        bone_joint=bone_joint,
        bone_end_joint=bone_end_joint,
        values=values,
    )


# ---------------------------------------------------------------------------------------------
# Pairing and loading


def find_asf_for(amc_path) -> Path:
    """The ASF that goes with an AMC, looked for in the AMC's folder.

    Rules, first match wins (names compared case-insensitively):

    1. the same stem: ``walk.amc`` -> ``walk.asf``;
    2. the subject prefix before the first ``_``: ``02_01.amc`` -> ``02.asf``,
       ``walk_01.amc`` -> ``walk.asf``;
    3. the stem without trailing digits (and a trailing ``_`` or ``-``):
       ``charleston1.amc`` -> ``charleston.asf``;
    4. the only ``.asf`` in the folder.

    Every CMU subject has the same bone names, so an AMC loads on a wrong subject's ASF
    without an error; rule 4 is the last resort for that reason.

    Raises
    ------
    AsfAmcError
        No rule matched (the message names the AMC and the ASF files seen).
    """
    amc = Path(amc_path)
    folder = amc.parent
    try:
        asfs = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".asf" and p.is_file())
    except OSError as e:
        raise AsfAmcError(amc, f"cannot list its folder ({e.strerror or e})") from None
    by_stem = {p.stem.lower(): p for p in asfs}
    stem = amc.stem.lower()
    candidates = [stem]
    if "_" in stem:
        candidates.append(stem.split("_", 1)[0])
    candidates.append(re.sub(r"[_-]?\d+$", "", stem))
    for c in candidates:
        if c and c in by_stem:
            return by_stem[c]
    if len(asfs) == 1:
        return asfs[0]
    seen = ", ".join(p.name for p in asfs) or "none"
    raise AsfAmcError(amc, f"cannot tell which skeleton file goes with it (ASF files in its folder: {seen})")


def load_amc(path, asf_path=None, fps: float = DEFAULT_FPS) -> AmcDocument:
    """Read an AMC and its ASF (found with :func:`find_asf_for` unless ``asf_path`` is given)."""
    asf = read_asf(find_asf_for(path) if asf_path is None else asf_path)
    return read_amc(path, asf, fps=fps)
