"""BVH (Biovision Hierarchy) files: a tolerant reader and an exact, atomic writer.

Reading follows what Blender's importer and bvhio accept, and collects what it had to forgive
as warnings instead of printing them:

- rotation order is per joint: the rotation channels are composed in the order they are
  listed (``Zrotation Xrotation Yrotation`` is ``R = Rz @ Rx @ Ry``, order ``"ZXY"``);
- position channels may sit on any joint. Their values replace the joint's OFFSET component by
  component (bvhio's convention, also Blender's for the root): the root's position is the
  channel values even when its OFFSET is not zero; non-root joints with position channels give
  :attr:`Motion.translations`;
- CR, LF, CRLF and mixed line endings, tabs, names with spaces or colons, ``.0083`` floats, very
  long floats, no trailing newline, zero-length bones, joints with no channels, one-frame files;
- a ``Frames:`` count that disagrees with the rows present: every row present is kept and a
  warning names the file and both numbers.

What cannot be read raises :class:`BvhError`, a ``ValueError`` naming the file and the line.

The motion stays in the file's own units and axes: mapping onto the canonical skeleton is
:mod:`sketchanim.storage.mapping`'s job. The MOTION block is parsed in one pass over its bytes
by a compiled scanner (numba; exact: values are bit-identical to Python's ``float``), or, with
numba's JIT disabled, by one ``numpy.fromstring`` over the block with row lengths checked by
array arithmetic on the bytes; Euler angles become quaternions with
:func:`sketchanim.core.quat.from_euler`, one call per rotation order for all joints and frames.

Public API::

    read_bvh(path) -> BvhDocument
    parse_bvh(text, source="<string>") -> BvhDocument
    write_bvh(path, skeleton, motion, end_sites=None, channels=None, precision=6, frame_time=None)
    write_document(path, doc, precision=6)         # a document back with its own channels
    format_bvh(skeleton, motion, end_sites=None, channels=None, precision=6, frame_time=None) -> str
    default_channels(skeleton, with_translations=False) -> tuple[tuple[str, ...], ...]
    channel_values(motion, channels=None) -> ndarray [F, C]   # the MOTION block as numbers
    BvhError(ValueError): .source, .line, .reason
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..core import quat
from ..core.skeleton import Motion, Skeleton
from ._numscan import MAX_MOTION_CELLS, MAX_MOTION_VALUES, TextLimitError, read_bounded, scan_decimal
from .atomic import atomic_write_text

__all__ = [
    "BvhError",
    "BvhDocument",
    "MAX_BVH_BYTES",
    "MAX_LINE_BYTES",
    "MAX_MOTION_CELLS",
    "MAX_MOTION_VALUES",
    "POSITION_CHANNELS",
    "ROTATION_CHANNELS",
    "read_bvh",
    "parse_bvh",
    "format_bvh",
    "write_bvh",
    "write_document",
    "default_channels",
    "channel_values",
]

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
# Channel names are matched without regard to case (Blender does the same); stored as above.
_CHANNEL_NAMES = {c.lower(): c for c in POSITION_CHANNELS + ROTATION_CHANNELS}
_AXIS = {"X": 0, "Y": 1, "Z": 2}

_EOL = re.compile(r"\r\n|\r|\n")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_FRAMES = re.compile(r"\s*frames\s*:?\s*(.*)", re.IGNORECASE)
_FRAME_TIME = re.compile(r"\s*frame\s*time\s*:?\s*(.*)", re.IGNORECASE)
# Real skeletons have at most a few hundred joints (fingers, toes, face); a hostile file with
# 10^6 would take gigabytes and minutes, so it is refused (counted cheaply before tokenising).
MAX_JOINTS = 10_000
# A MOTION row holds one value per channel: a few hundred joints of 6 channels at 20 bytes a
# value is under 40 KB (the longest line in the CMU, iClone and other test files is 3 KB);
# 1 MiB is far beyond any, and keeps a hostile one-line file of gigabytes out of memory.
MAX_LINE_BYTES = 1 << 20
# The largest CMU take is 4 MB; 256 MiB is hours of dense capture. Reading holds the file's
# bytes and its text (2 bytes per byte) and arrays only up to MAX_MOTION_CELLS and
# MAX_MOTION_VALUES, whatever the file holds: a file at this limit peaks well under 2 GB.
MAX_BVH_BYTES = 256 << 20
# MAX_MOTION_CELLS (frames x joints) and MAX_MOTION_VALUES (frames x channels), shared with the
# AMC reader (storage/_numscan.py says why their values): checked on the rows before any array
# that scales with them is allocated.
_JOINT_LINE = re.compile(r"^[ \t]*(?:ROOT|JOINT)\b", re.IGNORECASE | re.MULTILINE)


class BvhError(ValueError):
    """A BVH file that cannot be read.

    Attributes
    ----------
    source : str
        The file (or the ``source`` name given to :func:`parse_bvh`).
    line : int or None
        1-based line number of the problem, None when it concerns the whole file.
    reason : str
        The problem without the location.
    """

    def __init__(self, reason: str, source: str = "<string>", line: int | None = None):
        self.reason = reason
        self.source = source
        self.line = line
        where = f"{source}, line {line}" if line is not None else source
        super().__init__(f"{where}: {reason}")


@dataclass(frozen=True, eq=False)
class BvhDocument:
    """Everything a BVH file holds, in the file's own units and axes.

    Attributes
    ----------
    skeleton : Skeleton
        Joints in file order (depth first, parents before children). ``offsets [J, 3]`` are the
        OFFSETs as written; ``orders`` the per-joint rotation order of the channels (joints with
        fewer than three rotation channels get the missing axes appended, whose angles are 0;
        joints with none get the file's most common order).
    motion : Motion
        ``rotations [F, J, 4]`` unit quaternions (w, x, y, z); ``root_positions [F, 3]`` the
        root's OFFSET with its position channels substituted; ``translations [F, J, 3]`` only
        when a non-root joint has position channels (OFFSETs with the channels substituted,
        row 0 equal to ``root_positions``), else None. ``fps = 1 / frame_time``.
    end_sites : dict int -> float array [3]
        Joint index -> End Site offset, for the joints that have one.
    channels : tuple of tuple of str, length J
        Each joint's channels as listed, names normalised to ``Xposition`` ... ``Zrotation``.
    values : float array [F, C]
        The MOTION block as read, C the total channel count, columns in file order.
    frame_time : float
        Seconds per frame as written in the file.
    warnings : tuple of str
        What was forgiven while reading; each message names the file.
    source : str
        The path as given (or the name given to :func:`parse_bvh`).
    """

    skeleton: Skeleton
    motion: Motion
    end_sites: dict
    channels: tuple
    values: np.ndarray
    frame_time: float
    warnings: tuple = ()
    source: str = "<string>"

    @property
    def n_frames(self) -> int:
        return self.motion.n_frames

    @property
    def names(self) -> tuple[str, ...]:
        return self.skeleton.names


# --------------------------------------------------------------------------------------------
# Reading


def read_bvh(path: str | os.PathLike) -> BvhDocument:
    """Read a BVH file.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    BvhDocument
        ``source`` is ``str(path)``.

    Raises
    ------
    BvhError
        The file is not valid BVH (the message names the file and line), is larger than
        :data:`MAX_BVH_BYTES` or holds a line longer than :data:`MAX_LINE_BYTES` (refused as
        it is read, before the rest is in memory), or more frames than
        :data:`MAX_MOTION_CELLS` / :data:`MAX_MOTION_VALUES` allow (refused at the first row
        past them, before the motion's arrays are allocated).
    OSError
        The file cannot be read.
    """
    source = str(path)
    try:
        raw = read_bounded(path, max_bytes=MAX_BVH_BYTES, max_line_bytes=MAX_LINE_BYTES)
    except TextLimitError as exc:
        raise BvhError(exc.reason, source, exc.line) from None
    extra: list[str] = []
    if raw.isascii():  # every real file: the bytes are the text's encoding, no copy needed
        return parse_bvh(raw.decode("ascii"), source, _warnings=extra, _ascii=raw)
    try:
        if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):  # UTF-16 with its BOM (a Windows editor's "Unicode")
            text = raw.decode("utf-16")
            extra.append(f"{source}: UTF-16 text")
        else:
            text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        # Old exporters write joint names in a local code page; Latin-1 never fails.
        text = raw.decode("latin-1")
        extra.append(f"{source}: not valid UTF-8, read as Latin-1")
    del raw  # the text is what is parsed: one copy of the file, not two
    return parse_bvh(text, source, _warnings=extra)


def parse_bvh(
    text: str, source: str = "<string>", *, _warnings: list[str] | None = None, _ascii: bytearray | None = None
) -> BvhDocument:
    """Parse BVH text (see the module docstring for what is accepted).

    Parameters
    ----------
    text : str
        The whole file.
    source : str
        Name used in warnings and errors.
    _ascii : bytearray, optional
        The ASCII bytes ``text`` was decoded from (private, for :func:`read_bvh`): the MOTION
        block is scanned in them instead of in a fresh encoding of the text.

    Returns
    -------
    BvhDocument

    Raises
    ------
    BvhError
        Also for a MOTION block over :data:`MAX_MOTION_CELLS` or :data:`MAX_MOTION_VALUES`
        (refused before its arrays are allocated).
    """
    warns = list(_warnings or ())
    if text.startswith("\ufeff"):
        text = text[1:]
        _ascii = None
    header = _parse_header(text, source, warns)
    values = _parse_motion_block(text, header, source, warns, _ascii)
    return _build_document(header, values, source, warns)


@dataclass
class _Joint:
    name: str
    parent: int
    line: int
    offset: tuple[float, float, float] | None = None
    channels: tuple[str, ...] = ()
    end_site: tuple[float, float, float] | None = None


@dataclass
class _Header:
    joints: list
    declared_frames: int
    frame_time: float
    data_start: int  # character offset where the MOTION rows begin
    data_line: int  # 1-based line number of the first character at data_start


class _Tokens:
    """Header tokens with their line numbers; ROOT/JOINT names take the rest of their line."""

    def __init__(self, lines: list[tuple[int, list[str]]], source: str):
        self.flat: list[tuple[str, int, int]] = []  # (token, line number, index in its line)
        self.by_line: dict[int, list[str]] = {}
        for ln, toks in lines:
            self.by_line[ln] = toks
            self.flat.extend((t, ln, k) for k, t in enumerate(toks))
        self.i = 0
        self.source = source
        self.last_line = lines[-1][0] if lines else 1

    def peek(self):
        return self.flat[self.i] if self.i < len(self.flat) else None

    def next(self, what: str):
        if self.i >= len(self.flat):
            raise BvhError(f"file ends where {what} was expected", self.source, self.last_line)
        tok = self.flat[self.i]
        self.i += 1
        return tok

    def rest_of_line(self, ln: int, k: int) -> list[str]:
        """Tokens after index ``k`` on line ``ln``; consumes them."""
        rest = self.by_line[ln][k + 1 :]
        self.i += len(rest)
        return rest

    def numbers(self, n: int, what: str) -> tuple[float, ...]:
        out = []
        for _ in range(n):
            tok, ln, _k = self.next(what)
            try:
                v = float(tok)
            except ValueError:
                raise BvhError(f"{what}: {tok!r} is not a number", self.source, ln) from None
            if not np.isfinite(v):
                raise BvhError(f"{what}: {tok!r} is not a finite number", self.source, ln)
            out.append(v)
        return tuple(out)


def _header_lines(text: str, source: str):
    """Split off the hierarchy: its tokenised lines up to MOTION, then Frames and Frame Time.

    Returns (hierarchy lines [(line number, tokens)], declared frames, frame time, data start
    offset, line number at the data start).
    """
    lines: list[tuple[int, list[str]]] = []
    pos = 0
    ln = 0
    motion_line = None
    frames = frame_time = None
    frames_line = None
    for m in _EOL.finditer(text):
        ln += 1
        line = text[pos : m.start()]
        pos = m.end()
        if motion_line is None:
            toks = line.split()
            if toks and toks[0].upper() == "MOTION":
                motion_line = ln
                if len(toks) > 1:
                    raise BvhError(f"unexpected {toks[1]!r} after MOTION", source, ln)
            elif toks:
                lines.append((ln, toks))
            continue
        if not line.strip():
            continue
        if frames is None:
            fm = _FRAMES.match(line)
            if not fm:
                raise BvhError(f"expected 'Frames: N' after MOTION, found {line.strip()!r}", source, ln)
            value = fm.group(1).strip()
            try:
                frames = int(value)
            except ValueError:
                raise BvhError(f"frame count {value!r} is not a whole number", source, ln) from None
            if frames < 0:
                raise BvhError(f"negative frame count {frames}", source, ln)
            frames_line = ln
            continue
        fm = _FRAME_TIME.match(line)
        if not fm:
            raise BvhError(f"expected 'Frame Time: T' after 'Frames:', found {line.strip()!r}", source, ln)
        value = fm.group(1).strip()
        try:
            frame_time = float(value)
        except ValueError:
            raise BvhError(f"frame time {value!r} is not a number", source, ln) from None
        if not (np.isfinite(frame_time) and frame_time > 0 and np.isfinite(1.0 / frame_time)):
            raise BvhError(f"frame time must be a positive number, got {value!r}", source, ln)
        return lines, frames, frame_time, pos, ln + 1, motion_line
    # No line end after the Frame Time line (a file that ends there) or something missing.
    if pos < len(text):
        ln += 1
        line = text[pos:]
        if motion_line is None:
            toks = line.split()
            if toks and toks[0].upper() == "MOTION" and len(toks) == 1:
                motion_line = ln
            elif toks:
                lines.append((ln, toks))
        elif frames is not None and line.strip():
            fm = _FRAME_TIME.match(line)
            if fm:
                try:
                    frame_time = float(fm.group(1).strip())
                except ValueError:
                    raise BvhError(f"frame time {fm.group(1).strip()!r} is not a number", source, ln) from None
                if not (np.isfinite(frame_time) and frame_time > 0 and np.isfinite(1.0 / frame_time)):
                    raise BvhError("frame time must be a positive number", source, ln)
                return lines, frames, frame_time, len(text), ln + 1, motion_line
    if motion_line is None:
        return lines, None, None, len(text), ln, None
    if frames is None:
        raise BvhError("MOTION section has no 'Frames:' line", source, motion_line)
    raise BvhError("MOTION section has no 'Frame Time:' line", source, frames_line)


def _check_joint_count(text: str, source: str) -> None:
    for k, m in enumerate(_JOINT_LINE.finditer(text)):
        if k == MAX_JOINTS:
            line = text.count("\n", 0, m.start()) + 1
            raise BvhError(f"more than {MAX_JOINTS} joints: not a skeleton this program reads", source, line)


def _parse_header(text: str, source: str, warns: list[str]) -> _Header:
    # The regular expression tries every line start of the file (~14 ms on a 1.3 MB iClone
    # take); counting the words in ASCII text, a bound on its matches, skips it in real files.
    if not text.isascii():
        _check_joint_count(text, source)
    else:
        upper = text.upper()
        if upper.count("JOINT") + upper.count("ROOT") > MAX_JOINTS:
            _check_joint_count(text, source)
    lines, frames, frame_time, data_start, data_line, motion_line = _header_lines(text, source)
    tk = _Tokens(lines, source)
    first = tk.peek()
    if first is None:
        raise BvhError("empty file (no HIERARCHY)", source, 1)
    if first[0].upper() != "HIERARCHY":
        raise BvhError(f"not a BVH file: expected HIERARCHY, found {first[0]!r}", source, first[1])
    tk.next("HIERARCHY")
    joints: list[_Joint] = []
    stack: list[int] = []  # open joints
    names: set[str] = set()
    done = False
    while True:
        tok = tk.peek()
        if tok is None:
            break
        word, ln, k = tok
        up = word.upper()
        if done:
            if up == "ROOT":
                raise BvhError("a second ROOT is not supported", source, ln)
            if word == "}":
                raise BvhError("unmatched '}'", source, ln)
            raise BvhError(f"unexpected {word!r} after the hierarchy (expected MOTION)", source, ln)
        tk.next(word)
        if up in ("ROOT", "JOINT"):
            if up == "ROOT" and joints:
                raise BvhError("a second ROOT inside the hierarchy", source, ln)
            if up == "JOINT" and not stack:
                raise BvhError("JOINT outside of the ROOT's braces", source, ln)
            rest = tk.rest_of_line(ln, k)
            brace_on_line = bool(rest) and rest[-1] == "{"
            if brace_on_line:
                rest = rest[:-1]
            elif rest and rest[-1].endswith("{"):  # "ROOT Hips{"
                rest = rest[:-1] + [rest[-1][:-1]]
                brace_on_line = True
            name = " ".join(rest)
            if not name:
                raise BvhError(f"{word} without a name", source, ln)
            if name in names:
                base, n = name, 1
                while f"{base}.{n:03d}" in names:
                    n += 1
                name = f"{base}.{n:03d}"
                warns.append(f"{source}, line {ln}: duplicate joint name {base!r} renamed {name!r}")
            names.add(name)
            if len(joints) == MAX_JOINTS:  # lines ending in a lone CR escape the count above
                raise BvhError(f"more than {MAX_JOINTS} joints: not a skeleton this program reads", source, ln)
            joints.append(_Joint(name, stack[-1] if stack else -1, ln))
            if not brace_on_line:
                b, bln, _ = tk.next(f"'{{' opening joint {name!r}")
                if b != "{":
                    raise BvhError(f"missing '{{' after {word} {name!r} (found {b!r})", source, bln)
            stack.append(len(joints) - 1)
        elif up == "END":
            if not stack:
                raise BvhError("End Site outside of any joint", source, ln)
            rest = tk.rest_of_line(ln, k)  # "Site", possibly followed by "{"
            if not (rest and rest[-1] == "{"):
                b, bln, _ = tk.next("'{' opening End Site")
                if b != "{":
                    raise BvhError(f"missing '{{' after End Site (found {b!r})", source, bln)
            o, oln, _ = tk.next("OFFSET of End Site")
            if o.upper() != "OFFSET":
                raise BvhError(f"expected OFFSET in End Site, found {o!r}", source, oln)
            off = tk.numbers(3, "End Site OFFSET")
            c, cln, _ = tk.next("'}' closing End Site")
            if c != "}":
                raise BvhError(f"missing '}}' closing End Site (found {c!r})", source, cln)
            j = joints[stack[-1]]
            if j.end_site is not None:
                warns.append(f"{source}, line {ln}: joint {j.name!r} has a second End Site; only the first is kept")
            else:
                j.end_site = off
        elif up == "OFFSET":
            if not stack:
                raise BvhError("OFFSET outside of any joint", source, ln)
            j = joints[stack[-1]]
            off = tk.numbers(3, f"OFFSET of {j.name!r}")
            if j.offset is not None:
                raise BvhError(f"second OFFSET for joint {j.name!r}", source, ln)
            j.offset = off
        elif up == "CHANNELS":
            if not stack:
                raise BvhError("CHANNELS outside of any joint", source, ln)
            j = joints[stack[-1]]
            cnt, cln, _ = tk.next("channel count")
            try:
                n = int(cnt)
            except ValueError:
                raise BvhError(f"channel count {cnt!r} is not a whole number", source, cln) from None
            if n < 0:
                raise BvhError(f"negative channel count {n}", source, cln)
            chans = []
            for _ in range(n):
                t = tk.peek()
                if t is None or t[0].lower() not in _CHANNEL_NAMES:
                    if t is None or t[0].upper() in ("JOINT", "END", "OFFSET", "CHANNELS", "{", "}") or t[0].upper() == "MOTION":
                        raise BvhError(f"CHANNELS declares {n} channels but lists {len(chans)}", source, ln)
                    raise BvhError(f"unknown channel {t[0]!r} in joint {j.name!r}", source, t[1])
                tk.next("channel")
                c = _CHANNEL_NAMES[t[0].lower()]
                if c in chans:
                    raise BvhError(f"channel {c} listed twice in joint {j.name!r}", source, t[1])
                chans.append(c)
            t = tk.peek()
            if t is not None and t[1] == ln and t[0].lower() in _CHANNEL_NAMES:
                raise BvhError(f"CHANNELS declares {n} channels but lists more", source, ln)
            if j.channels:
                raise BvhError(f"second CHANNELS for joint {j.name!r}", source, ln)
            j.channels = tuple(chans)
        elif word == "}":
            if not stack:
                raise BvhError("unmatched '}'", source, ln)
            stack.pop()
            if not stack:
                done = True
        elif word == "{":
            raise BvhError("unexpected '{'", source, ln)
        else:
            raise BvhError(f"unexpected {word!r} in the hierarchy", source, ln)
    if not joints:
        raise BvhError("the hierarchy has no ROOT", source, motion_line or tk.last_line)
    if stack:
        j = joints[stack[-1]]
        where = "MOTION" if motion_line is not None else "the end of the file"
        raise BvhError(
            f"missing '}}' closing joint {j.name!r} (opened at line {j.line}) before {where}",
            source,
            motion_line if motion_line is not None else tk.last_line,
        )
    if motion_line is None:
        raise BvhError("no MOTION section after the hierarchy", source, tk.last_line)
    for j in joints:
        if j.offset is None:
            warns.append(f"{source}, line {j.line}: joint {j.name!r} has no OFFSET; using 0 0 0")
            j.offset = (0.0, 0.0, 0.0)
    return _Header(joints, frames, frame_time, data_start, data_line)


def _parse_motion_block(
    text: str, header: _Header, source: str, warns: list[str], ascii_bytes: bytearray | None = None
) -> np.ndarray:
    """The MOTION rows as a float array ``[F, C]``, C the total channel count.

    The block is scanned once, as bytes: a compiled kernel (:func:`_scan_kernel`) parses every
    value and counts the values on each row (a line that is not blank); without numba's JIT the
    same happens with one ``numpy.fromstring`` over the block and array arithmetic on the bytes
    for the counts. No Python code runs per value or per row unless there is an error to
    report. The rows beyond the budget (:func:`_max_frames`) are refused at the first of them,
    before the values or the document are allocated: the kernel's arrays are sized by it.
    """
    joints = header.joints
    n_ch = sum(len(j.channels) for j in joints)
    max_frames = _max_frames(len(joints), n_ch)
    if ascii_bytes is not None:  # char offsets are byte offsets
        buf, off = ascii_bytes, header.data_start
    else:
        buf = text.encode("utf-8", "surrogatepass")
        off = len(text[: header.data_start].encode("utf-8", "surrogatepass"))
    raw = np.frombuffer(buf, dtype=np.uint8, offset=off) if len(buf) > off else np.zeros(0, np.uint8)
    flat = None
    slow = np.zeros((0, 4), np.int64)
    if _kernel_enabled() and raw.size:
        rows, counts, n_lines, over, flat, slow = _scan_with_kernel(raw, buf, off, n_ch, max_frames)
    else:
        per_line = _line_token_counts(raw)
        n_lines = int(per_line.size)
        rows = np.flatnonzero(per_line)  # data lines that are not blank (0-based within the block)
        over = int(rows[max_frames]) if rows.size > max_frames else -1
        rows = rows[:max_frames]
        counts = per_line[rows]
    n_rows = rows.size
    if n_ch == 0:
        if n_rows or over >= 0:
            raise BvhError(
                "the hierarchy has no channels but the MOTION block holds values",
                source,
                header.data_line + (int(rows[0]) if n_rows else over),
            )
        # Rows without values are blank lines (what format_bvh writes): a declared count beyond
        # the lines present (``Frames: 999999999999`` over an empty block) must not allocate,
        # and the lines present count toward the budget.
        n_rows = min(header.declared_frames, n_lines)
        if n_rows > max_frames:
            _raise_budget(header, source, max_frames, header.data_line + max_frames)
        values = np.zeros((n_rows, 0))
    else:
        bad = np.flatnonzero(counts != n_ch)
        if bad.size:
            frame = int(bad[0])
            raise BvhError(
                f"frame {frame} has {int(counts[frame])} values, expected {n_ch} (one per channel)",
                source,
                header.data_line + int(rows[frame]),
            )
        if over >= 0:
            _raise_budget(header, source, max_frames, header.data_line + over)
        if n_rows == 0:
            values = np.zeros((0, n_ch))
        else:
            if flat is not None and slow is not None:
                # The few values the kernel leaves to Python: long mantissas, huge exponents,
                # nan/inf, and anything that is not a number (reported here, with its line).
                for idx, s0, s1, ln in slow.tolist():
                    tok = raw[s0:s1].tobytes().decode("utf-8", "replace")
                    if not _NUMBER.match(tok) and tok.lower().lstrip("+-") not in ("nan", "inf", "infinity"):
                        frame = int(np.searchsorted(rows, ln))
                        j, name = _channel_at(joints, idx - frame * n_ch)
                        raise BvhError(
                            f"frame {frame}: {tok!r} ({joints[j].name}.{name}) is not a number",
                            source,
                            header.data_line + ln,
                        )
                    flat[idx] = float(tok)
            else:
                data = raw.tobytes().decode("utf-8", "surrogatepass")
                flat = _fromstring_values(data, raw, rows, n_rows * n_ch, header, source)
            values = flat.reshape(n_rows, n_ch)
            finite = np.isfinite(values)
            if not finite.all():
                f, c = (int(x) for x in np.argwhere(~finite)[0])
                j, name = _channel_at(joints, c)
                raise BvhError(
                    f"frame {f}: value {float(values[f, c])!r} of {joints[j].name}.{name} is not finite",
                    source,
                    header.data_line + int(rows[f]),
                )
    if header.declared_frames != n_rows:
        warns.append(
            f"{source}: declares {header.declared_frames} frames but holds {n_rows} rows; "
            f"{'all ' if n_rows > header.declared_frames else 'only '}{n_rows} read"
        )
    return values


def _max_frames(n_joints: int, n_channels: int) -> int:
    """Most frames a motion of ``n_joints`` joints and ``n_channels`` values a frame may hold
    (:data:`MAX_MOTION_CELLS`, :data:`MAX_MOTION_VALUES`)."""
    cap = MAX_MOTION_CELLS // max(n_joints, 1)
    return min(cap, MAX_MOTION_VALUES // n_channels) if n_channels else cap


def _raise_budget(header: _Header, source: str, max_frames: int, line: int) -> None:
    n_j = len(header.joints)
    n_ch = sum(len(j.channels) for j in header.joints)
    raise BvhError(
        f"more than {max_frames:,} frames of {n_j} joints and {n_ch} channels: over the "
        f"{MAX_MOTION_CELLS:,} joint poses or {MAX_MOTION_VALUES:,} values this reader holds",
        source,
        line,
    )


def _line_ends(raw: np.ndarray) -> np.ndarray:
    """Byte offsets of the line ends: LF, or a CR not followed by LF (old Mac files, mixed)."""
    if not raw.size:
        return np.zeros(0, np.int64)
    cr_alone = (raw[:-1] == 13) & (raw[1:] != 10)
    return np.flatnonzero(np.concatenate([(raw[:-1] == 10) | cr_alone, [raw[-1] in (10, 13)]]))


def _line_token_counts(raw: np.ndarray) -> np.ndarray:
    """Number of whitespace-separated tokens on each line ``[n_line_ends + 1]`` (numpy only).

    A token starts where a byte > 32 follows a byte <= 32 (or the start).
    """
    eol = _line_ends(raw)
    if raw.size:
        space = raw <= 32
        starts = np.flatnonzero(~space & np.concatenate([[True], space[:-1]]))
    else:
        starts = np.zeros(0, np.int64)
    bounds = np.concatenate([eol, [raw.size]])
    return np.diff(np.concatenate([[0], np.searchsorted(starts, bounds)]))


def _fromstring_values(data: str, raw: np.ndarray, rows: np.ndarray, n_values: int, header: _Header, source: str):
    """All values of the block with one ``numpy.fromstring`` (the path without the kernel)."""
    try:
        flat = np.fromstring(data, dtype=np.float64, sep=" ")
    except ValueError:
        flat = None
    if flat is None or flat.size != n_values:
        _raise_bad_value(data, _line_ends(raw), rows, header, source)
        try:  # every token looks like a number, yet numpy refused one: let float() decide
            flat = np.array(data.split(), dtype=np.float64)
        except ValueError as e:
            raise BvhError(f"MOTION block: {e}", source, header.data_line) from None
        if flat.size != n_values:
            raise BvhError(f"MOTION block holds {flat.size} values, expected {n_values}", source, header.data_line)
    return flat


# --- compiled scanner -----------------------------------------------------------------------

_SLOW_CAPACITY = 4096  # tokens left to Python per block; beyond that numpy parses the block


def _kernel_enabled() -> bool:
    """Whether the compiled scanner is used (numba present and its JIT not disabled)."""
    return _scan_kernel is not None and not _numba_config.DISABLE_JIT


def _scan_with_kernel(raw: np.ndarray, buf, off: int, n_ch: int, max_frames: int):
    """Scan a block with the kernel, its arrays sized by the budget and the line count.

    Parameters
    ----------
    raw : uint8 array [n]
        The block's bytes (a view of ``buf`` from ``off``).
    buf : bytes or bytearray
        The buffer ``raw`` views, whose line ends are counted without a copy.
    off : int
    n_ch : int
        Values a row must hold.
    max_frames : int
        Rows accepted; the first one past them stops the scan.

    Returns
    -------
    rows : int64 array [R]
        Block line index of each row (line that is not blank), R <= ``max_frames``.
    counts : int64 array [R]
        Values on each row.
    n_lines : int
        Lines of the block (exact only when ``over`` is -1).
    over : int
        Block line index of the first row past ``max_frames``, or -1.
    flat : float array [R * n_ch] or None
        The values in file order when every row holds ``n_ch`` of them; None when the kernel
        left too many to Python (numpy must then parse the block).
    slow : int64 array [k, 4] or None
        (value index, byte start, byte end, line) of the values left to Python.
    """
    # An upper bound (a CRLF counts twice), from the buffer itself: no temporary array.
    n_lines = buf.count(b"\n", off) + buf.count(b"\r", off) + 1
    cap_rows = min(max_frames, n_lines)
    out = np.empty(cap_rows * n_ch)
    rows = np.zeros(cap_rows, np.int64)
    counts = np.zeros(cap_rows, np.int64)
    slow = np.zeros((_SLOW_CAPACITY, 4), np.int64)
    n_tok, n_rows, n_slow, over, lines = _scan_kernel(raw, out, rows, counts, slow)
    rows, counts = rows[:n_rows], counts[:n_rows]
    # Tight unless blank lines were many: a view then, else a copy that frees the rest.
    flat = out[:n_tok] if 2 * n_tok >= out.size else out[:n_tok].copy()
    if n_slow > _SLOW_CAPACITY:
        return rows, counts, lines, over, None, None
    return rows, counts, lines, over, flat, slow[:n_slow]


def _scan_kernel_py(buf, out, rows, counts, slow):
    """Parse whitespace-separated decimal numbers in ``buf`` (uint8) and count them per row.

    A row is a line (lines end at LF or a lone CR) that holds a token. Writes the values to
    ``out`` (as many as it holds: a row with too many values is for the caller to report from
    ``counts``), each row's line index to ``rows`` and its token count to ``counts``, and stops
    at the first row past ``rows.size``. Returns (tokens, rows, slow tokens, line index of the
    row it stopped at or -1, lines). A value is computed here only on the exact fast path of
    :func:`storage._numscan.scan_decimal` (bit-identical to strtod). Everything else (longer
    mantissas, big exponents, nan/inf, malformed tokens) is listed in ``slow`` as (value index,
    start, end, line) for Python to parse or report.
    """
    n = buf.size
    i = 0
    ntok = 0
    line = 0
    nslow = 0
    nrows = 0
    row_line = -1  # line of the row being read
    cap = slow.shape[0]
    cap_out = out.size
    cap_rows = rows.size
    while i < n:
        c = buf[i]
        if c <= 32:
            if c == 10 or (c == 13 and not (i + 1 < n and buf[i + 1] == 10)):
                line += 1
            i += 1
            continue
        if row_line != line:
            if nrows == cap_rows:
                return ntok, nrows, nslow, line, line + 1
            rows[nrows] = line
            nrows += 1
            row_line = line
        start = i
        v, k = scan_decimal(buf, i, n)
        if ntok < cap_out:
            out[ntok] = v
            if v != v:  # NaN: a token for Python's float to parse or refuse
                if nslow < cap:
                    slow[nslow, 0] = ntok
                    slow[nslow, 1] = start
                    slow[nslow, 2] = k
                    slow[nslow, 3] = line
                nslow += 1
        counts[nrows - 1] += 1
        ntok += 1
        i = k
    return ntok, nrows, nslow, -1, line + 1


try:  # numba is a dependency of the project, but the reader works without it
    import numba as _numba
    from numba.core import config as _numba_config

    _scan_kernel = _numba.njit(cache=True, nogil=True)(_scan_kernel_py)
except ImportError:  # pragma: no cover
    _scan_kernel = None
    _numba_config = None


def _channel_at(joints: list, col: int) -> tuple[int, str]:
    for j, jt in enumerate(joints):
        if col < len(jt.channels):
            return j, jt.channels[col]
        col -= len(jt.channels)
    raise IndexError(col)


def _raise_bad_value(data: str, eol: np.ndarray, rows: np.ndarray, header: _Header, source: str) -> None:
    """Find and report the first value numpy could not parse (only runs on a broken file)."""
    starts = np.concatenate([[0], eol + 1])
    raw = data.encode("utf-8", "surrogatepass")
    for frame, r in enumerate(rows):
        r = int(r)
        end = int(eol[r]) if r < eol.size else len(raw)
        line = raw[int(starts[r]) : end].decode("utf-8", "replace")
        for col, tok in enumerate(line.split()):
            if not _NUMBER.match(tok) and tok.lower().lstrip("+-") not in ("nan", "inf", "infinity"):
                j, name = _channel_at(header.joints, col)
                raise BvhError(
                    f"frame {frame}: {tok!r} ({header.joints[j].name}.{name}) is not a number",
                    source,
                    header.data_line + r,
                )


def _rotation_order(channels: Sequence[str]) -> str | None:
    """Order of the rotation channels as listed, missing axes appended; None without any."""
    axes = [c[0] for c in channels if c in ROTATION_CHANNELS]
    if not axes:
        return None
    return "".join(axes) + "".join(a for a in "XYZ" if a not in axes)


# Frames x joints turned into quaternions at a time by _build_document (tens of MB of temporaries).
_BUILD_CELLS = 1 << 18


def _build_document(header: _Header, values: np.ndarray, source: str, warns: list[str]) -> BvhDocument:
    joints = header.joints
    n_j = len(joints)
    n_f = values.shape[0]
    offsets = np.array([j.offset for j in joints], dtype=np.float64)
    orders = [_rotation_order(j.channels) for j in joints]
    present = [o for o in orders if o]
    default = max(set(present), key=present.count) if present else "ZYX"
    orders = [o or default for o in orders]

    # Column bookkeeping: (column, joint, axis) for positions, (column, joint, slot) for angles.
    pos_cols, pos_j, pos_ax = [], [], []
    rot_cols, rot_j, rot_slot = [], [], []
    col = 0
    for j, jt in enumerate(joints):
        for c in jt.channels:
            if c in POSITION_CHANNELS:
                pos_cols.append(col), pos_j.append(j), pos_ax.append(_AXIS[c[0]])
            else:
                rot_cols.append(col), rot_j.append(j), rot_slot.append(orders[j].index(c[0]))
            col += 1

    rotations = np.empty((n_f, n_j, 4))
    order_arr = np.array(orders)
    by_order = [(o, np.flatnonzero(order_arr == o)) for o in sorted(set(orders))]
    # In blocks of frames: the angles and from_euler's temporaries are several times the
    # quaternions' size, and each frame's quaternions depend on its own angles only.
    step = max(1, _BUILD_CELLS // max(n_j, 1))
    for a in range(0, n_f, step):
        v = values[a : a + step]
        angles = np.zeros((v.shape[0], n_j, 3))
        angles[:, rot_j, rot_slot] = v[:, rot_cols]
        for o, idx in by_order:
            rotations[a : a + step, idx] = quat.from_euler(angles[:, idx], o)

    if any(j > 0 for j in pos_j):
        local = np.broadcast_to(offsets, (n_f, n_j, 3)).copy()
        local[:, pos_j, pos_ax] = values[:, pos_cols]
        root_positions = local[:, 0].copy()
        translations = local
    else:  # only the root moves: no [F, J, 3] positions to hold
        root_positions = np.broadcast_to(offsets[0], (n_f, 3)).copy()
        root_positions[:, pos_ax] = values[:, pos_cols]
        translations = None

    skeleton = Skeleton(tuple(j.name for j in joints), [j.parent for j in joints], offsets, tuple(orders))
    fps = 1.0 / header.frame_time
    motion = Motion(skeleton, rotations, root_positions, fps, translations)
    end_sites = {}
    for j, jt in enumerate(joints):
        if jt.end_site is not None:
            e = np.array(jt.end_site, dtype=np.float64)
            e.setflags(write=False)
            end_sites[j] = e
    values = np.ascontiguousarray(values)
    values.setflags(write=False)
    return BvhDocument(
        skeleton=skeleton,
        motion=motion,
        end_sites=end_sites,
        channels=tuple(j.channels for j in joints),
        values=values,
        frame_time=header.frame_time,
        warnings=tuple(warns),
        source=source,
    )


# --------------------------------------------------------------------------------------------
# Writing


def default_channels(skeleton: Skeleton, with_translations: bool = False) -> tuple[tuple[str, ...], ...]:
    """The channels :func:`write_bvh` writes when given none.

    The root gets ``Xposition Yposition Zposition`` and its three rotations in
    ``skeleton.orders[0]``; other joints their rotations in their order, preceded by the three
    position channels when ``with_translations``.
    """
    out = []
    for j, o in enumerate(skeleton.orders):
        rot = tuple(f"{a}rotation" for a in o)
        out.append(POSITION_CHANNELS + rot if (j == 0 or with_translations) else rot)
    return tuple(out)


def channel_values(motion: Motion, channels: Sequence[Sequence[str]] | None = None, tol: float = 1e-6) -> np.ndarray:
    """The MOTION block ``[F, C]`` that represents ``motion`` with ``channels``.

    Angles are in degrees, Euler order per joint as its rotation channels are listed; positions
    are ``root_positions`` for the root and ``translations`` (or the OFFSETs) for other joints.

    Parameters
    ----------
    motion : Motion
    channels : per joint sequence of channel names, or None for :func:`default_channels`.
    tol : float
        Largest value (degrees or length units) a rotation axis or position left out of
        ``channels`` may hold: more would be silently lost, so it raises ValueError.
    """
    sk = motion.skeleton
    if channels is None:
        channels = default_channels(sk, motion.translations is not None)
    channels = _check_channels(channels, sk.n_joints)
    n_f, n_j = motion.n_frames, sk.n_joints
    orders = [_rotation_order(c) or sk.orders[j] for j, c in enumerate(channels)]
    angles = np.empty((n_f, n_j, 3))
    order_arr = np.array(orders)
    for o in sorted(set(orders)):
        idx = np.flatnonzero(order_arr == o)
        angles[:, idx] = quat.to_euler(motion.rotations[:, idx], o)
    if motion.translations is not None:
        local = np.array(motion.translations)
    else:
        local = np.broadcast_to(sk.offsets, (n_f, n_j, 3)).copy()
    local[:, 0] = motion.root_positions

    cols = []
    for j, chans in enumerate(channels):
        axes = [c[0] for c in chans if c in ROTATION_CHANNELS]
        for k in range(len(axes), 3):  # rotation axes that are not written must be zero
            a = orders[j][k]
            if n_f and np.max(np.abs(angles[:, j, k])) > tol:
                raise ValueError(
                    f"joint {sk.names[j]!r} rotates about {a} (up to {np.max(np.abs(angles[:, j, k])):.6g} deg) "
                    f"but its channels {tuple(chans)} have no {a}rotation"
                )
        for a in "XYZ":
            if f"{a}position" not in chans and n_f:
                dev = np.max(np.abs(local[:, j, _AXIS[a]] - sk.offsets[j, _AXIS[a]]))
                if dev > tol:
                    raise ValueError(
                        f"joint {sk.names[j]!r} moves along {a} (by up to {dev:.6g}) "
                        f"but its channels {tuple(chans)} have no {a}position"
                    )
        for c in chans:
            if c in POSITION_CHANNELS:
                cols.append(local[:, j, _AXIS[c[0]]])
            else:
                cols.append(angles[:, j, orders[j].index(c[0])])
    if not cols:
        return np.zeros((n_f, 0))
    return np.stack(cols, axis=1)


def _check_channels(channels, n_j: int) -> tuple[tuple[str, ...], ...]:
    if len(channels) != n_j:
        raise ValueError(f"channels must list {n_j} joints, got {len(channels)}")
    out = []
    for j, chans in enumerate(channels):
        norm = []
        for c in chans:
            if c.lower() not in _CHANNEL_NAMES:
                raise ValueError(f"unknown channel {c!r} for joint {j}")
            norm.append(_CHANNEL_NAMES[c.lower()])
        if len(set(norm)) != len(norm):
            raise ValueError(f"joint {j} lists a channel twice: {tuple(chans)}")
        out.append(tuple(norm))
    return tuple(out)


def format_bvh(
    skeleton: Skeleton,
    motion: Motion,
    end_sites: Mapping[int, np.ndarray] | None = None,
    channels: Sequence[Sequence[str]] | None = None,
    precision: int = 6,
    frame_time: float | None = None,
) -> str:
    """BVH text for ``motion`` (see :func:`write_bvh` for the parameters)."""
    if motion.skeleton is not skeleton and (
        motion.skeleton.n_joints != skeleton.n_joints
        or not np.array_equal(motion.skeleton.parents, skeleton.parents)
    ):
        raise ValueError("motion is for a different skeleton")
    motion = Motion(skeleton, motion.rotations, motion.root_positions, motion.fps, motion.translations)
    if channels is None:
        channels = default_channels(skeleton, motion.translations is not None)
    channels = _check_channels(channels, skeleton.n_joints)
    values = channel_values(motion, channels, tol=0.5 * 10.0 ** (-precision))
    end_sites = dict(end_sites or {})
    for name in skeleton.names:
        if not name.strip() or any(ch in name for ch in "{}\r\n") or name != name.strip():
            raise ValueError(f"joint name {name!r} cannot be written to BVH")
    p = int(precision)
    num = f"%.{p}f"

    def vec(v) -> str:
        v = np.where(np.abs(v) < 0.5 * 10.0**-p, 0.0, v)  # no "-0.000000"
        return " ".join(num % x for x in v)

    out = ["HIERARCHY"]
    children = [[] for _ in range(skeleton.n_joints)]
    for j in range(1, skeleton.n_joints):
        children[int(skeleton.parents[j])].append(j)

    # Iterative depth-first walk; the file order must be the skeleton order for the columns.
    order_seen = []
    todo: list[tuple[int, int, bool]] = [(0, 0, False)]
    while todo:
        j, depth, closing = todo.pop()
        ind = "\t" * depth
        if closing:
            if j in end_sites:
                out += [f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {vec(np.asarray(end_sites[j], float))}", f"{ind}\t}}"]
            out.append(f"{ind}}}")
            continue
        order_seen.append(j)
        out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {skeleton.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {vec(skeleton.offsets[j])}")
        ch = channels[j]
        out.append(f"{ind}\tCHANNELS {len(ch)}" + "".join(" " + c for c in ch))
        todo.append((j, depth, True))
        for c in reversed(children[j]):
            todo.append((c, depth + 1, False))
    if order_seen != list(range(skeleton.n_joints)):
        raise ValueError("skeleton joints must be in depth-first order to be written as BVH")
    ft = (1.0 / motion.fps) if frame_time is None else float(frame_time)
    # repr: the shortest text that reads back as the same float (0.0083333 stays 0.0083333).
    out += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {ft!r}"]
    head = "\n".join(out) + "\n"
    if values.shape[1] == 0:
        return head + "\n" * motion.n_frames
    values = np.where(np.abs(values) < 0.5 * 10.0**-p, 0.0, values)
    row = " ".join([num] * values.shape[1])
    # C-level %-formatting per row; the text is the slow part of writing.
    body = "\n".join([row % tuple(r) for r in values.tolist()])
    return head + body + ("\n" if motion.n_frames else "")


def write_bvh(
    path: str | os.PathLike,
    skeleton: Skeleton,
    motion: Motion,
    end_sites: Mapping[int, np.ndarray] | None = None,
    channels: Sequence[Sequence[str]] | None = None,
    precision: int = 6,
    frame_time: float | None = None,
) -> None:
    """Write a BVH file atomically (temporary file in the same folder, fsync, rename).

    Parameters
    ----------
    path : str or path-like
    skeleton : Skeleton
        Joints in depth-first order (as :func:`read_bvh` gives them); ``orders`` gives each
        joint's Euler order when ``channels`` is None.
    motion : Motion
        Its ``rotations`` become Euler angles in degrees; ``root_positions`` the root's
        position channels; ``translations`` (if not None) the other joints' position channels.
    end_sites : dict int -> array [3], optional
        End Site offsets to write, by joint index (leaves without one get none).
    channels : per joint sequence of channel names, optional
        Channels to write, e.g. a document's ``channels`` to re-emit a file as it was. Default:
        :func:`default_channels` (root 6, others 3, plus 3 positions each when
        ``motion.translations`` is given).
    precision : int
        Digits after the decimal point (``%.6f``).
    frame_time : float, optional
        Seconds per frame to write; default ``1 / motion.fps``.

    Raises
    ------
    ValueError
        Channels that cannot hold the motion (a rotation about an axis with no channel), names
        that BVH cannot hold, joints not in depth-first order.
    """
    text = format_bvh(skeleton, motion, end_sites, channels, precision, frame_time)
    atomic_write_text(Path(path), text)


def write_document(path: str | os.PathLike, doc: BvhDocument, precision: int = 6) -> None:
    """Write a :class:`BvhDocument` back with its own channels, End Sites and frame time."""
    write_bvh(path, doc.skeleton, doc.motion, doc.end_sites, doc.channels, precision, doc.frame_time)
