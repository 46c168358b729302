"""Byte-level mutations of real motion files and of the project's own JSON documents.

Shared by the CI fuzzers (tests/hardening, hypothesis with a fixed seed) and the longer run
(bench/fuzz_long.py, a seeded ``random.Random``). A mutation is a list of operations
``(op, a, b)`` of small integers, so that both drivers produce the same inputs from the same
numbers and a failing input can be rebuilt from its printed operation list.

The seeds are real files cut down to their header and a few motion rows, so that one parse
takes milliseconds and an input never grows much beyond its seed: a hang or a runaway
allocation then shows as the deadline or the memory bound of the test, not as a slow suite.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SYNTHETIC = REPO / "tests" / "data" / "synthetic"

HOSTILE_NUMBERS = [
    b"nan", b"NaN", b"-nan", b"inf", b"-inf", b"Infinity", b"1e400", b"-1e400", b"1e-400", b"1e308",
    b"9" * 400, b"99999999999999999999", b"999999999999", b"-999999999999", b"-0", b"0x1F", b"1_000",
    b"1e", b".", b"-", b"+.e5", b"1e99999", b"0" * 300 + b"1", b"\xd9\xa3", b"", b"-1", b"0",
]
KEYWORDS = [
    b"HIERARCHY", b"ROOT", b"JOINT", b"End", b"Site", b"OFFSET", b"CHANNELS", b"MOTION", b"Frames:",
    b"Frame", b"Time:", b"{", b"}", b"Xrotation", b"Yposition", b":bonedata", b":hierarchy", b":root",
    b":units", b"begin", b"end", b"dof", b"root", b"name", b"direction", b"axis", b"length", b"limits",
    b"order", b":DEGREES", b"1",
]
JUNK = [b"\x00", b"\xff\xfe", b"\xef\xbb\xbf", b"\r", b"\n", b"\t", b"\x1a", b"\xe9", b"{", b"}", b" ", b"#"]
_COUNT = re.compile(rb"(CHANNELS|Frames:|Frames)([ \t]*)(-?\d+)", re.IGNORECASE)
_TOKEN = re.compile(rb"\S+")
_NUMBER = re.compile(rb"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")

N_OPS = 13


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True) or [b""]


def apply_op(data: bytes, op: int, a: int, b: int) -> bytes:
    """One mutation of ``data``; ``a`` and ``b`` choose where and what (any non-negative ints)."""
    n = len(data)
    op %= N_OPS
    if op == 0:  # truncate
        return data[: a % (n + 1)]
    if op == 1:  # flip one bit
        if not n:
            return data
        i = a % n
        return data[:i] + bytes([data[i] ^ (1 << (b % 8))]) + data[i + 1 :]
    if op == 2:  # delete a line
        lines = _lines(data)
        del lines[a % len(lines)]
        return b"".join(lines)
    if op == 3:  # duplicate a block of up to 8 lines
        lines = _lines(data)
        i = a % len(lines)
        k = 1 + b % 8
        return b"".join(lines[: i + k] + lines[i : i + k] + lines[i + k :])
    if op == 4:  # swap two tokens
        toks = list(_TOKEN.finditer(data))
        if len(toks) < 2:
            return data
        x, y = sorted((toks[a % len(toks)], toks[b % len(toks)]), key=lambda m: m.start())
        if x.start() == y.start():
            return data
        return data[: x.start()] + y.group() + data[x.end() : y.start()] + x.group() + data[y.end() :]
    if op == 5:  # a hostile number in place of a number
        nums = list(_NUMBER.finditer(data))
        if not nums:
            return data
        m = nums[a % len(nums)]
        return data[: m.start()] + HOSTILE_NUMBERS[b % len(HOSTILE_NUMBERS)] + data[m.end() :]
    if op == 6:  # change a channel or frame count
        counts = list(_COUNT.finditer(data))
        if not counts:
            return data
        m = counts[a % len(counts)]
        v = int(m.group(3))
        new = [0, v - 1, v + 1, 2 * v + 3, -1, 999999999999, 10**30, 3, 6][b % 9]
        return data[: m.start(3)] + str(new).encode() + data[m.end(3) :]
    if op == 7:  # insert junk bytes
        i = a % (n + 1)
        return data[:i] + JUNK[b % len(JUNK)] * (1 + (b // len(JUNK)) % 4) + data[i:]
    if op == 8:  # a keyword in place of a token
        toks = list(_TOKEN.finditer(data))
        if not toks:
            return data
        m = toks[a % len(toks)]
        return data[: m.start()] + KEYWORDS[b % len(KEYWORDS)] + data[m.end() :]
    if op == 9:  # encodings: UTF-16 with BOM, UTF-8 BOM, a Latin-1 byte in a name
        k = b % 3
        if k == 0:
            return data.decode("latin-1").encode("utf-16")
        if k == 1:
            return b"\xef\xbb\xbf" + data
        i = a % (n + 1)
        return data[:i] + b"\xe9\xfc" + data[i:]
    if op == 10:  # delete a byte range of up to 64 bytes
        i = a % (n + 1)
        return data[:i] + data[i + 1 + b % 64 :]
    if op == 11:  # line endings: CRLF, lone CR, or a line end removed
        k = b % 3
        if k == 0:
            return data.replace(b"\n", b"\r\n")
        if k == 1:
            return data.replace(b"\n", b"\r")
        lines = _lines(data)
        i = a % len(lines)
        lines[i] = lines[i].rstrip(b"\r\n") + b" "
        return b"".join(lines)
    # op 12: move a line elsewhere
    lines = _lines(data)
    line = lines.pop(a % len(lines))
    lines.insert(b % (len(lines) + 1), line if line.endswith(b"\n") else line + b"\n")
    return b"".join(lines)


def mutate(data: bytes, ops) -> bytes:
    """``data`` after every ``(op, a, b)`` of ``ops``, in order."""
    for op, a, b in ops:
        data = apply_op(data, op, a, b)
    return data


# ------------------------------------------------------------------------------ seeds


def cut_bvh(path: Path, frames: int = 4) -> bytes:
    """A real BVH's header and its first ``frames`` rows, with ``Frames:`` set to match."""
    raw = path.read_bytes()
    i = raw.upper().find(b"\nMOTION")
    head, body = raw[: i + 1], raw[i + 1 :]
    lines = body.splitlines(keepends=True)
    rows = [ln for ln in lines[3:] if ln.strip()][:frames]
    return head + lines[0] + re.sub(rb"\d+", str(len(rows)).encode(), lines[1], count=1) + lines[2] + b"".join(rows)


def cut_amc(path: Path, frames: int = 3) -> bytes:
    """A real AMC's header and its first ``frames`` frame blocks."""
    out, seen = [], 0
    for ln in path.read_bytes().splitlines(keepends=True):
        if re.fullmatch(rb"\s*\d+\s*", ln):
            seen += 1
            if seen > frames:
                break
        out.append(ln)
    return b"".join(out)


# Small real files, or real files cut to a few frames: every convention the readers meet.
BVH_SEEDS = [
    "bvh-other/minimal/arm.bvh",
    "bvh-other/fairmotion/sinusoidal.bvh",
    "bvh-other/fairmotion/pfnn_hierarchy.bvh",
    "cmu-bvh-variants/cgspeed-daz/standard.bvh",
    "cmu-bvh-variants/cgspeed-3dsmax/131_01.bvh",
    "cmu-iclone/001_01.bvh",
    "bvh-other/assimp/Boxing_Toes.bvh",
]
ASF_AMC_SEEDS = [
    ("cmu-asfamc/02/02.asf", "cmu-asfamc/02/02_01.amc"),
    ("cmu-asfamc/02/crlf-variant/walk.asf", None),
    ("asfamc-other/naturalmotion-endorphin/skeleton.asf", None),
]


def bvh_seeds(mocap: Path | None) -> list[tuple[str, bytes]]:
    """(name, bytes) of every BVH seed: the synthetic fixtures, and the real ones when present."""
    out = [(p.name, p.read_bytes()) for p in sorted(SYNTHETIC.glob("*.bvh"))]
    if mocap is not None:
        for rel in BVH_SEEDS:
            p = mocap / rel
            if p.is_file():
                out.append((rel, cut_bvh(p)))
    return out


def asf_amc_seeds(mocap: Path | None) -> list[tuple[str, bytes, bytes | None]]:
    """(name, ASF bytes, AMC bytes or None) of every ASF/AMC seed."""
    out = []
    for asf in sorted(SYNTHETIC.glob("*.asf")):
        amc = asf.with_suffix(".amc")
        out.append((asf.name, asf.read_bytes(), amc.read_bytes() if amc.is_file() else None))
    if mocap is not None:
        amc_dir = mocap / "asfamc-other" / "naturalmotion-endorphin"
        for rel_asf, rel_amc in ASF_AMC_SEEDS:
            if not (mocap / rel_asf).is_file():
                continue
            amc = None
            if rel_amc is not None and (mocap / rel_amc).is_file():
                amc = cut_amc(mocap / rel_amc)
            elif "naturalmotion" in rel_asf:
                found = sorted(amc_dir.glob("*.amc"))
                amc = cut_amc(found[0]) if found else None
            out.append((rel_asf, (mocap / rel_asf).read_bytes(), amc))
    return out


SKETCH_DOC = {
    "format": "sketchanim.sketch/1",
    "canvas": [800, 600],
    "time": 0.5,
    "strokes": [
        {"role": "head", "points": [[400, 100, 0.0, 0.5], [420, 120, 0.01, 0.6], [400, 140, 0.02, 0.7], [380, 120, 0.03, 0.5], [400, 100, 0.04, 0.5]]},
        {"role": "spine", "points": [[400, 140, 0.1, 1.0], [400, 300, 0.2, 1.0]]},
        {"role": "arm", "points": [[300, 220], [400, 160], [500, 220]]},
        {"role": "leg", "points": [[350, 450, 0.5], [400, 300, 0.6], [450, 450, 0.7]]},
        {"role": "motion", "joint": "l_hand", "points": [[500, 220], [550, 200]]},
    ],
}
POSE2D_DOC = {
    "format": "sketchanim.pose2d/1",
    "joints": {
        "pelvis": [400, 300], "collar": [400, 160], "head": [400, 110], "l_shoulder": [430, 165],
        "l_elbow": [460, 220], "l_hand": [480, 270], "r_shoulder": [370, 165], "r_elbow": [340, 220],
        "r_hand": [320, 270], "l_hip": [420, 305], "l_knee": [430, 380], "l_foot": [435, 460],
        "r_hip": [380, 305], "r_knee": [370, 380], "r_foot": [365, 460],
    },
    "lr_known": False,
    "time": 0.0,
}
PROJECT_DOC = {
    "format": "sketchanim.project/1",
    "software": {"name": "sketchanim", "version": "0.1.0"},
    "sketches": [SKETCH_DOC],
    "queries": [{"sketches": [0], "matches": None}],
    "edits": [],
    "settings": {"view": {"yaw": 30.0}},
}

HOSTILE_VALUES = [
    None, True, False, 0, -1, 1.5, 10**400, -(10**400), 1e308, -1e308, float("nan"), float("inf"),
    float("-inf"), "", "x", "\ud800", "é" * 3, [], [None], [1], [1, 2], [1, 2, 3, 4, 5], [[1, 2]], {}, {"a": 1},
    2**63, -(2**63) - 1, 1e-320,
]


_DEEP = "\u0000deep\u0000"


def json_paths(doc, prefix=()):
    """Every path (tuple of keys and indices) into a JSON value, the root included."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from json_paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from json_paths(v, prefix + (i,))


def json_replace(doc, path, value):
    """A copy of ``doc`` with the value at ``path`` replaced (the root when ``path`` is empty)."""
    if not path:
        return value
    doc = json.loads(json.dumps(doc))
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return doc


def json_mutate(doc, ops) -> bytes:
    """A JSON document with values replaced (ops 0-3) and then its text mutated (other ops).

    ``ops`` as for :func:`mutate`; the structural ops pick a path (``a``) and a hostile value,
    a deletion, a deep nesting or a huge list (``b``).
    """
    text_ops = []
    deep_levels: list[int] = []
    for op, a, b in ops:
        if op % 16 < 4:
            paths = list(json_paths(doc))
            path = paths[a % len(paths)]
            k = b % (len(HOSTILE_VALUES) + 3)
            if k < len(HOSTILE_VALUES):
                doc = json_replace(doc, path, HOSTILE_VALUES[k])
            elif k == len(HOSTILE_VALUES) and path:
                parent = json.loads(json.dumps(doc))  # a copy: the caller's document (often a module constant) stays whole
                node = parent
                for key in path[:-1]:
                    node = node[key]
                del node[path[-1]]
                doc = parent
            elif k == len(HOSTILE_VALUES) + 1:  # nesting past the decoder's stack, put in as text
                deep_levels.append(100 + (b * 7919) % 200_000)
                doc = json_replace(doc, path, _DEEP)
            else:
                doc = json_replace(doc, path, [[1.0, 2.0]] * (1 + b % 2000))
        else:
            text_ops.append((op, a, b))
    data = json.dumps(doc).encode("utf-8", "surrogatepass")
    for n in deep_levels:
        data = data.replace(json.dumps(_DEEP).encode(), b"[" * n + b"]" * n, 1)
    return mutate(data, text_ops)


# ------------------------------------------------------------------------------ sketch points, --poses streams

_BODY_ROLES = ("spine", "head", "arm", "arm", "leg", "leg")


def sketch_points_doc(n_strokes: int, n_points: int, shape: int) -> dict:
    """A ``sketchanim.sketch/1`` document of ``n_strokes`` strokes of ``n_points`` points each:
    the body strokes in drawing order, then motion curves; ``shape`` (any int) picks the point
    form (``[x, y]``, ``[x, y, t]`` or ``[x, y, t, pressure]``) and the figure's size.

    Built for the limits: at and past the points-per-stroke and strokes-per-sketch limits
    (storage/sketchfile.py) the document is large, so mutate its text (:func:`mutate`), not
    its structure (:func:`json_mutate` walks every path).
    """
    form = 2 + shape % 3
    scale = (1.0, 0.01, 1000.0)[(shape // 3) % 3]
    strokes = []
    for s in range(n_strokes):
        role = _BODY_ROLES[s] if s < len(_BODY_ROLES) else "motion"
        x0, y0 = 400.0 + 40.0 * (s % 7), 100.0 + 60.0 * (s % 5)
        pts = []
        for i in range(n_points):
            u = i / max(1, n_points - 1)
            p = [round((x0 + 120.0 * u) * scale, 3), round((y0 + 200.0 * u * (1 - u)) * scale, 3),
                 round(0.001 * i, 6), 0.5]
            pts.append(p[:form])
        stroke = {"role": role, "points": pts}
        if role == "motion" and s % 2:
            stroke["joint"] = "r_hand"
        strokes.append(stroke)
    return {"format": "sketchanim.sketch/1", "canvas": [1200, 900], "strokes": strokes, "time": 0.0}


def poses_stream(line_ops, stream_ops) -> bytes:
    """A ``--poses`` JSON-lines stream: one line per entry of ``line_ops`` (each a list of
    ``(op, a, b)`` for :func:`json_mutate` of :data:`POSE2D_DOC`; an empty list: the pose as it
    is), joined with LF, then the whole stream mutated by ``stream_ops`` (:func:`mutate`: line
    endings, junk bytes, encodings, moved and duplicated lines)."""
    lines = [json_mutate(POSE2D_DOC, ops) if ops else json.dumps(POSE2D_DOC).encode() for ops in line_ops]
    return mutate(b"\n".join(lines) + b"\n", stream_ops)
