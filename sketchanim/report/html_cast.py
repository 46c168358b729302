"""The report page of a scene of several characters (``templates/report_cast.html.j2``).

Rendered with the environment of :mod:`.html` (autoescape, every value escaped, ``=``
included; no script; the same Content-Security-Policy and style block): the verification
banner first, a table of the characters, the **Interactions** section (per measurement its
distance and closing-speed plot with the contacts shaded and the threshold drawn, and the
contact table), then one section per character (flags, placements, blocks, joins,
retrieved-only, provenance of every frame, plots, conversions, its export), the inputs and
sources shared by the scene, and the audit log.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping
from pathlib import Path

from .html import (
    _CSS_TEXT,
    _ENV,
    CONTENT_SECURITY_POLICY,
    _conversions,
    _flags,
    _inputs_text,
    _json,
    _ranges,
    _rounded,
    _signers,
)
from .interactions import contact_rows

__all__ = ["render_cast_html"]


def _character(d: dict, k: int, c: Mapping, images: dict) -> dict:
    """What the page shows of character ``c`` (the document's ``characters[k]``)."""
    name = c["name"]
    mine = {s: src for s, src in d["sources"].items() if name in (src.get("characters") or [])}
    retarget = ((c.get("retargeting") or {}).get("sources") or {})
    conversions = []
    for cv in _conversions({"sources": mine}):
        rt = retarget.get(cv["key"])
        if isinstance(rt, Mapping) and rt.get("description"):
            cv["retargeting"] = rt["description"]
        conversions.append(cv)
    fps, start = float(c["fps"]), float(c["start_s"])
    per_frame = [{"i": p["i"], "time": start + p["i"] / fps, "kind": p["kind"],
                  "what": f"{p['source']} frame {p['frame']}" if p["kind"] == "retrieved" else _inputs_text(p["inputs"])}
                 for p in c["per_frame"]]
    flags = _flags({"flags": [f for f in d.get("flags") or [] if f.get("character") == name], "ranges": c["ranges"]})
    return {**c, "k": k, "end_s": start + (int(c["frames"]) - 1) / fps,
            "blocks": [b for b in d.get("blocks") or [] if b.get("character") == name],
            "joins": [j for j in d.get("joins") or [] if j.get("character") == name],
            "flags": flags, "ranges": _ranges({"ranges": c["ranges"], "sources": d["sources"]}),
            "per_frame": per_frame, "conversions": conversions,
            "speeds": images.get(f"speeds:{k}"), "scores": images.get(f"scores:{k}")}


def render_cast_html(report, *, expand: bool = False) -> str:
    """One self-contained HTML page of a scene's ``report`` (a :class:`sketchanim.report.Report`
    whose document has ``characters``); ``expand`` opens the collapsible sections."""
    d = report.document
    images = {k: base64.b64encode(v).decode("ascii") for k, v in report.images.items()}
    fps = float(d["scene_clock"]["fps"])
    interactions = [{"n": n, "s": s, "rows": contact_rows(s, fps), "b64": images.get(f"interaction:{n - 1}")}
                    for n, s in enumerate(d.get("interactions") or [], start=1)]
    scene_frames = []
    for key in report.images:
        if key.startswith("scene:"):
            f = int(key.split(":")[1])
            what = "; ".join(f"closest approach of {s['title']}" for s in d.get("interactions") or []
                             if s.get("min_frame") == f)
            scene_frames.append({"frame": f, "time": d["scene_clock"]["start_s"] + f / fps, "b64": images[key],
                                 "what": what})
    settings = d.get("settings") or {}
    ctx = {"d": d, "expand": bool(expand), "css": _CSS_TEXT, "csp": CONTENT_SECURITY_POLICY,
           "name": Path(d["input"]["path"]).name, "interactions": interactions, "scene_frames": scene_frames,
           "chars": [_character(d, k, c, images) for k, c in enumerate(d["characters"])],
           "settings_json": _json(_rounded({k: v for k, v in settings.items() if k != "scene"})),
           "signers": _signers(d["audit"])}
    return _ENV.get_template("report_cast.html.j2").render(**ctx)
