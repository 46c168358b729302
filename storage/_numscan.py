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
"""

from __future__ import annotations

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
