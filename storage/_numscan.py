"""The decimal-number scanner shared by the compiled BVH and AMC readers.

:func:`scan_decimal` parses one whitespace-delimited decimal number from a byte buffer on the
exact fast path: at most 15 significant digits and a power of ten within 1e+-22, so the value
is one correctly rounded IEEE multiply or divide of two exactly representable doubles and
therefore bit-identical to Python's ``float`` (strtod). Everything else (longer mantissas,
larger exponents, ``nan``/``inf``, malformed tokens) is reported as not exact, for the caller to
hand to Python. It is a plain Python function that numba compiles into the kernels that call it
(``register_jitable``: inlined in their machine code, so no call overhead per value), which
keeps one copy of the digit loop for storage/bvh.py's MOTION scanner and storage/asfamc.py's AMC
scanner.

Both readers also share the budgets :data:`MAX_MOTION_CELLS` and :data:`MAX_MOTION_VALUES`
and :func:`read_bounded`: the file read in chunks, refused
(:class:`TextLimitError`) when it is larger than their limit or holds a line longer than
theirs, before the oversized part is held in memory.
"""

from __future__ import annotations

import os

import numpy as np

try:  # numba is a dependency; without it the readers take their numpy / reference paths
    from numba import njit as _njit

    # Inlined into the calling kernel's IR: a plain numba call per value cost the BVH scanner
    # about a third of its speed (and an ordinary LLVM-level call about as much).
    _inline = _njit(inline="always")
except ImportError:  # pragma: no cover
    def _inline(fn):
        return fn

#: 10**k for k = 0..22, the powers of ten a double holds exactly. A tuple: a compile-time
#: constant in the kernels (an array argument costs a reference count per call).
POW10 = tuple(10.0**k for k in range(23))


@_inline
def scan_decimal(buf, i, end):
    """Parse the whitespace-delimited token that starts at ``buf[i]`` (bytes, uint8) as a
    decimal number, reading no further than ``end``.

    A number is an optional sign, digits with an optional point (``1``, ``1.``, ``.5``,
    ``-0.25``) and an optional exponent (``e``/``E``, optional sign, digits); the token ends at
    the first byte <= 32 (space, tab, line ends, control bytes) or at ``end``.

    Parameters
    ----------
    buf : uint8 array [n]
    i : int
        Index of the token's first byte.
    end : int
        Index just past the last byte that may belong to the number (the buffer's size, or the
        token's end when the caller knows it).

    Returns
    -------
    value : float
        The number (``-0.0`` for a negative zero) when it is exact: the correctly rounded value
        of the token ``buf[i:k]``. NaN when Python must parse or refuse the token instead (over
        15 significant digits, a power of ten beyond +-22, ``nan``/``inf``, no digits, an
        exponent without digits, bytes after the number such as ``1.2.3`` or ``12abc``).
    k : int
        Index just past the token (its first whitespace byte, or ``end``).
    """
    j = i
    neg = False
    if j < end and buf[j] == 45:
        neg = True
        j += 1
    elif j < end and buf[j] == 43:
        j += 1
    m = 0
    nd = 0
    e10 = 0
    digits = 0
    ok = True
    while j < end:
        # one load and a range test per byte (two loads per byte cost the BVH scanner ~10 %)
        d = int(buf[j]) - 48  # int: plain Python must not do uint8 arithmetic
        if d < 0 or d > 9:
            break
        if m == 0 and d == 0:
            pass  # leading zeros carry no significant digit
        elif nd < 18:
            m = m * 10 + d
            nd += 1
        else:
            ok = False
        digits += 1
        j += 1
    if j < end and buf[j] == 46:
        j += 1
        while j < end:
            d = int(buf[j]) - 48
            if d < 0 or d > 9:
                break
            if m == 0 and d == 0:
                e10 -= 1
            elif nd < 18:
                m = m * 10 + d
                nd += 1
                e10 -= 1
            else:
                ok = False
            digits += 1
            j += 1
    if digits == 0:
        ok = False
    if ok and j < end and (buf[j] == 101 or buf[j] == 69):
        j += 1
        es = 1
        if j < end and (buf[j] == 43 or buf[j] == 45):
            if buf[j] == 45:
                es = -1
            j += 1
        ed = 0
        ev = 0
        while j < end:
            d = int(buf[j]) - 48
            if d < 0 or d > 9:
                break
            if ev < 100000:  # bounded: "1e99999999999" must not overflow the int
                ev = ev * 10 + d
            ed += 1
            j += 1
        if ed == 0:
            ok = False
        e10 += es * ev
    k = j  # the token goes on to the next whitespace byte (or ``end``)
    while k < end and buf[k] > 32:
        k += 1
    if k != j:  # "1.2.3", "12abc", "nan", "inf": not a plain number
        ok = False
    if ok and m == 0:
        return (-0.0 if neg else 0.0), k
    if ok and nd <= 15 and e10 >= -22 and e10 <= 22:
        v = float(m)
        if e10 >= 0:
            v = v * POW10[e10]
        else:
            v = v / POW10[-e10]
        return (-v if neg else v), k
    return np.nan, k


# --- budgets on a motion ------------------------------------------------------------------------

# A document costs about 100 bytes per frame and joint (angles, quaternions, positions and their
# temporaries) and mapping it about as much again, and a value 8 bytes as parsed: 10^7 joint
# poses and 3e7 values keep a read well under 2 GB, where real takes are at most ~10^5 frames
# (14 minutes at 120 fps) of ~100 joints / ~300 channels (the longest CMU take: 2.4e4 frames of
# 31 joints). Without them a text line of two bytes is a frame of every joint: a 2 MB file of
# blank BVH rows under 20 joints took 5 GB, one of bare AMC frame numbers 6.8 GB.
#: Frames x joints a motion read from a file may hold (the BVH and AMC readers refuse more).
MAX_MOTION_CELLS = 10_000_000
#: Frames x values per frame (channels, dofs) a motion read from a file may hold.
MAX_MOTION_VALUES = 30_000_000


# --- bounded reading ---------------------------------------------------------------------------

#: Bytes read at a time by :func:`read_bounded`: a line over the limit is refused after at most
#: this much more than the limit has been read.
READ_CHUNK = 1 << 20


class TextLimitError(ValueError):
    """A file over a size limit or with a line over a length limit.

    Attributes
    ----------
    reason : str
    line : int or None
        1-based line number of the long line (lines end at LF, or at CR in a file without LF),
        None for the whole file.
    """

    def __init__(self, reason: str, line: int | None = None):
        self.reason, self.line = reason, line
        super().__init__(reason)


def read_bounded(path, *, max_bytes: int, max_line_bytes: int) -> bytearray:
    """The bytes of ``path``, read in :data:`READ_CHUNK` pieces with every line's length checked
    as it arrives, so that a hostile file costs no more memory than its legitimate part.

    Parameters
    ----------
    path : path-like
    max_bytes : int
        Largest file accepted (checked on the file's size before reading, and while reading:
        a pipe or device reports none).
    max_line_bytes : int
        Longest line accepted (bytes between line ends; LF and CR both end a line).

    Returns
    -------
    bytearray
        The whole file.

    Raises
    ------
    TextLimitError
        Too large, or a line too long (its line number given).
    OSError
        The file cannot be read.
    """
    buf = bytearray()
    with open(path, "rb") as fh:
        try:
            size = os.fstat(fh.fileno()).st_size
        except OSError:
            size = 0
        if size > max_bytes:
            raise TextLimitError(f"{size:,} bytes, more than the {max_bytes:,} this reader accepts")
        run = 0  # bytes of the current (unfinished) line so far
        n_lf = n_cr = 0  # line ends before this chunk
        while True:
            chunk = fh.read(READ_CHUNK)
            if not chunk:
                return buf
            if len(buf) + len(chunk) > max_bytes:
                raise TextLimitError(f"more than the {max_bytes:,} bytes this reader accepts")
            a = np.frombuffer(chunk, np.uint8)
            ends = np.flatnonzero((a == 10) | (a == 13))
            if ends.size:
                # lengths of the lines this chunk completes (the first continues the last chunk's)
                lengths = np.diff(ends, prepend=-1) - 1
                lengths[0] += run
                k = int(np.argmax(lengths))
                if lengths[k] > max_line_bytes:
                    start = 0 if k == 0 else int(ends[k - 1]) + 1
                    raise TextLimitError(f"a line of {int(lengths[k]):,} bytes, longer than the "
                                         f"{max_line_bytes:,} this reader accepts",
                                         _line_number(chunk, start, n_lf, n_cr))
                run = len(chunk) - int(ends[-1]) - 1
            else:
                run += len(chunk)
            if run > max_line_bytes:
                start = 0 if not ends.size else int(ends[-1]) + 1
                raise TextLimitError(f"a line longer than the {max_line_bytes:,} bytes this reader accepts",
                                     _line_number(chunk, start, n_lf, n_cr))
            n_lf += chunk.count(b"\n")
            n_cr += chunk.count(b"\r")
            buf += chunk


def _line_number(chunk: bytes, start: int, n_lf: int, n_cr: int) -> int:
    """1-based number of the line that begins at ``chunk[start]``, or that runs into the chunk
    from before when ``start`` is 0 (``n_lf`` / ``n_cr``: line ends before the chunk). Lines end
    at LF, or at CR in a file with no LF."""
    lf = n_lf + chunk.count(b"\n", 0, start)
    if n_lf or b"\n" in chunk:
        return lf + 1
    return n_cr + chunk.count(b"\r", 0, start) + 1
