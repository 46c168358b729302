"""The shared decimal scanner (storage/_numscan.py) of the compiled BVH and AMC readers.

Where it gives a value (not NaN) it must be bit-identical to Python's ``float`` of the token,
compiled (as the readers run it) and as plain Python; it must give one for every plain number
of at most 15 significant digits with a small exponent; it must leave malformed tokens
(``1.2.3``) to Python; and it must stop at the end it is given or at whitespace.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sketchanim.storage import _numscan
from sketchanim.storage._numscan import scan_decimal

numba = pytest.importorskip("numba")


@numba.njit(cache=False)
def _compiled(buf, i, end):
    return scan_decimal(buf, i, end)  # inlined here, as in the readers' kernels


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _scan(text: str, compiled: bool, end: int | None = None):
    buf = np.frombuffer(text.encode("ascii"), np.uint8)
    fn = _compiled if compiled else scan_decimal.py_func
    v, j = fn(buf, 0, buf.size if end is None else end)
    return float(v), int(j), not math.isnan(v)


CASES = ["0", "-0", "-0.0", "+0", "1", "-1", "+7", "1.", ".5", "-.5", "0.1", "123.456", "-98.7654321",
         "1e5", "1E-5", "2.5e+3", "-3.25e-7", "0.000000000000000000001", "999999999999999", "1234567890.12345",
         "1e22", "1e-22", "4.9e-10", "00000123.4500000", "6.02214076e23", "1e23", "12345678901234567",
         "1e400", "1e-400", "nan", "inf", "-", "+", ".", "e5", "1e", "1e+", "1.2.3", "12abc", "--1"]


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("text", CASES)
def test_exact_values_match_float_bit_for_bit(text, compiled):
    v, j, ok = _scan(text, compiled)
    whole = ok and j == len(text)
    try:
        ref = float(text)
    except ValueError:
        ref = None
    if whole:
        assert ref is not None and _bits(v) == _bits(ref), (text, v, ref)
    if ref is not None and math.isfinite(ref) and text not in ("1e23", "6.02214076e23", "12345678901234567", "1e-400"):
        assert whole, (text, j, ok)  # plain numbers are on the fast path
    assert j == len(text)  # the whole token is consumed, number or not
    if text in ("1.2.3", "12abc"):
        assert not ok  # bytes after the number: Python decides
    if text in ("nan", "inf", "-", "+", ".", "e5", "--1", "1e", "1e+"):
        assert not ok


@pytest.mark.parametrize("compiled", [False, True])
def test_end_and_whitespace_bound_the_token(compiled):
    assert _scan("123456", compiled, end=3) == (123.0, 3, True)
    assert _scan("1.5e3", compiled, end=3) == (1.5, 3, True)
    assert _scan("1.5e3", compiled, end=4)[1:] == (4, False)  # an exponent without digits
    assert _scan("-", compiled, end=1)[1:] == (1, False)
    assert _scan("-2.5\t7", compiled) == (-2.5, 4, True)
    assert _scan("12ab 3", compiled)[1:] == (4, False)
    assert _scan("4\x00", compiled) == (4.0, 1, True)  # control bytes separate tokens (<= 32)


digits = st.text("0123456789", min_size=1, max_size=17)


@settings(max_examples=400, derandomize=True, database=None, deadline=None)
@given(sign=st.sampled_from(["", "-", "+"]), whole=digits, frac=st.none() | st.text("0123456789", max_size=17),
       exp=st.none() | st.integers(-40, 40))
def test_random_decimals(sign, whole, frac, exp):
    text = sign + whole + ("" if frac is None else "." + frac) + ("" if exp is None else f"e{exp}")
    ref = float(text)
    for compiled in (False, True):
        v, j, ok = _scan(text, compiled)
        if ok:
            assert j == len(text) and _bits(v) == _bits(ref), (text, v, ref)
        sig = (whole + (frac or "")).lstrip("0")
        if len(sig) <= 15 and abs((exp or 0) - len(frac or "")) <= 22 and (whole + (frac or "")).strip("0"):
            assert ok, text  # on the fast path, so no Python per value
    assert _numscan.POW10[22] == 1e22 and len(_numscan.POW10) == 23
