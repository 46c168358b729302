"""The frame lines of an AMC file: its header, the regular layout's fast parsers (a compiled
scanner, numpy, Python) and the reference parser that reads any layout."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from sketchanim.core._jit import Kernel

from ._numscan import scan_decimal
from .asfamc_document import AsfAmcError, AsfSkeleton

_INT_RE = re.compile(r"^[+-]?\d+$")
# Digits of a frame number: 18 fit an int64 (the compiled scanner's bound too); AMC frames
# count from 1, so a longer number is damage, not a long take.
MAX_FRAME_DIGITS = 18


# ---------------------------------------------------------------------------------------------
# AMC


def _amc_header(path: Path, lines: list[str]) -> tuple[int, bool | None]:
    """Index of the first frame line and the angle unit the header declares (None: not said)."""
    degrees = None
    for k, line in enumerate(lines):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if s.startswith(":"):
            word = s.split()[0].upper()
            if word == ":DEGREES":
                degrees = True
            elif word == ":RADIANS":
                degrees = False
            continue
        if _INT_RE.match(s):
            return k, degrees
        raise AsfAmcError(path, f"expected a frame number before bone data, got {s[:40]!r}", k + 1)
    raise AsfAmcError(path, "no frames")


def _bone_counts(asf: AsfSkeleton) -> dict[str, int]:
    counts = {"root": len(asf.root_order)}
    for n, d in zip(asf.names, asf.dofs):
        counts[n] = len(d)
    return counts


def _parse_regular(lines: list[str], start: int, counts: dict[str, int]):
    """Parse for files whose every frame lists the same bones in the same order.

    Returns ``(frame_ids [F], {bone: [F, n]}, bone order)`` or None, like
    :func:`_parse_regular_py`, whose result it reproduces bit for bit: the compiled scanner
    (:func:`_amc_scan_py`) handles plain ASCII bodies without comments and hands anything it
    is not sure of back to the reference parser. About 10x faster than it on CMU files.
    """
    if _amc_scan.get() is None:
        return _parse_regular_py(lines, start, counts)
    fast = _parse_regular_fast(lines, start, counts)
    return _parse_regular_py(lines, start, counts) if fast is None else fast


def _parse_regular_fast(lines: list[str], start: int, counts: dict[str, int]):
    """The compiled path of :func:`_parse_regular`; None where the reference parser must decide."""
    return _parse_regular_text("\n".join(lines[start:]), counts)


# Line ends as str.splitlines sees them in latin-1 text.
_LINE_END = re.compile("\r\n|[\n\r\x0b\x0c\x1c\x1d\x1e\x85]")


class _LazyLines:
    """The lines of a text as ``text.splitlines()`` gives them, split only as far as iterated,
    with each line's start offset (the header of an AMC is a few lines of a large file)."""

    def __init__(self, text: str, pos: int = 0):
        self.text = text
        self.pos = pos
        self.starts: list[int] = []

    def __iter__(self):
        text, pos = self.text, self.pos
        for m in _LINE_END.finditer(text, pos):
            self.starts.append(pos)
            yield text[pos : m.start()]
            pos = m.end()
        if pos < len(text):
            self.starts.append(pos)
            yield text[pos:]


def _parse_regular_text(text: str, counts: dict[str, int]):
    """:func:`_parse_regular_fast` on the body text from the first frame line on (any line
    ends: the scanner treats them as the whitespace they are)."""
    if "#" in text:  # comment lines: the reference parser drops them
        return None
    # The first frame block sets the pattern (as in the reference parser).
    it = (ln for ln in _LazyLines(text) if ln.strip())
    if next(it, None) is None:
        return None
    seq = []
    for ln in it:
        t = ln.split()
        if _INT_RE.match(t[0]) and len(t) == 1:
            break
        if t[0] not in counts or len(t) - 1 != counts[t[0]] or t[0] in seq:
            return None
        seq.append(t[0])
    if not seq:
        return None
    try:
        buf = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
    except UnicodeEncodeError:  # non-ASCII bytes: str.split's idea of whitespace is wider
        return None
    width = 1 + sum(1 + counts[n] for n in seq)
    slot = np.full(width, -1, np.int64)
    slot[0] = -2
    col = 1
    for k, n in enumerate(seq):
        slot[col] = k
        col += 1 + counts[n]
    enc = [n.encode("ascii") for n in seq]
    names = np.frombuffer(b"".join(enc), dtype=np.uint8)
    name_off = np.cumsum([0] + [len(e) for e in enc]).astype(np.int64)
    n_num = width - 1 - len(seq)
    cap_tok = (buf.size + 1) // 2 + 1
    ids = np.empty(cap_tok // width + 1, np.int64)
    vals = np.empty(cap_tok // width * n_num + n_num)
    slow = np.zeros((_AMC_SLOW_CAPACITY, 3), np.int64)
    n_tok, n_slow, ok = _amc_scan.get()(buf, slot, names, name_off, ids, vals, slow)
    if not ok or n_tok == 0 or n_tok % width or n_slow > _AMC_SLOW_CAPACITY:
        return None
    f = n_tok // width
    for idx, a, b in slow[:n_slow]:
        try:
            vals[idx] = float(text[a:b])
        except ValueError:
            return None
    grid = vals[: f * n_num].reshape(f, n_num)
    values = {}
    col = 0
    for n in seq:
        values[n] = grid[:, col : col + counts[n]].copy()
        col += counts[n]
    return ids[:f].copy(), values, seq


def _parse_regular_py(lines: list[str], start: int, counts: dict[str, int]):
    """Vectorised parse for files whose every frame lists the same bones in the same order.

    Returns ``(frame_ids [F], {bone: [F, n]}, bone order)`` or None when the file is not
    regular or something in it is wrong (the line-by-line parser then finds and names it).
    """
    body = [ln for ln in lines[start:] if ln.strip() and not ln.lstrip().startswith("#")]
    if not body:
        return None
    # The first frame block sets the pattern.
    seq = []
    for ln in body[1:]:
        t = ln.split()
        if _INT_RE.match(t[0]) and len(t) == 1:
            break
        if t[0] not in counts or len(t) - 1 != counts[t[0]] or t[0] in seq:
            return None
        seq.append(t[0])
    width = 1 + sum(1 + counts[n] for n in seq)
    tokens = " ".join(body).split()
    if not seq or len(tokens) % width:
        return None
    grid = np.array(tokens, dtype=object).reshape(-1, width)
    name_cols = []
    col = 1
    for n in seq:
        name_cols.append(col)
        col += 1 + counts[n]
    if not all(np.all(grid[:, c] == n) for c, n in zip(name_cols, seq)):
        return None
    try:
        ids = grid[:, 0].astype(np.int64)
        values = {}
        for c, n in zip(name_cols, seq):
            values[n] = grid[:, c + 1 : c + 1 + counts[n]].astype(np.float64)
    except (ValueError, TypeError, OverflowError):  # a frame number past int64: the line parser names it
        return None
    # A bone line holding another frame's number (a truncated frame) would be caught by the
    # name check; a frame line must be one integer token, which the width check ensures.
    return ids, values, seq


_AMC_SLOW_CAPACITY = 4096  # values left to Python's float per file; beyond that the reference parser


def _amc_scan_py(buf, slot, names, name_off, ids, vals, slow):
    """Scan a regular AMC body ``buf`` (ASCII bytes) token by token.

    Token ``t`` sits in column ``t % width`` of its frame (``width = slot.size``):
    ``slot[c] == -2`` a frame number (written to ``ids``), ``-1`` a value (to ``vals``),
    ``k >= 0`` the name of bone ``k`` (bytes ``names[name_off[k]:name_off[k + 1]]``), which must
    match. Returns ``(tokens, slow tokens, ok)``; ``ok`` is False on anything the reference
    parser must judge (a wrong name, a frame number that is not a plain integer, a byte other
    than printable ASCII and ``\\t \\n \\v \\f \\r``, a ``#``). A value is computed here only on
    the exact fast path of :func:`storage._numscan.scan_decimal` (bit-identical to Python's
    ``float``); others are listed in ``slow`` as (value index, start, end) for Python to parse.
    """
    n = buf.size
    width = slot.size
    cap = slow.shape[0]
    i = 0
    ntok = 0
    nval = 0
    nslow = 0
    while i < n:
        c = buf[i]
        if c == 32 or (c >= 9 and c <= 13):
            i += 1
            continue
        k = i
        while k < n:
            b = buf[k]
            if b == 32 or (b >= 9 and b <= 13):
                break
            if b < 33 or b > 126 or b == 35:
                return ntok, nslow, False
            k += 1
        s = slot[ntok % width]
        if s == -2:
            j = i
            neg = False
            if buf[j] == 45 or buf[j] == 43:
                neg = buf[j] == 45
                j += 1
            if k - j < 1 or k - j > 18:
                return ntok, nslow, False
            iv = 0
            while j < k:
                d = buf[j] - 48
                if d < 0 or d > 9:
                    return ntok, nslow, False
                iv = iv * 10 + d
                j += 1
            ids[ntok // width] = -iv if neg else iv
        elif s >= 0:
            a = name_off[s]
            ln = name_off[s + 1] - a
            if k - i != ln:
                return ntok, nslow, False
            for q in range(ln):
                if buf[i + q] != names[a + q]:
                    return ntok, nslow, False
        else:
            v, _ = scan_decimal(buf, i, k)
            vals[nval] = v
            if v != v:  # NaN: a token for Python's float to parse (or the reference parser to refuse)
                if nslow < cap:
                    slow[nslow, 0] = nval
                    slow[nslow, 1] = i
                    slow[nslow, 2] = k
                nslow += 1
            nval += 1
        ntok += 1
        if ntok // width >= ids.size:  # more tokens than the buffers were sized for
            return ntok, nslow, False
        i = k
    return ntok, nslow, True


_amc_scan = Kernel(_amc_scan_py)  # compiled on first use; None without numba (reference parser)


def _parse_lines(path: Path, lines: list[str], start: int, counts: dict[str, int], asf_source: str, warnings: list[str]):
    """Line-by-line parse: tolerant of bones in any order or missing, exact about errors."""
    ids: list[int] = []
    rows: dict[str, list[tuple[int, list[float]]]] = {}
    in_frame: set[str] = set()
    for lineno in range(start + 1, len(lines) + 1):
        s = lines[lineno - 1].split("#", 1)[0].strip()
        if not s:
            continue
        t = s.split()
        if len(t) == 1 and _INT_RE.match(t[0]):
            if len(t[0].lstrip("+-")) > MAX_FRAME_DIGITS:
                raise AsfAmcError(path, f"frame number {t[0][:24]}{'...' if len(t[0]) > 24 else ''} has "
                                  f"{len(t[0].lstrip('+-'))} digits (at most {MAX_FRAME_DIGITS})", lineno)
            ids.append(int(t[0]))
            in_frame = set()
            continue
        if s.startswith(":"):
            raise AsfAmcError(path, f"header keyword {t[0]!r} after the first frame", lineno)
        bone = t[0]
        if bone not in counts:
            raise AsfAmcError(path, f"unknown bone {bone!r} (not in {asf_source})", lineno)
        if bone in in_frame:
            raise AsfAmcError(path, f"bone {bone!r} appears twice in frame {ids[-1]}", lineno)
        in_frame.add(bone)
        n = counts[bone]
        if len(t) - 1 != n:
            raise AsfAmcError(path, f"bone {bone!r} needs {n} values, got {len(t) - 1}", lineno)
        try:
            vals = [float(v) for v in t[1:]]
        except ValueError:
            bad = next(v for v in t[1:] if not _is_float(v))
            raise AsfAmcError(path, f"bone {bone!r}: not a number: {bad!r}", lineno) from None
        if not all(math.isfinite(v) for v in vals):  # NaN also marks missing frames below
            bad = next(v for v in t[1:] if not math.isfinite(float(v)))
            raise AsfAmcError(path, f"bone {bone!r}: not a finite number: {bad!r}", lineno)
        rows.setdefault(bone, []).append((len(ids) - 1, vals))
    f = len(ids)
    if f == 0:
        raise AsfAmcError(path, "no frames")
    values = {}
    for bone, r in rows.items():
        arr = np.full((f, counts[bone]), np.nan)
        idx = np.array([i for i, _ in r])
        arr[idx] = np.array([v for _, v in r]).reshape(len(r), counts[bone])
        missing = f - len(np.unique(idx))
        if missing:
            warnings.append(f"{path}: bone {bone} is missing from {missing} of {f} frames; holding its last values")
            arr = _hold_last(arr)
        values[bone] = arr
    return np.array(ids, dtype=np.int64), values, list(rows)


def _is_float(v: str) -> bool:
    try:
        float(v)
        return True
    except ValueError:
        return False


def _hold_last(arr: np.ndarray) -> np.ndarray:
    """Forward-fill NaN rows of ``arr [F, n]`` (leading gaps take the first known row, else 0)."""
    ok = ~np.isnan(arr[:, 0]) if arr.shape[1] else np.ones(len(arr), dtype=bool)
    if not ok.any():
        return np.zeros_like(arr)
    idx = np.where(ok, np.arange(len(arr)), 0)
    np.maximum.accumulate(idx, out=idx)
    idx[: np.argmax(ok)] = np.argmax(ok)
    return arr[idx]
