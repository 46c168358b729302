"""The JSON reader's pre-scan is linear: hostile strings cannot make it quadratic.

The depth check finds the strings of a document (to count only the brackets outside them)
before the decoder runs. A regular expression that retries from every quote of an
unterminated string of escaped quotes (``"\\"\\"\\"...``) took 66 s on 160 KB; these tests
craft such inputs and time the real :func:`loads_json`, and compare the scan with a plain
reference lexer on generated documents full of quotes, backslashes and brackets in strings.
"""

from __future__ import annotations

import json
import random
import time

import pytest

from sketchanim.storage.jsonlimits import MAX_DEPTH, JsonInputError, _too_deep, loads_json

MIB = 1 << 20


def _reference_too_deep(raw: bytes, max_depth: int):
    """The first bracket outside strings opening level ``max_depth + 1``: a byte-by-byte lexer."""
    depth, in_string, escaped = 0, False, False
    for i, c in enumerate(raw):
        if in_string:
            if escaped:
                escaped = False
            elif c == 0x5C:
                escaped = True
            elif c == 0x22:
                in_string = False
        elif c == 0x22:
            in_string = True
        elif c in b"[{":
            depth += 1
            if depth > max_depth:
                return i
        elif c in b"]}":
            depth -= 1
    return None


def _hostile(n_bytes: int, prefix: bytes = b"[]" * (MAX_DEPTH + 1)) -> bytes:
    """More than MAX_DEPTH brackets (so the scan runs), then a string of escaped quotes that
    never closes."""
    return prefix + b'"' + b'\\"' * ((n_bytes - len(prefix)) // 2)


def _refusal(raw) -> tuple[float, str]:
    t0 = time.perf_counter()
    with pytest.raises(JsonInputError) as info:
        loads_json(raw, source="f.json")
    return time.perf_counter() - t0, str(info.value)


def test_unterminated_string_of_escaped_quotes_is_refused_in_linear_time():
    seconds, message = _refusal(_hostile(MIB))
    assert seconds < 1.0, seconds
    assert message == "f.json: line 1, column 3: not valid JSON (Extra data)"


def test_unterminated_string_inside_an_array_is_refused_quickly():
    raw = b"[" * MAX_DEPTH + b'"' + b'\\"' * (MIB // 2)
    seconds, message = _refusal(raw)
    assert seconds < 1.0, seconds
    assert message.startswith("f.json: line 1, column 65: not valid JSON (Unterminated string")


def test_a_refused_number_before_a_hostile_string_is_located_quickly():
    raw = b"[1e400, " + _hostile(MIB, prefix=b"")
    seconds, message = _refusal(raw)
    assert seconds < 1.0, seconds
    assert message == "f.json: line 1, column 2: the number 1e400 is beyond float range"


@pytest.mark.parametrize("raw, place", [
    (b'["\\\\"' + b"[" * MAX_DEPTH, f"line 1, column {MAX_DEPTH + 5}"),  # \\ then " closes the string
    (b'["\\"' + b"[" * MAX_DEPTH + b'"]', None),  # \" does not: the brackets are text
    (b'["\\\\\\"' + b"[" * MAX_DEPTH + b'"]', None),  # \\\" : the quote is escaped
    (b'["a", "' + b"\\\\" * 5000 + b'"' + b"[" * MAX_DEPTH, f"line 1, column {10008 + MAX_DEPTH}"),
])
def test_backslash_runs_decide_where_strings_end(raw, place):
    if place is None:  # the brackets are in the string
        assert loads_json(raw, source="f.json") == json.loads(raw) and "[" * MAX_DEPTH in json.loads(raw)[0]
        return
    with pytest.raises(JsonInputError) as info:
        loads_json(raw, source="f.json")
    assert info.value.place == place and info.value.reason == f"JSON nested deeper than {MAX_DEPTH} levels"


def _document(rng: random.Random, depth: int = 0):
    r = rng.random()
    if depth > 8 or r < 0.3:
        if rng.random() < 0.6:
            return "".join(rng.choice('ab"\\[]{}\n\u00e9') for _ in range(rng.randint(0, 8)))
        return rng.randint(-5, 10)
    if r < 0.65:
        return [_document(rng, depth + 1) for _ in range(rng.randint(0, 3))]
    return {"".join(rng.choice('k"\\[{') for _ in range(3)): _document(rng, depth + 1) for _ in range(rng.randint(0, 3))}


def test_scan_matches_a_reference_lexer_on_generated_documents():
    rng = random.Random(15)
    checked = deep = 0
    for _ in range(3000):
        raw = json.dumps(_document(rng), ensure_ascii=rng.random() < 0.5).encode()
        for max_depth in (1, 2, 4):
            want = _reference_too_deep(raw, max_depth)
            assert _too_deep(raw, max_depth) == want, (raw, max_depth)
            checked += 1
            deep += want is not None
    assert checked == 9000 and deep > 1000  # the cases exercise both answers


def test_64_mib_of_ordinary_nested_json_is_scanned_in_seconds():
    unit = json.dumps({"a": [1, 2.5, {"b": 'x\\"[y', "c": [[[[1]]]]}], "d": "\u00e9\u00e9", "e": None})
    body = ",".join([unit] * ((64 * MIB) // (len(unit) + 1) - 200))
    raw = ("[" + body + "," + "[" * MAX_DEPTH + "]" * MAX_DEPTH + "]").encode()
    assert 63 * MIB < len(raw) <= 64 * MIB
    t0 = time.perf_counter()
    assert _too_deep(raw, MAX_DEPTH) == len(raw) - 1 - MAX_DEPTH - 1  # the last "[" opens level 65
    seconds = time.perf_counter() - t0
    assert seconds < 10, seconds  # about 1 s on one core
