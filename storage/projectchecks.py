"""Checks of a project's fields: the errors naming file and JSON path, blocks, sequences, matches.

Every check raises :class:`ProjectError` naming the file and the JSON path of the field at
fault (``proj.sketchanim: $.queries[1].matches.results[0].score: must be in [0, 1]``). The bounds
of a block's numbers (:data:`MAX_CLIP_ID`, :data:`MAX_SOURCE_FRAME`, :data:`MAX_TIME_S`,
:data:`MAX_YAW_DEG`, :data:`MAX_FPS`) are checked before anything is allocated from them.
:func:`validate_links` checks the blocks' ``query`` / ``result`` (how a block was found) against
the project's queries. Several characters (FORMATS.md "Several people"): their names
(:func:`validate_name`, :func:`check_unique_names`), colours, placements (absolute or relative
to another character, :func:`validate_placement`) and the measurements between them
(:func:`validate_interactions`).
"""

from __future__ import annotations

import math
import unicodedata

from sketchanim.core.cast import ANY_JOINT, DEFAULT_CONTACT_M, FACINGS, CastError, MeasurementSpec
from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES

from .results import fit_problem, ranking_problem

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

    One character lists ``blocks``; several list ``characters`` instead
    (:func:`validate_sequence_characters`; both: an error), with the optional
    ``interactions`` between them (:func:`validate_interactions`). Raises
    :class:`ProjectError` naming ``file`` and the JSON path of the bad field.
    """
    c = _Check(file)
    d = dict(c.obj(doc, at))
    fmt = d.get("format", SEQUENCE_FORMAT)
    if fmt != SEQUENCE_FORMAT:
        c.fail(f"{at}.format", f"is {fmt!r}, expected {SEQUENCE_FORMAT!r}")
    d["format"] = SEQUENCE_FORMAT
    if "characters" in d:  # several people (FORMATS.md "Several people"): no top-level blocks
        if "blocks" in d:
            c.fail(f"{at}.blocks", "a sequence lists either blocks or characters, not both")
        d["characters"] = validate_sequence_characters(d["characters"], f"{at}.characters", file)
        names = [ch["name"] for ch in d["characters"]]
        if d.get("interactions") is not None:
            d["interactions"] = validate_interactions(d["interactions"], f"{at}.interactions", file, names)
    else:
        blocks = c.arr(d.get("blocks", []), f"{at}.blocks")
        d["blocks"] = [validate_block(b, f"{at}.blocks[{i}]", file) for i, b in enumerate(blocks)]
    d["retrieved_only"] = c.boolean(d.get("retrieved_only", False), f"{at}.retrieved_only")
    return d


# ----------------------------------------------------------------------------- several characters

# Most blocks a sequence may list (all its characters together). Composing costs about half a
# millisecond per block (20,000 one-frame blocks take some 11 s and 400 MB to export), so
# 10,000 keeps the worst export to seconds; sequences built by hand or from query results hold
# tens of blocks, and even a 10-hour composition in 4-second blocks (9,000) stays under it.
MAX_SEQUENCE_BLOCKS = 10_000
# Characters of one scene: each is composed and drawn on its own, so a crowd of a thousand is
# minutes of work; a reconstruction names a handful.
MAX_CHARACTERS = 1_000
# A character's name: a label in the window and the report, and a glTF node name that Blender
# makes an object name of, which it cuts to 63 bytes of UTF-8 (two names alike in their first 63
# bytes would become one, renamed "....001").
MAX_NAME_BYTES = 63
# ':' joins a character's name to its mesh node's ("A:stick_figure"): with it a name could be
# another character's mesh node name.
NAME_SEPARATOR = ":"
# Measurements between characters: each is [frames, 18, 18] distances, computed in chunks (a
# 10-minute scene at 120 fps measures in about a second), so ten thousand is past any scene's needs.
MAX_INTERACTIONS = 10_000
_HEX_DIGITS = frozenset("0123456789abcdefABCDEF")
# Unicode categories a name may not hold: controls, format characters (bidirectional
# overrides, zero-width joiners: text that reads differently from what it holds), surrogates,
# private use, unassigned code points, line and paragraph separators.
_BAD_NAME_CATEGORIES = frozenset(("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"))


def validate_name(name, at: str, file: str) -> str:
    """A character's name: a non-empty string of at most :data:`MAX_NAME_BYTES` bytes of UTF-8,
    no control or invisible characters, no :data:`NAME_SEPARATOR`, no white space at either end."""
    c = _Check(file)
    c.string(name, at)
    size = len(name.encode("utf-8", "surrogatepass"))
    if size > MAX_NAME_BYTES:
        c.fail(at, f"is {size:,} bytes long in UTF-8 ({len(name):,} characters); a name holds at most "
               f"{MAX_NAME_BYTES} bytes (Blender cuts object names there)")
    bad = next((ch for ch in name if unicodedata.category(ch) in _BAD_NAME_CATEGORIES), None)
    if bad is not None:
        c.fail(at, f"must not hold control or invisible characters (U+{ord(bad):04X} at "
               f"position {name.index(bad)})")
    if NAME_SEPARATOR in name:
        c.fail(at, f"must not hold {NAME_SEPARATOR!r} (it joins a character's name to its mesh's in a .glb: "
               f"\"A{NAME_SEPARATOR}stick_figure\"), got {_short(name)}")
    if name != name.strip():
        c.fail(at, f"must not begin or end with white space, got {name!r}")
    return name


def validate_colour(colour, at: str, file: str) -> str:
    """``"#rrggbb"`` (hex digits of either case); returned in lower case."""
    if (not isinstance(colour, str) or len(colour) != 7 or colour[0] != "#"
            or not set(colour[1:]) <= _HEX_DIGITS):
        _Check(file).fail(at, f"must be a colour \"#rrggbb\", got {_short(colour)}")
    return colour.lower()


def check_unique_names(names, at_of, file: str) -> None:
    """Refuse two names equal after Unicode normalisation (NFC) and case folding; ``at_of(i)``
    is the JSON path of name ``i``. The message says which made them one."""
    seen: dict[str, int] = {}
    for i, n in enumerate(names):
        key = unicodedata.normalize("NFC", n).casefold()
        if key in seen:
            j = seen[key]
            m = names[j]
            if m == n or m.casefold() == n.casefold():
                how = "the same name" if m == n else f"a name that differs only in case ({m!r})"
                msg = f"{n!r}: character {j} ({at_of(j)}) has {how}; names must be unique"
            else:
                both = unicodedata.normalize("NFC", m) != unicodedata.normalize("NFC", n)
                msg = (f"{n!r} and {m!r} (character {j}, {at_of(j)}) are the same name after Unicode "
                       f"normalisation{' and case folding' if both else ''} (written {n!a} and "
                       f"{m!a}); names must be unique")
            _Check(file).fail(at_of(i), msg)
        seen[key] = i


def validate_placement(pl, at: str, file: str, *, names=None, own: str | None = None,
                       n_blocks: int | None = None) -> dict:
    """One placement of a character's block: absolute (``position`` ``[x, z]`` metres, optional
    ``facing_deg``) or relative to another character (``relative_to``: ``character``,
    ``distance_m`` >= 0, optional ``bearing_deg`` (default 0) and ``facing`` (one of
    :data:`~sketchanim.core.cast.FACINGS`, default ``"toward"``)); returns a normalised copy.

    ``names`` (the scene's characters) and ``own`` (the placed character) check the relative
    form's ``character``; ``n_blocks`` the ``block`` index.
    """
    from .projectsettings import MAX_COORD_M  # projectsettings imports this module

    c = _Check(file)
    p = dict(c.obj(pl, at))
    if "block" not in p:
        c.fail(f"{at}.block", "missing")
    p["block"] = c.integer(p["block"], f"{at}.block", hi=MAX_SOURCE_FRAME)
    if n_blocks is not None and p["block"] >= n_blocks:
        c.fail(f"{at}.block", f"block {p['block']} is out of range (the character has {n_blocks} blocks)")
    rel = p.get("relative_to")
    if rel is None:
        if "position" not in p:
            c.fail(f"{at}.position", "missing (a placement states a position or relative_to)")
        pos = c.arr(p["position"], f"{at}.position")
        if len(pos) != 2:
            c.fail(f"{at}.position", f"must be a list of 2 numbers, got {_short(pos)}")
        p["position"] = [c.number(x, f"{at}.position[{i}]", lo=-MAX_COORD_M, hi=MAX_COORD_M)
                         for i, x in enumerate(pos)]
        if p.get("facing_deg") is not None:
            p["facing_deg"] = c.number(p["facing_deg"], f"{at}.facing_deg", lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)
        return p
    ra = f"{at}.relative_to"
    for k in ("position", "facing_deg"):
        if p.get(k) is not None:
            c.fail(f"{at}.{k}", "a placement relative to another character states no "
                   f"{k} (relative_to gives it)")
    r = dict(c.obj(rel, ra))
    if "character" not in r:
        c.fail(f"{ra}.character", "missing")
    who = c.string(r["character"], f"{ra}.character")
    if names is not None and who not in names:
        c.fail(f"{ra}.character", f"no character named {_short(who)} (the scene has "
               f"{', '.join(map(repr, names))})")
    if own is not None and who == own:
        c.fail(f"{ra}.character", f"{own!r} cannot be placed relative to itself")
    if "distance_m" not in r:
        c.fail(f"{ra}.distance_m", "missing")
    r["distance_m"] = c.number(r["distance_m"], f"{ra}.distance_m", lo=0.0, hi=MAX_COORD_M)
    r["bearing_deg"] = c.number(r.get("bearing_deg", 0.0), f"{ra}.bearing_deg", lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)
    r["facing"] = r.get("facing", "toward")
    if r["facing"] not in FACINGS:
        c.fail(f"{ra}.facing", f"must be one of {', '.join(FACINGS)}, got {_short(r['facing'])}")
    if r["facing"] in ("toward", "away") and r["distance_m"] == 0.0:
        c.fail(f"{ra}.distance_m", f"is 0: a placement facing {r['facing']} its anchor needs a distance above 0")
    p["relative_to"] = r
    return p


def validate_placements(placements, at: str, file: str, *, names=None, own: str | None = None,
                        n_blocks: int | None = None) -> list:
    """:func:`validate_placement` of each entry of a list; at most one placement per block."""
    c = _Check(file)
    out = []
    first: dict[int, int] = {}
    for k, pl in enumerate(c.arr(placements, at)):
        p = validate_placement(pl, f"{at}[{k}]", file, names=names, own=own, n_blocks=n_blocks)
        if p["block"] in first:
            c.fail(f"{at}[{k}].block", f"block {p['block']} is placed twice ({at}[{first[p['block']]}] places it)")
        first[p["block"]] = k
        out.append(p)
    return out


def validate_interactions(specs, at: str, file: str, names) -> list:
    """The measurements between characters (:class:`~sketchanim.core.cast.MeasurementSpec`
    fields; ``joint_a``/``joint_b`` default to ``"any"``, ``threshold_m`` to
    :data:`~sketchanim.core.cast.DEFAULT_CONTACT_M`); ``a`` and ``b`` must name characters of
    ``names``. Returns the entries normalised (``MeasurementSpec.to_dict()``)."""
    c = _Check(file)
    specs = c.arr(specs, at)
    if len(specs) > MAX_INTERACTIONS:
        c.fail(at, f"{len(specs):,} measurements, more than the {MAX_INTERACTIONS:,} a scene may hold")
    out = []
    for k, s in enumerate(specs):
        sa = f"{at}[{k}]"
        s = c.obj(s, sa)
        for key in ("a", "b"):
            if key not in s:
                c.fail(f"{sa}.{key}", "missing")
            c.string(s[key], f"{sa}.{key}")
            if s[key] not in names:
                c.fail(f"{sa}.{key}", f"no character named {_short(s[key])} (the scene has "
                       f"{', '.join(map(repr, names))})")
        for key in ("joint_a", "joint_b"):
            j = s.get(key, ANY_JOINT)
            if not isinstance(j, str) or (j != ANY_JOINT and j not in CANONICAL_INDEX):
                c.fail(f"{sa}.{key}", f"unknown joint {_short(j)} (use one of {', '.join(CANONICAL_NAMES)} "
                       f"or {ANY_JOINT!r})")
        if s.get("label") is not None:
            c.string(s["label"], f"{sa}.label", empty=True)
        threshold = s.get("threshold_m", DEFAULT_CONTACT_M)
        c.number(threshold, f"{sa}.threshold_m", lo=0.0, hi=1e6, strict_lo=True)
        try:
            spec = MeasurementSpec(s["a"], s.get("joint_a", ANY_JOINT), s["b"], s.get("joint_b", ANY_JOINT),
                                   float(threshold), s.get("label") or "")
        except CastError as exc:
            c.fail(sa, str(exc))
        out.append(spec.to_dict())
    return out


def validate_sequence_characters(chars, at: str, file: str) -> list:
    """The ``characters`` of a sequence document: each ``{"name", "colour" (optional),
    "hidden" (optional), "blocks", "placements" (optional), "calibration" (optional, as a
    project's ``settings.calibration``)}`` (other fields kept); names unique, at most
    :data:`MAX_CHARACTERS` characters and :data:`MAX_SEQUENCE_BLOCKS` blocks in all. A
    character's ``retrieved_only`` is refused: the flag is the scene's (``$.retrieved_only``); so
    are ``bone_lengths`` and ``interactions``, which the scene states once for every character."""
    c = _Check(file)
    chars = c.arr(chars, at)
    if not chars:
        c.fail(at, "the list is empty: a scene holds at least one character")
    if len(chars) > MAX_CHARACTERS:
        c.fail(at, f"{len(chars):,} characters, more than the {MAX_CHARACTERS:,} a scene may hold")
    total = sum(len(ch["blocks"]) for ch in chars if isinstance(ch, dict) and isinstance(ch.get("blocks"), list))
    if total > MAX_SEQUENCE_BLOCKS:
        c.fail(at, f"{total:,} blocks in all, more than the {MAX_SEQUENCE_BLOCKS:,} a sequence may hold")
    out = []
    for i, ch in enumerate(chars):
        ca = f"{at}[{i}]"
        d = dict(c.obj(ch, ca))
        if "name" not in d:
            c.fail(f"{ca}.name", "missing")
        d["name"] = validate_name(d["name"], f"{ca}.name", file)
        if d.get("colour") is not None:
            d["colour"] = validate_colour(d["colour"], f"{ca}.colour", file)
        if d.get("hidden") is not None:
            c.boolean(d["hidden"], f"{ca}.hidden")
        if "retrieved_only" in d:
            scene = at[:-len(".characters")] if at.endswith(".characters") else "$"
            c.fail(f"{ca}.retrieved_only", f"retrieved_only is the scene's, not one character's: state it once as "
                   f"{scene}.retrieved_only (it applies to every character)")
        for k in ("bone_lengths", "interactions"):  # the scene's too: a sequence's, or a project's settings
            if k in d:
                where = "$" if at == "$.characters" else "$.settings"
                c.fail(f"{ca}.{k}", f"{k} is shared by every character: state it once as {where}.{k}")
        blocks = c.arr(d.get("blocks", []), f"{ca}.blocks")
        d["blocks"] = [validate_block(b, f"{ca}.blocks[{k}]", file) for k, b in enumerate(blocks)]
        if d.get("calibration") is not None:
            from .projectsettings import validate_settings  # it imports this module

            validate_settings({"calibration": d["calibration"]}, ca, file)
        out.append(d)
    names = [d["name"] for d in out]
    check_unique_names(names, lambda i: f"{at}[{i}].name", file)
    for i, d in enumerate(out):
        if d.get("placements") is not None:
            d["placements"] = validate_placements(d["placements"], f"{at}[{i}].placements", file, names=names,
                                                  own=d["name"], n_blocks=len(d["blocks"]))
    return out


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
    if "engine" in d and d["engine"] not in ("fast", "reference"):
        c.fail(f"{at}.engine", f"must be fast or reference, got {str(d['engine'])[:40]!r}")
    bad_ranking = ranking_problem(d)
    if bad_ranking is not None:
        c.fail(f"{at}.ranking", bad_ranking)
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
        bad = fit_problem(r, d.get("ranking", "fit"))
        if bad is not None:
            c.fail(f"{ra}.{bad[0]}", bad[1])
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
