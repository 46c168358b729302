"""Checks of a project's ``settings``: what this program reads back (camera, measurements,
audit anchor, calibration, scene, bone lengths); other keys are kept as they are.

The bone-lengths mode (:data:`BONE_LENGTHS`, :func:`sketchanim.core.compose.compose`'s
``bone_lengths``) is stated by a project's ``settings["bone_lengths"]`` or a sequence file's
top-level ``"bone_lengths"``; :func:`check_bone_lengths` checks either, and
:func:`resolve_bone_lengths` is the order every reader follows: the command line's choice,
else the file's, else the reader's default (:data:`EXPORT_BONE_LENGTHS` for ``sketchanim
export``, so that a file stating none exports as it always has; :data:`FORENSIC_BONE_LENGTHS`
for ``sketchanim report`` and the window).
"""

from __future__ import annotations

from sketchanim.core.timeline import MAX_COMPOSED_FRAMES

from .projectchecks import MAX_YAW_DEG, MAX_SOURCE_FRAME, ProjectError, _Check, _short

_HEX = frozenset("0123456789abcdef")
MAX_COORD_M = 1e6  # a scene position or ground height, metres (1000 km)
MAX_SIZE_PX = 1_000_000  # an image side, pixels

#: The bone-lengths modes: ``"own"`` (every block keeps its own clip's bones) and ``"common"``
#: (every block posed on the first block's bones).
BONE_LENGTHS = ("own", "common")
#: ``sketchanim export``'s mode for a file that states none (what it did before files stated one).
EXPORT_BONE_LENGTHS = "common"
#: The mode of ``sketchanim report`` and of the window for a file that states none, and of a
#: new project: a retrieved frame is its source frame only moved and turned.
FORENSIC_BONE_LENGTHS = "own"


def check_bone_lengths(value, at: str, file: str):
    """``value`` when it is one of :data:`BONE_LENGTHS` or None (not stated); otherwise
    :class:`ProjectError` naming ``file`` and the JSON path ``at``."""
    if value is None or (isinstance(value, str) and value in BONE_LENGTHS):
        return value
    raise ProjectError(file, at, f"must be one of {', '.join(map(repr, BONE_LENGTHS))}, got {_short(value)}")


def resolve_bone_lengths(flag: str | None, stated: str | None, default: str) -> str:
    """The bone-lengths mode to compose with: ``flag`` (the command line's) when given, else
    ``stated`` (the project's ``settings["bone_lengths"]`` or the sequence file's), else
    ``default`` (:data:`EXPORT_BONE_LENGTHS` or :data:`FORENSIC_BONE_LENGTHS`). Each must be
    one of :data:`BONE_LENGTHS` (ValueError otherwise)."""
    for v in (flag, stated, default):
        if v is not None:
            if v not in BONE_LENGTHS:
                raise ValueError(f"bone_lengths must be one of {', '.join(BONE_LENGTHS)}, got {v!r}")
            return v
    raise ValueError("no bone-lengths default given")


def _sha256(c: _Check, v, at: str) -> str:
    if not isinstance(v, str) or len(v) != 64 or not set(v) <= _HEX:
        c.fail(at, f"must be 64 lower-case hex digits, got {_short(v)}")
    return v


def _vector(c: _Check, v, at: str, n: int, bound: float) -> list:
    c.arr(v, at)
    if len(v) != n:
        c.fail(at, f"must be a list of {n} numbers, got {_short(v)}")
    return [c.number(x, f"{at}[{i}]", lo=-bound, hi=bound) for i, x in enumerate(v)]


def _strings(c: _Check, d: dict, at: str, keys) -> None:
    for k in keys:
        if d.get(k) is not None:
            c.string(d[k], f"{at}.{k}", empty=True)


def validate_settings(settings, at: str = "$.settings", file: str = "<project>") -> dict:
    """Check the settings this program reads back; returns a copy (other keys kept as they are).

    Checked, each only when present and not null (types, finite numbers within bounds, the
    fields the readers need):

    - ``camera`` (the report's render camera): ``azimuth_deg``, ``elevation_deg`` (-90..90),
      ``distance_m`` (> 0);
    - ``measurements``: a list of ``{"frame": int, "a": joint, "b": joint or null,
      "label": str, "ground_y": m}``;
    - ``audit_anchor``: ``{"entries": int >= 0, "head": str or null, ...}`` (the audit log's
      anchor, :mod:`sketchanim.storage.audit`; further string fields such as ``key`` kept);
    - ``calibration``: ``{"height_m": m, "limbs_m": {limb: m}}`` (its ranges are
      :class:`sketchanim.core.calibrate.Calibration`'s);
    - ``scene`` (:mod:`sketchanim.storage.scene`): ``meshes``, ``images``, ``placements`` with
      their fields (paths non-empty strings, ``sha256`` 64 hex digits, positions, scales);
    - ``bone_lengths``: one of :data:`BONE_LENGTHS` (:func:`check_bone_lengths`).

    Raises :class:`ProjectError` naming ``file`` and the JSON path (``$.settings.camera.azimuth_deg``).
    """
    c = _Check(file)
    d = dict(c.obj(settings, at))
    if d.get("camera") is not None:
        ca = f"{at}.camera"
        cam = c.obj(d["camera"], ca)
        c.optional(cam, "azimuth_deg", ca, c.number, lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)
        c.optional(cam, "elevation_deg", ca, c.number, lo=-90.0, hi=90.0)
        c.optional(cam, "distance_m", ca, c.number, lo=0.0, hi=MAX_COORD_M, strict_lo=True)
    if d.get("measurements") is not None:
        for i, m in enumerate(c.arr(d["measurements"], f"{at}.measurements")):
            ma = f"{at}.measurements[{i}]"
            c.obj(m, ma)
            for k in ("frame", "a"):
                if k not in m:
                    c.fail(f"{ma}.{k}", "missing")
            c.integer(m["frame"], f"{ma}.frame", hi=MAX_COMPOSED_FRAMES)
            c.string(m["a"], f"{ma}.a")
            if m.get("b") is not None:
                c.string(m["b"], f"{ma}.b")
            _strings(c, m, ma, ("label",))
            c.optional(m, "ground_y", ma, c.number, lo=-MAX_COORD_M, hi=MAX_COORD_M)
    if d.get("audit_anchor") is not None:
        aa = f"{at}.audit_anchor"
        anchor = c.obj(d["audit_anchor"], aa)
        c.optional(anchor, "entries", aa, c.integer, hi=MAX_AUDIT_ENTRIES)
        _strings(c, anchor, aa, ("head", "key"))
    if d.get("calibration") is not None:
        ka = f"{at}.calibration"
        cal = c.obj(d["calibration"], ka)
        if "height_m" not in cal:
            c.fail(f"{ka}.height_m", "missing")
        c.number(cal["height_m"], f"{ka}.height_m")
        if cal.get("limbs_m") is not None:
            for k, v in c.obj(cal["limbs_m"], f"{ka}.limbs_m").items():
                c.number(v, f"{ka}.limbs_m.{k}")
    if d.get("scene") is not None:
        _validate_scene(c, d["scene"], f"{at}.scene")
    check_bone_lengths(d.get("bone_lengths"), f"{at}.bone_lengths", file)
    return d


MAX_AUDIT_ENTRIES = 10**9  # an anchor's entry count (a log appends a few entries per save)


def _validate_scene(c: _Check, scene, at: str) -> None:
    sc = c.obj(scene, at)
    for i, m in enumerate(c.arr(sc.get("meshes") or [], f"{at}.meshes")):
        ma = f"{at}.meshes[{i}]"
        c.obj(m, ma)
        c.string(m.get("path"), f"{ma}.path")
        _sha256(c, m.get("sha256"), f"{ma}.sha256")
        c.optional(m, "scale", ma, c.number, lo=0.0, hi=MAX_COORD_M, strict_lo=True)
        if m.get("up_axis") is not None and m["up_axis"] not in ("y", "z"):
            c.fail(f"{ma}.up_axis", f"must be 'y' or 'z', got {_short(m['up_axis'])}")
        if m.get("position") is not None:
            _vector(c, m["position"], f"{ma}.position", 3, MAX_COORD_M)
        c.optional(m, "yaw_deg", ma, c.number, lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)
        _strings(c, m, ma, ("label",))
    for i, im in enumerate(c.arr(sc.get("images") or [], f"{at}.images")):
        ia = f"{at}.images[{i}]"
        c.obj(im, ia)
        c.string(im.get("path"), f"{ia}.path")
        _sha256(c, im.get("sha256"), f"{ia}.sha256")
        if "metres_per_pixel" not in im:
            c.fail(f"{ia}.metres_per_pixel", "missing")
        c.number(im["metres_per_pixel"], f"{ia}.metres_per_pixel", lo=0.0, hi=MAX_COORD_M, strict_lo=True)
        size = c.arr(im.get("size_px"), f"{ia}.size_px")
        if len(size) != 2:
            c.fail(f"{ia}.size_px", f"must be [width, height] in pixels, got {_short(size)}")
        for k, v in enumerate(size):
            c.integer(v, f"{ia}.size_px[{k}]", lo=1, hi=MAX_SIZE_PX)
        if im.get("origin_px") is not None:
            _vector(c, im["origin_px"], f"{ia}.origin_px", 2, MAX_COORD_M)
        if im.get("position") is not None:
            _vector(c, im["position"], f"{ia}.position", 2, MAX_COORD_M)
        c.optional(im, "yaw_deg", ia, c.number, lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)
        _strings(c, im, ia, ("label",))
    for i, pl in enumerate(c.arr(sc.get("placements") or [], f"{at}.placements")):
        pa = f"{at}.placements[{i}]"
        c.obj(pl, pa)
        if "block" not in pl:
            c.fail(f"{pa}.block", "missing")
        c.integer(pl["block"], f"{pa}.block", hi=MAX_SOURCE_FRAME)
        if "position" not in pl:
            c.fail(f"{pa}.position", "missing")
        _vector(c, pl["position"], f"{pa}.position", 2, MAX_COORD_M)
        c.optional(pl, "facing_deg", pa, c.number, lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)

