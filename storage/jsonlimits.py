"""Reading JSON that a user hands us: bounded size, depth and numbers, one-line errors.

Every JSON document sketchanim reads from outside (sequences, projects, sketches, pose2d
files, ``--poses`` lines, mapping files) goes through :func:`load_json_file` or
:func:`loads_json`. Each refuses, with a :class:`JsonInputError` naming the file and the
place (line and column, or byte offset):

- a file larger than ``max_bytes`` (checked before reading: at most ``max_bytes + 1`` bytes
  are ever read);
- text that is not UTF-8 (the byte offset of the first bad byte); a leading UTF-8 byte-order
  mark is skipped;
- nesting deeper than ``max_depth``: the brackets outside strings are counted with numpy, in
  time linear in the input (an unterminated string of escaped quotes included), *before*
  :func:`json.loads` runs, so ``[[[[...`` 100k deep never reaches the recursive decoder;
- an integer with more than :data:`MAX_INT_DIGITS` digits (Python's own limit is 4300 digits,
  raised as a bare ValueError, and converting one costs time quadratic in its length);
- a number beyond float range (``1e400``, read by Python as infinity);
- the constants ``NaN``, ``Infinity``, ``-Infinity`` (not JSON; Python's decoder accepts them),
  named by their JSON path (``$.blocks[0].start``); a caller whose own validation names them
  better reads with ``allow_nonfinite=True`` and refuses the rest with :func:`find_nonfinite`;
- a string holding a lone UTF-16 surrogate escape (``"\\ud800"``): not text, and it cannot be
  written back as UTF-8 (named by its JSON path);
- invalid JSON (line and column, from the decoder).

Public API::

    load_json_file(path, *, max_bytes, max_depth=MAX_DEPTH, what="a JSON file",
                   allow_nonfinite=False) -> object
    loads_json(data, *, source, max_depth=MAX_DEPTH, max_bytes=None, what="JSON text",
               line_numbers=True, allow_nonfinite=False) -> object
    find_nonfinite(value, at="$") -> (JSON path, reason) or None
    JsonInputError(ValueError): .file, .place, .reason
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np

__all__ = ["MAX_DEPTH", "MAX_INT_DIGITS", "JsonInputError", "load_json_file", "loads_json", "find_nonfinite"]

#: Deepest nesting accepted. Our documents nest at most about 10 levels (a timeline inside an
#: edit's arguments inside a project); 64 leaves room for free-form settings while staying far
#: below the decoder's recursion limit (about 1000) and the validators' own recursion.
MAX_DEPTH = 64

#: Most digits an integer may have: 309 digits reach float range (1.8e308), so every integer a
#: field's own check could judge ("must be at most ...") gets there; longer ones are refused
#: here, before Python's quadratic int-from-string conversion (refused by Python itself at 4300).
MAX_INT_DIGITS = 309


class JsonInputError(ValueError):
    """JSON input that cannot be used; the message is one line naming the file and the place.

    Attributes
    ----------
    file : str
        The file (or the ``source`` given to :func:`loads_json`, e.g. ``"f.jsonl: line 3"``).
    place : str or None
        ``"line 3, column 7"``, ``"column 7"``, ``"byte offset 120 (line 2)"``, a JSON path
        (``"$.blocks[0].source"``), or None for the whole file.
    reason : str
    """

    def __init__(self, file: str, place: str | None, reason: str):
        self.file, self.place, self.reason = str(file), place, reason
        super().__init__(f"{file}: {place}: {reason}" if place else f"{file}: {reason}")

    @property
    def detail(self) -> str:
        """The message without the file: ``"line 3, column 7: reason"``."""
        return f"{self.place}: {self.reason}" if self.place else self.reason


# Offsets are byte offsets into the UTF-8 bytes. Valid UTF-8 never holds an ASCII byte inside a
# multi-byte character, so quotes, backslashes and brackets found byte by byte are exact.
_NL = b"\n"
_QUOTE, _BACKSLASH = ord('"'), ord("\\")
_READ_PIECE = 1 << 20
_BRACKET = np.zeros(256, np.int8)
_BRACKET[[ord("["), ord("{")]] = 1
_BRACKET[[ord("]"), ord("}")]] = -1
# A number or constant token (for locating a refused number; matches inside strings are skipped
# by position). No alternative can backtrack across a quote, so a scan is linear in the input.
_NUMBER_RE = re.compile(rb"-?(?:\d+(?:\.\d*)?(?:[eE][+-]?\d+)?|NaN|Infinity)")
# Numbers the C decoder could turn into a huge int or an infinity: a digit run of 299 or more
# (an integer past MAX_INT_DIGITS, or a mantissa that an exponent below 10 pushes past 1e308),
# or an exponent of two digits or more. Only a text holding one (anywhere: a match inside a
# string, such as a hex digest's "e12", is a false alarm that costs time only) is parsed with
# the Python number hooks, a Python call per number: about twice the decoding time.
_BIG_NUMBER = re.compile(rb"[0-9]{299}|[eE]\+?[0-9]{2}")
# A \uD800-\uDFFF escape: a candidate for a lone surrogate (pairs are checked on the values).
_SURROGATE_ESCAPE = re.compile(rb"\\u[dD][89a-fA-F][0-9a-fA-F]{2}")


class _BadNumber(Exception):
    def __init__(self, token: str, reason: str):
        super().__init__(token)
        self.token, self.reason = token, reason


def _parse_int(s: str) -> int:
    if len(s) - (s[0] == "-") > MAX_INT_DIGITS:
        raise _BadNumber(s, f"an integer of {len(s) - (s[0] == '-'):,} digits (at most {MAX_INT_DIGITS})")
    return int(s)


def _parse_float(s: str) -> float:
    v = float(s)  # Python's float() of a long mantissa is linear in its length
    if not math.isfinite(v):
        shown = s if len(s) <= 40 else s[:20] + "..." + s[-10:]
        raise _BadNumber(s, f"the number {shown} is beyond float range")
    return v


def _constant(s: str) -> float:
    return float(s.replace("Infinity", "inf"))  # "NaN", "Infinity", "-Infinity": found by path below


def _nonfinite_reason(v: float) -> str:
    name = "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
    return f"{name} is not JSON (numbers must be finite)"


def _place(raw: bytes, offset: int, line_numbers: bool) -> str:
    """``line L, column C`` (1-based; columns in characters) of byte ``offset`` in ``raw``."""
    start = raw.rfind(_NL, 0, offset) + 1
    col = len(raw[start:offset].decode("utf-8", "replace")) + 1
    if not line_numbers:
        return f"column {col}"
    return f"line {raw.count(_NL, 0, offset) + 1}, column {col}"


def _string_quotes(a: np.ndarray) -> np.ndarray:
    """Byte offsets (int64, sorted) of the quotes that open and close strings in ``a``.

    ``a`` is the document as uint8 (shape ``(n,)``). Opening and closing quotes alternate, so
    string ``k`` runs from entry ``2k`` to entry ``2k + 1`` (an odd count: the last string is
    unterminated and runs to the end). A quote is escaped, and part of its string, when an odd
    run of backslashes precedes it. Outside strings a backslash is not JSON, and the decoder
    stops at the first one, before any quote the rule could misjudge; up to that point these
    spans are the decoder's own. Numpy only (no regular expression, whose retry from every quote
    of an unterminated string is quadratic): linear in the input.
    """
    quotes = np.flatnonzero(a == _QUOTE)
    # Only a quote right after a backslash can be escaped: few in ordinary text.
    maybe = np.flatnonzero((a[np.maximum(quotes - 1, 0)] == _BACKSLASH) & (quotes > 0))
    if not maybe.size:
        return quotes
    backslashes = np.flatnonzero(a == _BACKSLASH)
    # Runs of consecutive backslashes: the offsets of their first and last bytes.
    breaks = np.flatnonzero(np.diff(backslashes) != 1)
    run_first = backslashes[np.concatenate(([0], breaks + 1))]
    run_last = backslashes[np.concatenate((breaks, [backslashes.size - 1]))]
    k = np.searchsorted(run_last, quotes[maybe] - 1)  # the run that ends right before the quote
    odd = (run_last[k] - run_first[k]) % 2 == 0  # its length, run_last - run_first + 1, is odd
    keep = np.ones(quotes.size, bool)
    keep[maybe[odd]] = False
    return quotes[keep]


def _too_deep(raw: bytes, max_depth: int) -> int | None:
    """Byte offset of the first bracket (outside strings) that opens level ``max_depth + 1``,
    or None. Numpy only: no Python work per byte or per bracket, linear in ``len(raw)``."""
    if raw.count(b"[") + raw.count(b"{") <= max_depth:
        return None
    a = np.frombuffer(raw, np.uint8)
    step = _BRACKET[a]
    at = np.flatnonzero(step)
    step = step[at]
    # A bracket is outside strings when an even number of string quotes precede it.
    outside = (np.searchsorted(_string_quotes(a), at) & 1) == 0
    depth = np.cumsum(step[outside], dtype=np.int64)
    over = np.flatnonzero(depth > max_depth)
    return int(at[outside][over[0]]) if over.size else None


def _number_offset(raw: bytes, token: str) -> int | None:
    """Byte offset of the first number token ``token`` outside strings (error path only)."""
    want = token.encode("ascii")
    quotes = _string_quotes(np.frombuffer(raw, np.uint8))
    for m in _NUMBER_RE.finditer(raw):
        if m.group(0) == want and int(np.searchsorted(quotes, m.start())) % 2 == 0:
            return m.start()
    return None


def _first_bad(value, at: str, nonfinite: bool, surrogates: bool):
    """``(JSON path, reason)`` of the first non-finite float (when ``nonfinite``) or string with
    a lone surrogate (when ``surrogates``) in ``value``, depth first in document order; None."""
    stack = [(value, at)]
    while stack:
        v, p = stack.pop()
        if isinstance(v, float):
            if nonfinite and not math.isfinite(v):
                return p, _nonfinite_reason(v)
        elif isinstance(v, str):
            if surrogates and not _encodes(v):
                return p, _SURROGATE_REASON
        elif isinstance(v, dict):
            items = list(v.items())
            for k, x in reversed(items):
                stack.append((x, f"{p}.{k}"))
            if surrogates and not all(_encodes(k) for k, _ in items):
                return p, _SURROGATE_REASON
        elif isinstance(v, list):
            stack.extend((x, f"{p}[{i}]") for i, x in reversed(list(enumerate(v))))
    return None


_SURROGATE_REASON = "a string with a lone surrogate escape (\\ud800-\\udfff): not text"


def _encodes(s: str) -> bool:
    try:
        s.encode("utf-8")
        return True
    except UnicodeEncodeError:
        return False


def find_nonfinite(value, at: str = "$") -> tuple[str, str] | None:
    """``(JSON path, reason)`` of the first NaN or infinity in a parsed JSON ``value``, or None.

    For callers that read with ``allow_nonfinite=True`` (so that their own validation names a
    bad field in its terms first) and then refuse whatever non-finite number is left.
    """
    return _first_bad(value, at, True, False)


def loads_json(data, *, source: str, max_depth: int = MAX_DEPTH, max_bytes: int | None = None,
               what: str = "JSON text", line_numbers: bool = True, allow_nonfinite: bool = False):
    """Parse JSON ``data`` (bytes, or str) with the limits of the module docstring.

    Parameters
    ----------
    data : bytes or str
        The document (bytes are decoded as UTF-8; a str is encoded to find byte offsets).
    source : str
        What the messages name first: the file, or ``"file: line 7"`` for one line of a file.
    max_depth : int
        Deepest nesting accepted (``[[1]]`` is 2).
    max_bytes : int, optional
        Longest input accepted, in bytes.
    what : str
        What the input is, for the size message (``"a sequence file"``).
    line_numbers : bool
        Places as ``line L, column C`` (True) or ``column C`` (one line of a JSON-lines file).
    allow_nonfinite : bool
        Return ``NaN``, ``Infinity`` and ``-Infinity`` as floats (for a caller whose own
        validation names them in its terms, then :func:`find_nonfinite` for the rest); by
        default the first is refused, named by its JSON path.

    Returns
    -------
    object
        The parsed value (dicts, lists, str, int, finite float, bool, None).

    Raises
    ------
    JsonInputError
    """
    if isinstance(data, str):
        text = data
        raw = data.encode("utf-8", "surrogatepass")
    else:
        raw = bytes(data)
        text = None
    if max_bytes is not None and len(raw) > max_bytes:
        raise JsonInputError(source, None, f"{len(raw):,} bytes, more than the {max_bytes:,} {what} may hold")
    if text is None:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = f" (line {raw.count(_NL, 0, exc.start) + 1})" if line_numbers else ""
            raise JsonInputError(source, f"byte offset {exc.start}{line}",
                                 f"not UTF-8 text ({exc.reason}: {raw[exc.start:exc.start + 1]!r})") from None
    if text.startswith("\ufeff"):  # a byte-order mark some editors write
        text = text[1:]
    deep = _too_deep(raw, max_depth)
    if deep is not None:
        raise JsonInputError(source, _place(raw, deep, line_numbers), f"JSON nested deeper than {max_depth} levels")
    try:
        if _BIG_NUMBER.search(raw):
            value = json.loads(text, parse_int=_parse_int, parse_float=_parse_float, parse_constant=_constant)
        else:
            value = json.loads(text, parse_constant=_constant)
    except _BadNumber as exc:
        off = _number_offset(raw, exc.token)
        raise JsonInputError(source, None if off is None else _place(raw, off, line_numbers), exc.reason) from None
    except json.JSONDecodeError as exc:
        place = f"line {exc.lineno}, column {exc.colno}" if line_numbers else f"column {exc.colno}"
        raise JsonInputError(source, place, f"not valid JSON ({exc.msg})") from None
    except RecursionError:  # the depth check keeps the decoder far from its limit
        raise JsonInputError(source, None, f"JSON nested deeper than {max_depth} levels") from None
    # NaN / Infinity are named by their JSON path (the decoder's hook is not told where they
    # are); either token in the text is the cheap test for whether a walk is needed.
    nonfinite = not allow_nonfinite and (b"NaN" in raw or b"Infinity" in raw)
    surrogates = _SURROGATE_ESCAPE.search(raw) is not None
    if nonfinite or surrogates:
        bad = _first_bad(value, "$", nonfinite, surrogates)
        if bad is not None:
            raise JsonInputError(source, *bad)
    return value


def load_json_file(path, *, max_bytes: int, max_depth: int = MAX_DEPTH, what: str = "a JSON file",
                   allow_nonfinite: bool = False):
    """Read and parse the JSON file ``path`` with the limits of :func:`loads_json`.

    The size is checked before reading and at most ``max_bytes + 1`` bytes are read (a pipe or
    a device reports no size), so an oversized file costs no memory.

    Raises
    ------
    JsonInputError
        Too large, not UTF-8, too deep, an unusable number, or not valid JSON.
    OSError
        The file cannot be opened or read (left to the caller, which words it for its command).
    """
    p = Path(path)
    with open(p, "rb") as fh:
        try:
            size = os.fstat(fh.fileno()).st_size
        except OSError:
            size = 0
        if size > max_bytes:
            raise JsonInputError(str(p), None, f"{size:,} bytes, more than the {max_bytes:,} {what} may hold")
        # In pieces: read(max_bytes + 1) would allocate the whole limit for a file of one byte.
        pieces, n = [], 0
        while n <= max_bytes:
            piece = fh.read(min(_READ_PIECE, max_bytes + 1 - n))
            if not piece:
                break
            pieces.append(piece)
            n += len(piece)
        raw = b"".join(pieces)
    return loads_json(raw, source=str(p), max_depth=max_depth, max_bytes=max_bytes, what=what,
                      allow_nonfinite=allow_nonfinite)
