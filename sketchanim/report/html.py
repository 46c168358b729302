"""The forensic report's HTML page: a Jinja2 template (``templates/report.html.j2``) with autoescape on.

Every value of the report document reaches the page through the template, escaped
(:func:`_escape`: ``& < > " '`` and ``=``); the template marks no value safe: images are base64
text in ``data:`` URIs and the sketches' SVG is built in the template from numbers formatted
here. The page carries no script and a Content-Security-Policy that forbids one
(``default-src 'none'``, no ``script-src``), allows images only as ``data:`` URIs and the one
style block only by its sha256: whatever a project field holds, it cannot run, load anything,
or restyle the verification banner at the top of the page.

Public API::

    render_html(report, *, expand=False) -> str
    CONTENT_SECURITY_POLICY -> str
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
from pathlib import Path
from typing import Mapping

import jinja2
import markupsafe

from .flags import RULES as FLAG_RULES
from .render import DEFAULT_CAMERA

__all__ = ["render_html", "CONTENT_SECURITY_POLICY", "CSS"]

CSS = """
body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;margin:24px;color:#222;max-width:1150px}
h1{font-size:22px}h2{font-size:17px;border-bottom:1px solid #bbb;padding-bottom:3px;margin-top:28px}
table{border-collapse:collapse;font-size:12px;margin:6px 0}td,th{border:1px solid #ccc;padding:2px 6px;text-align:left;vertical-align:top}
th{background:#eee}code,.mono{font-family:DejaVu Sans Mono,monospace;font-size:12px;word-break:break-all}
.ok{color:#1b5e20;font-weight:bold}.bad{color:#b71c1c;font-weight:bold}
.banner{padding:10px 16px;margin:0 0 16px 0;border:3px solid;font-size:14px}
.banner ul{margin:4px 0 0 0}.banner li{word-break:break-all}
.banner-bad{background:#ffebee;border-color:#b71c1c;color:#7f0000}
.banner-ok{background:#e8f5e9;border-color:#1b5e20;color:#1b5e20}
.banner-title{font-size:17px;font-weight:bold;margin:0}
.warnings{background:#fff8e1;border:1px solid #f9a825;padding:4px 12px;font-size:12px}
.kind-retrieved{background:#e8f5e9}.kind-blend{background:#fff3e0}.kind-interpolated{background:#ffebee}.kind-resampled{background:#f3e5f5}
.frames{display:flex;flex-wrap:wrap;gap:8px}.frames figure{margin:0}.frames figcaption{font-size:11px}
.sketch{border:1px solid #ccc;background:#fff}
pre{background:#f6f6f6;padding:8px;white-space:pre-wrap;font-size:12px}
.thumbs{display:flex;flex-wrap:wrap;gap:4px}.thumbs figure{margin:0}.thumbs figcaption{font-size:10px}
.chosen{background:#e3f2fd;font-weight:bold}h3{font-size:14px;margin:14px 0 2px 0}
.note{font-size:11px;color:#555;font-weight:normal}.interp{background:#fff3e0;font-weight:bold}.map{font-size:11px}
.flags{background:#fffde7;border:2px solid #f9a825;padding:4px 12px 8px 12px}.flags li{margin:3px 0;font-size:13px}.flag-kind{font-weight:bold;font-size:11px;text-transform:uppercase}
"""
_STROKE_COLOURS = {"spine": "#333", "head": "#333", "arm": "#1565c0", "leg": "#2e7d32", "motion": "#e65100",
                   "rotation": "#6a1b9a"}


def _escape(value) -> markupsafe.Markup:
    """HTML escaping of one value, ``=`` included (``&#61;``): a hostile value then holds no
    ``name=`` either, whatever context it lands in; a browser reads ``&#61;`` back as ``=``.
    None is shown as a dash."""
    if isinstance(value, markupsafe.Markup):
        return value
    if value is None:
        return markupsafe.Markup("—")  # a value not known or not recorded
    return markupsafe.Markup(str(markupsafe.escape(value)).replace("=", "&#61;"))


# The style block is allowed by the hash of its exact text as the template writes it (escaped:
# the CSS holds no character that escaping changes, so the two are the same).
_CSS_TEXT = str(_escape(CSS))
if _CSS_TEXT != CSS:  # pragma: no cover - a change to CSS that escaping would alter
    raise RuntimeError("the report's CSS must not hold characters that HTML escaping changes (&<>\"'=)")
_CSS_HASH = base64.b64encode(hashlib.sha256(CSS.encode("utf-8")).digest()).decode("ascii")
CONTENT_SECURITY_POLICY = (f"default-src 'none'; img-src data:; style-src 'sha256-{_CSS_HASH}'; "
                           "base-uri 'none'; form-action 'none'")


def _fmt(value, spec: str) -> str:
    """``format(value, spec)`` for numbers; anything else (None, text) as ``str``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return "—" if value is None else str(value)
    return format(value, spec)


def _json(value) -> str:
    # Plain text: the template escapes it like any other value.
    return json.dumps(value, ensure_ascii=False, default=str)


_ENV = jinja2.Environment(
    loader=jinja2.FileSystemLoader(str(Path(__file__).resolve().parent / "templates")),
    autoescape=True,
    undefined=jinja2.StrictUndefined,
    trim_blocks=True,
    lstrip_blocks=True,
    keep_trailing_newline=True,
    # Every {{ value }} goes through _escape (a Markup result is not escaped again by autoescape).
    finalize=_escape,
)
def _rounded(value, digits: int = 3):
    """``value`` with every float rounded to ``digits`` decimals, recursively: what the page
    shows of a JSON value (the JSON report keeps full precision)."""
    if isinstance(value, float):
        return round(value, digits) if math.isfinite(value) else value
    if isinstance(value, Mapping):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v, digits) for v in value]
    return value


_FEET = ("left", "right")


def _foot_sliding(join: Mapping) -> str:
    """A join's foot sliding in words: per foot the mean horizontal speed (m/s, 2 decimals)
    over the blend's frames where that foot is in contact in both inputs, plain blending ->
    with foot locking; "not applicable" with the reason where there is no figure."""
    fs = join.get("foot_sliding_m_per_s")
    if not isinstance(fs, Mapping):
        return "not applicable: " + str(join.get("foot_sliding_reason") or "no blend at this join")
    plain, locked = fs.get("plain") or [None, None], fs.get("locked") or [None, None]
    contact = fs.get("contact_frames") or [None, None]
    parts = []
    for k, foot in enumerate(_FEET):
        a = _number(plain[k]) if k < len(plain) else None
        b = _number(locked[k]) if k < len(locked) else None
        if a is None:
            parts.append(f"{foot} foot: not applicable (not in contact in both blended motions at any frame)")
            continue
        n = contact[k] if k < len(contact) and isinstance(contact[k], int) else None
        over = f" over {n} contact frame{'' if n == 1 else 's'}" if n is not None else ""
        if fs.get("foot_lock") is False:
            parts.append(f"{foot} foot: {a:.2f} m/s{over} (foot locking off)")
        else:
            parts.append(f"{foot} foot: {a:.2f} → {'—' if b is None else f'{b:.2f}'} m/s{over}")
    return "; ".join(parts)


_ENV.filters["fmt"] = _fmt
_ENV.filters["json"] = _json
_ENV.filters["rounded"] = _rounded
_ENV.filters["foot_sliding"] = _foot_sliding


def _number(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


#: Points of one stroke drawn at most: a thumbnail 120-160 px wide shows no more, and a stroke
#: of 100,000 points (what a sketch may hold) would otherwise be written out whole.
MAX_DRAWN_POINTS = 200


def _thinned(points: list, limit: int = MAX_DRAWN_POINTS) -> list:
    """At most ``limit`` of ``points``, evenly spaced, the first and the last kept."""
    n = len(points)
    if n <= limit:
        return points
    return [points[round(k * (n - 1) / (limit - 1))] for k in range(limit)]


def _sketch(sketch: Mapping, width: int = 160, *, fit: bool = False) -> dict:
    """A sketch as numbers for the template's SVG: ``width``, ``height``, ``view`` (the viewBox:
    the whole canvas, or with ``fit`` the strokes' bounds and a margin), ``stroke`` (line width
    in canvas units) and per stroke a colour (by role, from a fixed table) and its points,
    formatted here from floats, at most :data:`MAX_DRAWN_POINTS` per stroke (evenly spaced;
    the bounds are those of every point)."""
    canvas = sketch.get("canvas") if isinstance(sketch.get("canvas"), (list, tuple)) else None
    cw = _number(canvas[0]) if canvas and len(canvas) >= 2 else None
    ch = _number(canvas[1]) if canvas and len(canvas) >= 2 else None
    cw = cw if cw and cw > 0 else 1200.0
    ch = ch if ch and ch > 0 else 900.0
    strokes, xs, ys = [], [], []
    for s in sketch.get("strokes") or []:
        if not isinstance(s, Mapping):
            continue
        pts = []
        for p in s.get("points") or []:
            if isinstance(p, (list, tuple)) and len(p) >= 2:
                x, y = _number(p[0]), _number(p[1])
                if x is not None and y is not None:
                    pts.append((x, y))
                    xs.append(x)
                    ys.append(y)
        role = s.get("role")
        colour = _STROKE_COLOURS.get(role, "#000") if isinstance(role, str) else "#000"
        strokes.append({"colour": colour, "points": " ".join(f"{x:.1f},{y:.1f}" for x, y in _thinned(pts))})
    x0, y0, vw, vh = 0.0, 0.0, cw, ch
    if fit and xs:
        span = max(max(xs) - min(xs), max(ys) - min(ys), 1.0)
        margin = 0.08 * span
        x0, y0 = min(xs) - margin, min(ys) - margin
        vw, vh = max(xs) - min(xs) + 2 * margin, max(ys) - min(ys) + 2 * margin
    # A fitted thumbnail is a square (the view centred in it: SVG's default aspect handling);
    # otherwise the height follows the view's aspect, within 1/4 and 4 times the width.
    height = int(width) if fit else int(min(max(width * vh / vw, width / 4), width * 4))
    return {"width": int(width), "height": height, "cw": f"{cw:g}", "ch": f"{ch:g}",
            "view": f"{x0:.1f} {y0:.1f} {vw:.1f} {vh:.1f}", "stroke": f"{max(vw, vh) / 90 if fit else 6:.1f}",
            "strokes": strokes}


def _drawings(d: dict, sketches) -> tuple[list[dict], dict]:
    """The page's sketch drawings: ``(gallery, thumbs)``, the gallery (every sketch, :func:`_sketch`
    of the whole canvas) and :func:`_block_thumbs`, each drawing with its sketch index ``n``
    and ``first``: True for the first drawing of that sketch in page order (the thumbnails of
    section 5 come before the gallery), whose strokes the page writes (``id="sketch-<n>"``);
    every later drawing of it refers to them (SVG ``<use>``), so a sketch's points are on
    the page once however many blocks its query found."""
    seen: set[int] = set()

    def once(drawing: dict, n: int) -> dict:
        first = n not in seen
        seen.add(n)
        return {**drawing, "n": n, "first": first, "strokes": drawing["strokes"] if first else []}

    thumbs = {k: [once(t, t["n"]) for t in ts] for k, ts in _block_thumbs(d, sketches).items()}
    gallery = [once(_sketch(s), n) for n, s in enumerate(sketches) if isinstance(s, Mapping)]
    return gallery, thumbs


def _block_thumbs(d: dict, sketches) -> dict:
    """``{block index: [thumbnail, ...]}``: the sketches of the query each linked block was
    found by (:func:`_sketch` at thumbnail size, each with its index ``n``; each sketch's
    thumbnail computed once)."""
    out, made = {}, {}
    for b in d.get("blocks") or []:
        fb = b.get("found_by")
        if not isinstance(fb, Mapping) or "problem" in fb:
            continue
        thumbs = []
        for i in fb.get("sketches") or []:
            if isinstance(i, int) and 0 <= i < len(sketches) and isinstance(sketches[i], Mapping):
                if i not in made:
                    made[i] = {**_sketch(sketches[i], 120, fit=True), "n": i}
                thumbs.append(made[i])
        out[b["index"]] = thumbs
    return out


def _inputs_text(inputs) -> str:
    return "; ".join(f"{s} frame {f} × {w:.2f}" for s, f, w in inputs)


def _conversions(d: dict) -> list[dict]:
    """Each source's ``conversion`` as the page's table shows it: numbers rounded for reading,
    the mapping as ``{joint, source, interpolated}`` rows in canonical order."""
    out = []
    for key, s in (d.get("sources") or {}).items():
        c = s.get("conversion") if isinstance(s.get("conversion"), Mapping) else {}
        mapping = c.get("mapping") if isinstance(c.get("mapping"), Mapping) else {}
        interp = set(c.get("interpolated") or [])
        scale = _number(c.get("scale_to_m"))
        fps = _number(c.get("fps"))
        rt = c.get("retargeting") if isinstance(c.get("retargeting"), Mapping) else {}
        out.append({
            "key": key, "kind": c.get("kind", s.get("format")),
            "units": c.get("units"), "scale_to_m": None if scale is None else f"{scale:.6g}",
            "units_text": c.get("units_text") or (f"{c.get('units')} x {scale:.6g}" if scale is not None else None),
            "units_from": c.get("units_from") or "not recorded",
            "up_text": c.get("up_text") or c.get("up_axis"),
            "fps": None if fps is None else f"{fps:.2f}", "fps_from": c.get("fps_from") or "not recorded",
            "mapping": [{"joint": k, "source": v, "interpolated": k in interp} for k, v in mapping.items()],
            "n_interpolated": len(interp),
            "retargeting": rt.get("description") or "not recorded",
            "read_from": c.get("read_from") or "not recorded",
        })
    return out


def _ranges(d: dict) -> list[dict]:
    out = []
    for r in d["ranges"]:
        frames = f"{r['from']}–{r['to']}" if r["to"] > r["from"] else f"{r['from']}"
        if r["kind"] == "retrieved":
            src = d["sources"].get(r["source"], {})
            what = (f"{r['source']} = {src.get('path')} (take {src.get('take', '?')}), source frames "
                    f"{r['source_from']}–{r['source_to']} (block {r['block']})")
        else:
            what = f"first: {_inputs_text(r['inputs_first'])}"
            if r["to"] > r["from"]:
                what += f"; last: {_inputs_text(r['inputs_last'])}"
        out.append({"kind": r["kind"], "frames": frames, "what": what, "from": r["from"], "to": r["to"]})
    return out


def _flags(d: dict) -> list[dict]:
    """The document's ``flags`` numbered from 1 (the numbers on the speed plot), each with the
    collapsed provenance rows (``{"from", "to"}``) its frames fall in, for the links."""
    out = []
    for n, f in enumerate(d.get("flags") or [], start=1):
        a, b = (int(x) for x in f["frames"])
        rows = [{"from": r["from"], "to": r["to"]} for r in d.get("ranges") or [] if r["from"] <= b and r["to"] >= a]
        out.append({"n": n, "kind": f["kind"], "message": f["message"], "first": a, "last": b, "rows": rows})
    return out


def _per_frame(d: dict) -> list[dict]:
    fps = d["fps"]
    return [{"i": p["i"], "time": p["i"] / fps, "kind": p["kind"],
             "what": f"{p['source']} frame {p['frame']}" if p["kind"] == "retrieved" else _inputs_text(p["inputs"])}
            for p in d["per_frame"]]


def _signers(audit: Mapping) -> str:
    signers = [str(s) for s in audit.get("signers") or []]
    return ", ".join(f"key {s}" for s in signers) if signers else "no key"


def render_html(report, *, expand: bool = False) -> str:
    """One self-contained HTML page of ``report`` (a :class:`sketchanim.report.Report`):
    the verification banner first, then the report's sections; images as data URIs. A scene of
    several characters (a document with ``characters``) gets :func:`.html_cast.render_cast_html`.

    ``expand`` opens the collapsible sections (the full per-frame table, the audit entries):
    what a printed copy (PDF) shows.
    """
    d = report.document
    if "scene_clock" in d and "characters" in d:
        from .html_cast import render_cast_html  # a scene of several characters: its own page

        return render_cast_html(report, expand=expand)
    composed = not d.get("composition_refused")
    images = {k: base64.b64encode(v).decode("ascii") for k, v in report.images.items()}
    keyframes = []
    if composed:
        kinds = {p["i"]: p["kind"] for p in d["per_frame"]}
        for key in report.images:
            if key.startswith("keyframe:"):
                f = int(key.split(":")[1])
                keyframes.append({"frame": f, "time": f / d["fps"], "kind": kinds.get(f), "b64": images[key]})
    settings = d.get("settings") or {}
    rc = d.get("render_camera") if isinstance(d.get("render_camera"), Mapping) else {}
    ctx = {
        "d": d, "composed": composed, "expand": bool(expand), "css": _CSS_TEXT, "csp": CONTENT_SECURITY_POLICY,
        "name": Path(d["input"]["path"]).name, "images": images, "keyframes": keyframes,
        "camera": rc.get("requested") or settings.get("camera") or DEFAULT_CAMERA,
        "camera_used": rc.get("used") or settings.get("camera") or DEFAULT_CAMERA,
        "camera_note": rc.get("note"),
        "conversions": _conversions(d),
        "settings_json": _json(_rounded({k: v for k, v in settings.items() if k != "scene"})),
        **dict(zip(("sketches", "block_thumbs"), _drawings(d, report.sketches) if composed else ([], {}))),
        "ranges": _ranges(d) if composed else [], "per_frame": _per_frame(d) if composed else [],
        "flags": _flags(d) if composed else [], "flag_rules": FLAG_RULES,
        "signers": _signers(d["audit"]),
    }
    return _ENV.get_template("report.html.j2").render(**ctx)
