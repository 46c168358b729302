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

This module is the entry point and holds the reading and the MOTION block's scanner; the
document and its errors are in ``bvh_document``, the HIERARCHY's parser in ``bvh_header``, the
writer in ``bvh_writer``.
"""

from __future__ import annotations

import os

import numpy as np

from ._numscan import MAX_MOTION_CELLS, MAX_MOTION_VALUES, TextLimitError, read_bounded, scan_decimal
# The names below are re-exported: ``sketchanim.storage.bvh`` is the public entry point of the
# BVH reader and writer. The MOTION block's parser and its compiled scanner stay in this module
# (the tests switch the scanner and the budgets here, by name).
from .bvh_document import POSITION_CHANNELS, ROTATION_CHANNELS, BvhDocument, BvhError, _build_document
from .bvh_header import _NUMBER, MAX_JOINTS, _Header, _parse_header  # noqa: F401
from .bvh_writer import channel_values, default_channels, format_bvh, write_bvh, write_document  # noqa: F401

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
