"""Checks of a project's fields: the errors naming file and JSON path, blocks, sequences, matches.

Every check raises :class:`ProjectError` naming the file and the JSON path of the field at
fault (``proj.sketchanim: $.queries[1].matches.results[0].score: must be in [0, 1]``). The bounds
of a block's numbers (:data:`MAX_CLIP_ID`, :data:`MAX_SOURCE_FRAME`, :data:`MAX_TIME_S`,
:data:`MAX_YAW_DEG`, :data:`MAX_FPS`) are checked before anything is allocated from them.
:func:`validate_links` checks the blocks' ``query`` / ``result`` (how a block was found) against
the project's queries.
"""

from __future__ import annotations

import math

PROJECT_FORMAT = "sketchanim.project/1"
PROJECT_FAMILY = "sketchanim.project/"
PROJECT_VERSION = 1
SEQUENCE_FORMAT = "sketchanim.sequence/1"
MATCHES_FORMAT = "sketchanim.matches/1"
SWAPS = ("none", "arms", "legs", "both")

# Bounds of the numbers a block holds, checked on reading, before the database is asked or
# anything is allocated from them.
MAX_CLIP_ID = 2**63 - 1  # SQLite's INTEGER is 64-bit: a larger id raises OverflowError in sqlite3
MAX_SOURCE_FRAME = 10**8  # a source frame index: 10^8 frames are 230 hours at 120 fps
MAX_TIME_S = 24 * 3600.0  # |start| and duration, seconds: a day (a composition holds hours at most)
MAX_YAW_DEG = 1e6  # |yaw_deg|: some 2,800 turns, far inside the range where degrees stay exact
MAX_FPS = 100_000.0  # a block's source rate (the fastest capture systems record a few thousand)


class ProjectError(ValueError):
    """A project file that cannot be used. The message names the file and the JSON path.

    Attributes
    ----------
    file : str
        The project file (or ``"<project>"`` for a document not read from a file).
    pointer : str or None
        JSON path of the bad field (``$.sequence.blocks[2].to_frame``), None for the whole file.
    """

    def __init__(self, file: str, pointer: str | None, message: str):
        self.file, self.pointer, self.reason = str(file), pointer, message
        super().__init__(f"{file}: {pointer}: {message}" if pointer else f"{file}: {message}")


class ProjectVersionError(ProjectError):
    """The file is a sketchanim project of a version this sketchanim cannot read."""


# ----------------------------------------------------------------------------- validation helpers


class _Check:
    """Type checks that raise :class:`ProjectError` with the file and a JSON path."""

    def __init__(self, file: str):
        self.file = file

    def fail(self, at: str, msg: str):
        raise ProjectError(self.file, at, msg)

    def obj(self, v, at: str) -> dict:
        if not isinstance(v, dict):
            self.fail(at, f"must be a JSON object, got {_kind(v)}")
        return v

    def arr(self, v, at: str) -> list:
        if not isinstance(v, list):
            self.fail(at, f"must be a JSON list, got {_kind(v)}")
        return v

    def integer(self, v, at: str, lo: int | None = 0, hi: int | None = None) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            if isinstance(v, float) and v.is_integer():
                v = int(v)
            else:
                self.fail(at, f"must be an integer, got {_short(v)}")
        if lo is not None and v < lo:
            self.fail(at, f"must be >= {lo}, got {_short(v)}")
        if hi is not None and v > hi:
            self.fail(at, f"must be <= {hi:,}, got {_short(v)}")
        return int(v)

    def number(self, v, at: str, lo: float | None = None, hi: float | None = None, *,
               strict_lo: bool = False) -> float:
        if (isinstance(v, bool) or not isinstance(v, (int, float))
                or (isinstance(v, int) and not -1e308 <= v <= 1e308) or not math.isfinite(v)):
            self.fail(at, f"must be a finite number, got {_short(v)}")
        v = float(v)
        if lo is not None and (v <= lo if strict_lo else v < lo):
            self.fail(at, f"must be {'>' if strict_lo else '>='} {lo:g}, got {v:g}")
        if hi is not None and v > hi:
            self.fail(at, f"must be <= {hi:g}, got {v:g}")
        return v

    def string(self, v, at: str, *, empty: bool = False) -> str:
        if not isinstance(v, str) or (not empty and not v):
            self.fail(at, f"must be a {'' if empty else 'non-empty '}string, got {_short(v)}")
        return v

    def optional(self, d: dict, key: str, at: str, check, *args, **kwargs):
        """``check(d[key], f"{at}.{key}", ...)`` when ``key`` is present and not null; None otherwise."""
        return None if d.get(key) is None else check(d[key], f"{at}.{key}", *args, **kwargs)

    def boolean(self, v, at: str) -> bool:
        if not isinstance(v, bool):
            self.fail(at, f"must be true or false, got {v!r}")
        return v


def _short(v) -> str:
    """``repr(v)`` cut to 60 characters (a 300-digit number or a long list in a message)."""
    r = repr(v)
    return r if len(r) <= 60 else f"{r[:40]}...{r[-12:]} ({_kind(v)} of {len(r):,} characters)"


def _kind(v) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
            type(None): "null"}.get(type(v), "a number" if isinstance(v, (int, float)) else type(v).__name__)


def validate_block(block, at: str = "$", file: str = "<sequence>") -> dict:
    """Check one ``sketchanim.sequence/1`` block; returns it (a dict) with ints and floats normalised.

    A block names its clip by ``clip_id`` (int) or ``source`` (the path as imported), or both;
    ``from_frame <= to_frame`` (inclusive source frames, >= 0); ``start`` (seconds);
    optional ``duration`` (seconds, > 0) and ``yaw_deg``; what the editor keeps beside them
    when present: ``fps`` (> 0, the source's rate) and ``n_source_frames`` (> ``to_frame``).
    Other fields (a block's ``info`` entries) are kept as they are.
    """
    c = _Check(file)
    b = dict(c.obj(block, at))
    if "clip_id" not in b and "source" not in b:
        c.fail(at, "a block needs a clip_id or a source")
    if "clip_id" in b:
        b["clip_id"] = c.integer(b["clip_id"], f"{at}.clip_id", lo=0, hi=MAX_CLIP_ID)
    if "source" in b:
        b["source"] = c.string(b["source"], f"{at}.source")
        if "\0" in b["source"]:
            c.fail(f"{at}.source", "must not hold a NUL character")
    for k in ("from_frame", "to_frame", "start"):
        if k not in b:
            c.fail(f"{at}.{k}", "missing")
    b["from_frame"] = c.integer(b["from_frame"], f"{at}.from_frame", lo=0, hi=MAX_SOURCE_FRAME)
    b["to_frame"] = c.integer(b["to_frame"], f"{at}.to_frame", lo=0, hi=MAX_SOURCE_FRAME)
    if b["to_frame"] < b["from_frame"]:
        c.fail(f"{at}.to_frame", f"must be >= from_frame ({b['from_frame']}), got {b['to_frame']}")
    b["start"] = c.number(b["start"], f"{at}.start", lo=-MAX_TIME_S, hi=MAX_TIME_S)
    if b.get("duration") is not None:
        b["duration"] = c.number(b["duration"], f"{at}.duration", lo=0.0, hi=MAX_TIME_S, strict_lo=True)
    if b.get("yaw_deg") is not None:
        b["yaw_deg"] = c.number(b["yaw_deg"], f"{at}.yaw_deg", lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)
    if b.get("fps") is not None:
        b["fps"] = c.number(b["fps"], f"{at}.fps", lo=0.0, hi=MAX_FPS, strict_lo=True)
    if b.get("n_source_frames") is not None:
        n = b["n_source_frames"] = c.integer(b["n_source_frames"], f"{at}.n_source_frames", lo=1,
                                             hi=MAX_SOURCE_FRAME + 1)
        if b["to_frame"] >= n:
            c.fail(f"{at}.to_frame", f"{b['to_frame']} is past the clip's last frame {n - 1}")
    return b


def validate_sequence(doc, at: str = "$", file: str = "<sequence>") -> dict:
    """Check a ``sketchanim.sequence/1`` document; returns a normalised copy.

    Raises :class:`ProjectError` naming ``file`` and the JSON path of the bad field.
    """
    c = _Check(file)
    d = dict(c.obj(doc, at))
    fmt = d.get("format", SEQUENCE_FORMAT)
    if fmt != SEQUENCE_FORMAT:
        c.fail(f"{at}.format", f"is {fmt!r}, expected {SEQUENCE_FORMAT!r}")
    d["format"] = SEQUENCE_FORMAT
    blocks = c.arr(d.get("blocks", []), f"{at}.blocks")
    d["blocks"] = [validate_block(b, f"{at}.blocks[{i}]", file) for i, b in enumerate(blocks)]
    d["retrieved_only"] = c.boolean(d.get("retrieved_only", False), f"{at}.retrieved_only")
    return d


def validate_matches(doc, at: str = "$", file: str = "<matches>") -> dict:
    """Check a ``sketchanim.matches/1`` document (results sorted by score, fields typed)."""
    c = _Check(file)
    d = c.obj(doc, at)
    if d.get("format") != MATCHES_FORMAT:
        c.fail(f"{at}.format", f"is {d.get('format')!r}, expected {MATCHES_FORMAT!r}")
    if "query_index" in d:
        c.integer(d["query_index"], f"{at}.query_index")
    if "elapsed_ms" in d:
        c.number(d["elapsed_ms"], f"{at}.elapsed_ms", lo=0.0)
    results = c.arr(d.get("results", []), f"{at}.results")
    prev = math.inf
    for i, r in enumerate(results):
        ra = f"{at}.results[{i}]"
        c.obj(r, ra)
        for k in ("clip_id", "frame", "score"):
            if k not in r:
                c.fail(f"{ra}.{k}", "missing")
        c.integer(r["clip_id"], f"{ra}.clip_id", hi=MAX_CLIP_ID)
        c.integer(r["frame"], f"{ra}.frame", hi=MAX_SOURCE_FRAME)
        score = c.number(r["score"], f"{ra}.score")
        if not 0.0 <= score <= 1.0:
            c.fail(f"{ra}.score", f"must be in [0, 1], got {score:g}")
        if score > prev + 1e-12:
            c.fail(f"{ra}.score", f"results must be sorted by score, best first ({score:g} after {prev:g})")
        prev = score
        if "source" in r:
            c.string(r["source"], f"{ra}.source")
        if "time" in r:
            c.number(r["time"], f"{ra}.time", lo=0.0)
        if "camera" in r:
            cam = c.obj(r["camera"], f"{ra}.camera")
            for k in ("azimuth_deg", "elevation_deg"):
                if k in cam:
                    c.number(cam[k], f"{ra}.camera.{k}")
        if "swap" in r and r["swap"] not in SWAPS:
            c.fail(f"{ra}.swap", f"must be one of {', '.join(SWAPS)}, got {r['swap']!r}")
    return d



def validate_query(query, at: str, file: str, n_sketches: int) -> dict:
    """Check one entry of a project's ``queries``; returns a normalised copy.

    ``sketches``: indices into the project's ``n_sketches`` sketches (several: a multi-pose
    query), each once, at most :data:`MAX_QUERY_SKETCHES`; ``curves`` (optional): how many
    motion and rotation curves it used, an integer >= 0; ``matches``: its
    ``sketchanim.matches/1`` answer, or null (set to null when absent).
    Other fields are kept as they are.
    """
    c = _Check(file)
    q = dict(c.obj(query, at))
    idx = c.arr(q.get("sketches", []), f"{at}.sketches")
    if len(idx) > MAX_QUERY_SKETCHES:
        c.fail(f"{at}.sketches", f"{len(idx):,} sketches: a query holds at most {MAX_QUERY_SKETCHES} key poses")
    for k, v in enumerate(idx):
        c.integer(v, f"{at}.sketches[{k}]")
        if v >= n_sketches:
            c.fail(f"{at}.sketches[{k}]", f"sketch index {v} is out of range (the project has {n_sketches} sketches)")
        if v in idx[:k]:
            c.fail(f"{at}.sketches[{k}]", f"sketch index {v} is listed twice (sketches[{idx.index(v)}] names it)")
    q["sketches"] = [int(v) for v in idx]
    if "curves" in q:
        q["curves"] = c.integer(q["curves"], f"{at}.curves", lo=0, hi=MAX_CURVES)
    if q.get("matches") is not None:
        validate_matches(q["matches"], f"{at}.matches", file)
    q.setdefault("matches", None)
    return q


MAX_QUERY_SKETCHES = 16  # key poses of one query (the window's key-pose pages; each is drawn in a report)
MAX_CURVES = 10_000  # a query's curves (a sketch holds a handful; each is a stroke of its own)
LINK_KEYS = ("query", "result")
MAX_LINK_INDEX = 10**9  # a query index or a result rank (a project holds thousands of queries at most)


def validate_link(block: dict, at: str, file: str, queries=None) -> dict:
    """Check how a block was found: its ``query`` and ``result``; returns ``block`` with both
    as ints (the same dict when it has neither).

    ``query`` is an index into ``queries`` and ``result`` the 0-based rank in that query's
    ``matches.results``; a block placed by hand has neither, a block found by a query both.
    With ``queries`` None only the types are checked (integers >= 0, both or neither).
    """
    if not any(k in block for k in LINK_KEYS):
        return block
    c = _Check(file)
    for k in LINK_KEYS:
        if k not in block:
            other = LINK_KEYS[1 - LINK_KEYS.index(k)]
            c.fail(f"{at}.{k}", f"missing: a block found by a query names both query and result ({other} "
                   f"is {_short(block[other])})")
    q = c.integer(block["query"], f"{at}.query", lo=0, hi=MAX_LINK_INDEX)
    r = c.integer(block["result"], f"{at}.result", lo=0, hi=MAX_LINK_INDEX)
    if queries is not None:
        if q >= len(queries):
            c.fail(f"{at}.query", f"query index {q} is out of range (the project has {len(queries)} queries)")
        matches = queries[q].get("matches") if isinstance(queries[q], dict) else None
        n = len(matches.get("results") or []) if isinstance(matches, dict) else 0
        if r >= n:
            c.fail(f"{at}.result", f"result {r} is out of range (query {q} has "
                   f"{'no answer' if matches is None else f'{n} results'})")
    return {**block, "query": q, "result": r}


def validate_links(blocks, queries, at: str, file: str) -> list:
    """:func:`validate_link` of every block (dicts) in ``blocks`` against ``queries``;
    errors name ``at[i]``. Returns the blocks with the links normalised."""
    return [validate_link(b, f"{at}[{i}]", file, queries) if isinstance(b, dict) else b for i, b in enumerate(blocks)]
