"""The compiled AMC scanner and bone-rotation kernel agree with the reference code.

The scanner must return exactly what the reference regular parser returns (same frame
numbers, bit-identical values), and hand back to it anything it is unsure of.
"""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.storage import asfamc as A

COUNTS = {"root": 6, "lfemur": 3, "ltibia": 1}


def _both(text: str):
    lines = text.splitlines()
    start, _ = A._amc_header("x.amc", lines)
    return A._parse_regular_py(lines, start, COUNTS), A._parse_regular(lines, start, COUNTS), \
        A._parse_regular_fast(lines, start, COUNTS)


def _same(r, q):
    assert (r is None) == (q is None)
    if r is None:
        return
    assert np.array_equal(r[0], q[0]) and r[2] == q[2]
    assert set(r[1]) == set(q[1])
    for k in r[1]:
        assert r[1][k].tobytes() == q[1][k].tobytes(), k


BODY = (":FULLY-SPECIFIED\n:DEGREES\n"
        "1\nroot 1.5 -2.25e1 .125 10 -0 3.14159265358979\nlfemur 1 2 3\nltibia -45.000\n"
        "2\nroot 1.0000000000000002 22 1e-30 0.1 1E+3 -7\nlfemur 0.30000000000000004 0 0\nltibia 12345678901234567890\n")


@pytest.mark.parametrize("text,fast_ok", [
    (BODY, True),
    (BODY.replace("\n", "\r\n"), True),
    (BODY.replace("ltibia -45.000", "ltibia nan"), True),  # Python's float decides (slow token)
    (BODY.replace("lfemur 1 2 3", "lfemur 1 2 3 # hi"), False),  # comments: reference
    (BODY.replace("2\nroot", "2\nrooot"), False),  # wrong name: reference (which refuses)
    (BODY.replace("2\nroot", "2.0\nroot"), False),  # frame number not an integer
    (BODY.replace("lfemur 1 2 3", "lfemur 1 2 \xa03"), False),  # non-ASCII
    (BODY.replace("ltibia 12345678901234567890\n", ""), False),  # truncated last frame
    (BODY.replace("lfemur 1 2 3", "lfemur 1 2 x"), True),  # not a number: both give None
])
def test_fast_scanner_equals_reference(text, fast_ok):
    ref, got, fast = _both(text)
    _same(ref, got)
    if fast_ok:
        _same(ref, fast)
    else:
        assert fast is None


def test_fast_scanner_on_cmu_files(mocap):
    for amc in sorted((mocap / "cmu-asfamc").rglob("*.amc"))[:6]:
        asf = A.read_asf(A.find_asf_for(amc))
        lines = A._read_lines(amc)
        start, _ = A._amc_header(amc, lines)
        counts = A._bone_counts(asf)
        ref = A._parse_regular_py(lines, start, counts)
        fast = A._parse_regular_fast(lines, start, counts)
        assert fast is not None, amc
        _same(ref, fast)


@pytest.mark.parametrize("order", ["x", "z", "xy", "yz", "xyz", "zxy"])
def test_bone_rotation_kernel_matches_compose_conjugate(order):
    rng = np.random.default_rng(len(order))
    c = A._compose("zyx", rng.uniform(-3, 3, 3))
    ang = rng.uniform(-7, 7, (300, len(order)))
    ang[:5] = 0.0
    ang[5:10] = np.pi
    ref = A._conjugate(c, A._compose(order, ang))
    np.testing.assert_allclose(A._bone_rotations(c, order, ang), ref, rtol=0, atol=1e-15)


def test_lazy_lines_split_like_splitlines():
    rng = np.random.default_rng(4)
    alphabet = ["a", " ", "\t", "\n", "\r", "\r\n", "\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\x1f", "\x85", "\xa0", "7"]
    for _ in range(3000):
        text = "".join(alphabet[i] for i in rng.integers(0, len(alphabet), rng.integers(0, 25)))
        lazy = A._LazyLines(text)
        got = list(lazy)
        assert got == text.splitlines(), repr(text)
        assert all(text.startswith(g, s) for s, g in zip(lazy.starts, got))


def test_read_amc_same_with_and_without_the_scanner(mocap, monkeypatch):
    amc = sorted((mocap / "cmu-asfamc").rglob("*.amc"))[0]
    fast = A.load_amc(amc)
    monkeypatch.setattr(A._amc_scan, "get", lambda: None)
    slow = A.load_amc(amc)
    assert np.array_equal(fast.frame_ids, slow.frame_ids) and fast.warnings == slow.warnings
    np.testing.assert_allclose(fast.motion.rotations, slow.motion.rotations, rtol=0, atol=1e-15)
    assert fast.motion.root_positions.tobytes() == slow.motion.root_positions.tobytes()
