"""The forensic report of a composition: provenance of every frame, renders, plots, audit log.

:func:`build_report` composes a project (``.sketchanim``) or a ``sketchanim.sequence/1`` file
exactly as ``sketchanim export`` does (the same code path: :func:`storage.sequence.compose_sequence`
then, for a project, :func:`storage.scene.apply_project_context`), writes the BVH to a temporary
file in the same process and records its sha256, and gathers:

- the verification (:func:`storage.verify.verify_input`, the code ``sketchanim verify`` runs):
  the document's ``verification`` (``ok``, ``problems``, FORMATS.md) and each source's
  ``sha256_now`` and ``verified``; when the database is not this program's or stored motion is
  not what was imported, nothing is composed and the report is the verification alone
  (``composition_refused``);
- the ``sketchanim.provenance/1`` document (:func:`storage.sequence.provenance`: per frame, its
  source, take and frame, or the inputs and weights it was synthesised from), with added fields
  (FORMATS.md allows them): ``input`` (the file and its sha256), ``settings`` (foot locking,
  units, calibration, scene), ``export`` (the exact rebuild command and the BVH's sha256),
  ``blocks`` (each block's window, the query results and sketches that led to it), ``joins``
  (how every join was synthesised: ease curve, interpolation), ``ranges`` (runs of consecutive
  retrieved frames of one source collapsed), ``retrieved_only`` (the joins, resampled blocks
  and placements that would need synthesis), ``measurements``, ``placements`` (per placement:
  stated, achieved and composed position / facing, the match pivot's and how the join into the
  block absorbs the difference: :func:`storage.scene.placement_residuals`), ``scene_files``
  (re-hashed) and ``audit`` (the log's verification, its signers' key fingerprints, its entries);
- key frames rendered off screen (pyvista) from the project's camera, with the scene;
- plots (matplotlib, Agg) of every block's match score and of joint speeds over time.

:func:`render_html` (:mod:`storage.report_html`: a Jinja2 template, autoescaped, no script, a
Content-Security-Policy that forbids one) turns it into one self-contained HTML file with the
verification's failures first, in a banner at the top; :func:`html_to_pdf`
(:mod:`storage.report_browser`) prints that same page with a headless Chromium-family browser,
JavaScript off, atomically. The database is opened read-only; no output may be one of the
report's inputs.

Public API (Qt-free; the window can call every one)::

    build_report(input_path, db=None, *, foot_lock=True, units="m", render=True,
                 max_keyframes=8, size=(480, 360)) -> Report
    Report.document -> dict          # the sketchanim.provenance/1 document (with the added fields)
    render_html(report, *, expand=False) -> str
    Report.verification -> storage.verify.Verification
    write_report(report, out, *, pdf=False, browser=None) -> Path   # .html, .json or .pdf
    refuse_inputs(out, protected_paths) -> None                     # ReportError when out is an input
    collapse_ranges(per_frame) -> list[dict]
    synthesis_joins(timeline) -> list[dict]
    block_matches(project, timeline) -> list[list[dict]]
    export_command(input_path, db_path, out="rebuilt.bvh", foot_lock=True, units="m") -> str
    render_keyframes(positions, frames, *, scene=None, camera=None, size=(480, 360)) -> list[bytes]
    find_browser() -> str | None
    html_to_pdf(html_path, pdf_path, browser=None) -> Path
    html_to_png(html_path, png_path, browser=None, window_size=(1200, 2000)) -> Path
    ReportError(ValueError), NoBrowserError(ReportError)
"""

from __future__ import annotations

import io
import json
import math
import os
import shlex
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from sketchanim.core.compose import KINDS, Composed
from sketchanim.core.skeleton import CANONICAL_NAMES, CANONICAL_PARENTS
from sketchanim.core.timeline import Timeline, plays_retrieved

from .filehash import file_sha256
from .jsonvalues import json_default
from .report_browser import NoBrowserError, ReportError, find_browser, html_to_pdf, html_to_png
from .report_html import render_html

__all__ = [
    "Report",
    "ReportError",
    "NoBrowserError",
    "build_report",
    "render_html",
    "write_report",
    "collapse_ranges",
    "synthesis_joins",
    "block_matches",
    "export_command",
    "render_keyframes",
    "find_browser",
    "html_to_pdf",
    "html_to_png",
    "refuse_inputs",
    "EASE_DESCRIPTIONS",
]

# How each kind of synthesised frame is made (core/compose.py, steps 1 and 3).
EASE_DESCRIPTIONS = {
    "overlap": "blend: w = smoothstep((j + 1) / (L + 1)) = 3u^2 - 2u^3 over the L overlapping frames; "
               "slerp per joint, lerp of the root; foot locking by two-bone IK where both inputs are in contact",
    "nested": "blend in and out: w = smoothstep(1 - |2u - 1|), u = (j + 1) / (L + 1); slerp per joint, lerp of the root",
    "gap": "interpolation: slerp per joint at s = g / (G + 1) between the last frame before and the first frame "
           "after; root by a cubic Hermite curve with the two ends' velocities",
    "resampled": "resampling: composed frame k of m shows source position from + k (n - 1) / (m - 1); slerp per "
                 "joint and lerp of the root between the two source frames around it",
}
_BONE_COLOURS = {"l_": (0.85, 0.25, 0.2), "r_": (0.2, 0.4, 0.85)}
_KIND_COLOURS = {"retrieved": "#2e7d32", "blend": "#ef6c00", "interpolated": "#c62828", "resampled": "#6a1b9a"}


@dataclass
class Report:
    """Everything the report shows.

    Attributes
    ----------
    document : dict
        The ``sketchanim.provenance/1`` document with the added fields (see the module doc).
    composed : Composed
        The composition the export was made from (calibration and placement applied).
    timeline : Timeline
    images : dict str -> bytes
        PNG images: ``"keyframe:<i>"`` per rendered frame, ``"overview"``, ``"scores"``, ``"speeds"``.
    sketches : list of dict
        The project's ``sketchanim.sketch/1`` documents (empty for a sequence file).
    verification : storage.verify.Verification or None
        What was verified when the report was made (the document's ``verification``).
    """

    document: dict
    composed: Composed | None
    timeline: Timeline
    images: dict = field(default_factory=dict)
    sketches: list = field(default_factory=list)
    verification: object = None


# ----------------------------------------------------------------------------- pieces


def collapse_ranges(per_frame: Sequence[Mapping]) -> list[dict]:
    """Runs of the per-frame list collapsed for reading.

    Consecutive ``retrieved`` frames of one source whose source frames go up by one become one
    row ``{"kind": "retrieved", "from": i0, "to": i1, "source": s, "source_from": f0,
    "source_to": f1}``; consecutive synthesised frames of one kind and join/block become
    ``{"kind": k, "from": i0, "to": i1, "inputs_first": [...], "inputs_last": [...]}``.
    """
    out: list[dict] = []
    for e in per_frame:
        i = int(e["i"])
        last = out[-1] if out else None
        if e["kind"] == "retrieved":
            if (last is not None and last["kind"] == "retrieved" and last["source"] == e["source"]
                    and last["to"] == i - 1 and last["source_to"] == e["frame"] - 1 and last.get("block") == e.get("block")):
                last["to"], last["source_to"] = i, int(e["frame"])
                continue
            out.append({"kind": "retrieved", "from": i, "to": i, "source": e["source"], "source_from": int(e["frame"]),
                        "source_to": int(e["frame"]), "block": e.get("block")})
        else:
            group = e.get("join", e.get("block"))
            if last is not None and last["kind"] == e["kind"] and last["to"] == i - 1 and last.get("group") == group:
                last["to"], last["inputs_last"] = i, e["inputs"]
                continue
            out.append({"kind": e["kind"], "from": i, "to": i, "group": group, "inputs_first": e["inputs"],
                        "inputs_last": e["inputs"]})
    return out


def synthesis_joins(timeline: Timeline) -> list[dict]:
    """Every join and block of ``timeline`` that needs synthesised frames (whatever its
    ``retrieved_only`` flag): what a retrieved-only reconstruction must fix.

    Each item: ``{"what": "join"|"block", "kind": gap|overlap|nested|resampled, "a", "b"
    (blocks), "frames": [first, last] composed frames, "n_frames", "description"}``.
    """
    if not timeline.blocks:
        return []
    lay = timeline.layout()
    out = []
    for j in lay.joins:
        if j.kind != "adjacent":
            out.append({"what": "join", "kind": j.kind, "a": j.a, "b": j.b, "frames": list(j.frames),
                        "n_frames": j.n_frames, "times": list(j.times), "description": j.describe()})
    for k in lay.order:
        b = timeline.blocks[k]
        if not plays_retrieved(b, lay.count[k], lay.fps):
            out.append({"what": "block", "kind": "resampled", "a": k, "b": k,
                        "frames": [lay.first[k], lay.first[k] + lay.count[k] - 1], "n_frames": lay.count[k],
                        "times": [b.start, b.end],
                        "description": f"block {k} ({b.describe()}): {b.n_frames} source frames at {b.fps:g} fps "
                                       f"played as {lay.count[k]} frames at {lay.fps:g} fps"})
    return out


def block_matches(project, timeline: Timeline) -> list[list[dict]]:
    """Per block (listed order): the query results of ``project`` that name its clip and a
    frame inside its window, best first: ``{"query", "sketches", "rank", "frame", "score",
    "camera", "swap"}``. A sequence file (``project`` None) gives empty lists."""
    out: list[list[dict]] = [[] for _ in timeline.blocks]
    if project is None:
        return out
    for qi, q in enumerate(project.queries):
        m = q.get("matches")
        if not m:
            continue
        for rank, r in enumerate(m.get("results", [])):
            for k, b in enumerate(timeline.blocks):
                if r.get("clip_id") == b.clip_id and b.from_frame <= r.get("frame", -1) <= b.to_frame:
                    out[k].append({"query": qi, "sketches": list(q.get("sketches", [])), "rank": rank,
                                   "frame": int(r["frame"]), "score": float(r["score"]),
                                   "camera": r.get("camera"), "swap": r.get("swap", "none")})
    for hits in out:
        hits.sort(key=lambda h: (-h["score"], h["query"], h["rank"]))
    return out


def export_command(input_path, db_path, out: str = "rebuilt.bvh", *, foot_lock: bool = True, units: str = "m") -> str:
    """The ``sketchanim export`` command line that rebuilds the report's BVH (POSIX quoting)."""
    args = ["sketchanim", "export", str(Path(input_path).resolve()), "--db", str(Path(db_path).resolve()),
            "--out", out]
    if units != "m":
        args += ["--units", units]
    if not foot_lock:
        args.append("--no-foot-lock")
    return shlex.join(args)


def _annotate_per_frame(per_frame: list[dict], composed: Composed) -> None:
    """Add the block (retrieved, resampled) or join (blend, interpolated) of every frame."""
    lay = composed.layout
    block_of = np.full(composed.n_frames, -1)
    for k in lay.order:
        block_of[lay.first[k]:lay.first[k] + lay.count[k]] = k
    join_of = np.full(composed.n_frames, -1)
    for n, j in enumerate(lay.joins):
        if j.n_frames:
            join_of[j.frames[0]:j.frames[1] + 1] = n
    for e in per_frame:
        i = e["i"]
        if e["kind"] in ("retrieved", "resampled"):
            e["block"] = int(block_of[i])
        else:
            e["join"] = int(join_of[i])


# ----------------------------------------------------------------------------- rendering


def _ensure_offscreen() -> None:
    if not os.environ.get("DISPLAY") and os.name != "nt":
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def _camera_position(target: np.ndarray, camera: Mapping | None, distance: float):
    az = math.radians(float((camera or {}).get("azimuth_deg", 35.0)))
    el = math.radians(float((camera or {}).get("elevation_deg", 12.0)))
    d = float((camera or {}).get("distance_m", distance))
    eye = target + d * np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])
    return [tuple(eye), tuple(target), (0.0, 1.0, 0.0)]


def _add(pl, mesh, **kw):
    # Adding an actor renders the window by default (~0.1 s each with software OpenGL).
    return pl.add_mesh(mesh, render=False, **kw)


def _add_scene(pl, scene, bounds_xz: np.ndarray) -> None:
    import pyvista as pv

    from .scene import image_plane, mesh_polydata

    lo, hi = bounds_xz
    size = float(max(hi - lo).max()) + 16.0
    centre = (lo + hi) / 2
    ground = pv.Plane(center=(centre[0], -0.002, centre[1]), direction=(0, 1, 0), i_size=size, j_size=size,
                      i_resolution=int(size), j_resolution=int(size))
    _add(pl, ground, color=(0.86, 0.86, 0.82), show_edges=True, edge_color=(0.7, 0.7, 0.66), lighting=False)
    if scene is None:
        return
    for item in scene.images:
        quad, tex = image_plane(item)
        _add(pl, quad, texture=tex, lighting=False)
    for item in scene.meshes:
        _add(pl, mesh_polydata(item), color=(0.62, 0.66, 0.72), opacity=0.55, smooth_shading=True)


def _figure(pos: np.ndarray):
    """Tube bones ``pyvista.PolyData`` per side (left, right, centre) of one pose ``[18, 3]``."""
    import pyvista as pv

    groups: dict[str, list] = {"l_": [], "r_": [], "c": []}
    for j in range(1, len(CANONICAL_NAMES)):
        name = CANONICAL_NAMES[j]
        g = name[:2] if name[:2] in ("l_", "r_") else "c"
        groups[g].append((pos[CANONICAL_PARENTS[j]], pos[j]))
    out = {}
    for g, segs in groups.items():
        if not segs:
            continue
        pts = np.array([p for s in segs for p in s])
        lines = np.hstack([[2, 2 * k, 2 * k + 1] for k in range(len(segs))])
        out[g] = pv.PolyData(pts, lines=lines).tube(radius=0.022)
    return out


def render_keyframes(positions: np.ndarray, frames: Sequence[int], *, scene=None, camera: Mapping | None = None,
                     size=(480, 360), trail: np.ndarray | None = None, placements=()) -> list[bytes]:
    """PNG images of ``frames`` of ``positions [F, 18, 3]`` (metres, Y up) rendered off screen.

    A stick figure (left side red, right side blue) on a ground grid, the scene's images and
    meshes, the root's path (``trail [F, 3]``) and placement markers; the camera looks at the
    pelvis from ``camera`` (``azimuth_deg`` about +Y from +Z, ``elevation_deg``, ``distance_m``).
    """
    _ensure_offscreen()
    import pyvista as pv
    from PIL import Image

    pos = np.asarray(positions, dtype=np.float64)
    xz = pos[:, 0][:, [0, 2]]
    bounds = np.array([xz.min(axis=0), xz.max(axis=0)])
    out = []
    # One plotter: the scene is built once, the figure's actors are swapped per frame.
    pl = pv.Plotter(off_screen=True, window_size=tuple(int(v) for v in size))
    try:
        pl.set_background((0.97, 0.97, 0.99))
        _add_scene(pl, scene, bounds)
        if trail is not None:
            _add(pl, pv.lines_from_points(np.c_[trail[:, 0], np.full(len(trail), 0.004), trail[:, 2]]),
                        color=(0.3, 0.3, 0.3), line_width=2)
        for p in placements:
            a = math.radians(p.facing_deg)
            _add(pl, pv.Arrow(start=(p.position[0], 0.01, p.position[1]),
                                 direction=(math.sin(a), 0.0, math.cos(a)), scale=0.5), color=(0.1, 0.6, 0.2))
        for f in frames:
            actors = [_add(pl, mesh, color=_BONE_COLOURS.get(g, (0.25, 0.25, 0.25)), smooth_shading=True)
                      for g, mesh in _figure(pos[f]).items()]
            actors.append(_add(pl, pv.PolyData(pos[f]).glyph(geom=pv.Sphere(radius=0.035), scale=False,
                                                               orient=False), color=(0.15, 0.15, 0.15)))
            target = pos[f, 0].copy()
            # Aim at mid-height of the figure (pelvis over the floor), not the pelvis itself.
            target[1] = 0.5 * (pos[f, :, 1].max() + min(0.0, pos[f, :, 1].min()))
            pl.camera_position = _camera_position(target, camera, 5.0)
            # Actors were swapped without rendering: render now, or the screenshot is the last frame's.
            pl.render()
            img = pl.screenshot(return_img=True)
            for actor in actors:
                pl.remove_actor(actor, render=False)
            buf = io.BytesIO()
            Image.fromarray(np.asarray(img)).save(buf, format="PNG")
            out.append(buf.getvalue())
    finally:
        pl.close()
    return out


def _render_overview(positions: np.ndarray, scene, placements, size=(640, 480)) -> bytes:
    """Top-down view of the root's path over the scene, with the first pose."""
    _ensure_offscreen()
    import pyvista as pv
    from PIL import Image

    pos = np.asarray(positions, dtype=np.float64)
    root = pos[:, 0]
    xz = root[:, [0, 2]]
    if scene is not None:
        # The view takes in the scene's meshes (not a whole floor plan: it may be a building).
        from .scene import mesh_polydata

        for item in scene.meshes:
            b = mesh_polydata(item).bounds
            xz = np.vstack([xz, [[b[0], b[4]], [b[1], b[5]]]])
    bounds = np.array([xz.min(axis=0), xz.max(axis=0)])
    pl = pv.Plotter(off_screen=True, window_size=tuple(size))
    try:
        pl.set_background((0.97, 0.97, 0.99))
        _add_scene(pl, scene, bounds)
        _add(pl, pv.lines_from_points(np.c_[root[:, 0], np.full(len(root), 0.01), root[:, 2]]),
                    color=(0.1, 0.1, 0.1), line_width=4)
        for k, f in enumerate((0, len(pos) - 1)):
            for g, mesh in _figure(pos[f]).items():
                _add(pl, mesh, color=_BONE_COLOURS.get(g, (0.25, 0.25, 0.25)))
        for p in placements:
            a = math.radians(p.facing_deg)
            _add(pl, pv.Arrow(start=(p.position[0], 0.02, p.position[1]),
                                 direction=(math.sin(a), 0.0, math.cos(a)), scale=0.6), color=(0.1, 0.6, 0.2))
        centre = (bounds[0] + bounds[1]) / 2
        span = float(max(bounds[1] - bounds[0]).max()) + 2.0
        pl.camera_position = [(centre[0], span * 1.6 + 2.0, centre[1] + 1e-3), (centre[0], 0.0, centre[1]),
                              (0.0, 0.0, -1.0)]
        img = pl.screenshot(return_img=True)
    finally:
        pl.close()
    buf = io.BytesIO()
    Image.fromarray(np.asarray(img)).save(buf, format="PNG")
    return buf.getvalue()


def _plot_scores(blocks: list[dict]) -> bytes:
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 2.8), dpi=100)
    ax = fig.add_subplot(111)
    for k, b in enumerate(blocks):
        t0, t1 = b["start"], b["end"]
        best = b["best_match"]
        if best is None:
            ax.barh(k, t1 - t0, left=t0, color="#cccccc", hatch="//", edgecolor="#888888")
            ax.text(t0 + 0.02, k, "no query", va="center", fontsize=8)
        else:
            ax.barh(k, t1 - t0, left=t0, color=matplotlib.colormaps["viridis"](best["score"]), edgecolor="#333333")
            ax.text(t0 + 0.02, k, f"S = {best['score']:.3f} (query {best['query']})", va="center", fontsize=8,
                    color="white" if best["score"] < 0.6 else "black")
        for h in b["matches"]:
            ax.plot(t0 + (h["frame"] - b["from_frame"]) / b["fps"] / max(b["speed"], 1e-9), k + 0.3, "v",
                    color="black", markersize=4)
    ax.set_yticks(range(len(blocks)), [f"block {b['index']}" for b in blocks])
    ax.invert_yaxis()
    ax.set_xlabel("timeline (s)")
    ax.set_title("blocks and the match score S(p, r) that chose them (triangles: matched frames)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _plot_speeds(positions: np.ndarray, fps: float, kinds: np.ndarray) -> bytes:
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    pos = np.asarray(positions, dtype=np.float64)
    t = np.arange(len(pos)) / fps
    vel = np.gradient(pos, axis=0) * fps if len(pos) > 1 else np.zeros_like(pos)
    speed = np.linalg.norm(vel, axis=-1)
    fig = Figure(figsize=(7.5, 3.0), dpi=100)
    ax = fig.add_subplot(111)
    for name in ("pelvis", "head", "l_hand", "r_hand", "l_foot", "r_foot"):
        ax.plot(t, speed[:, CANONICAL_NAMES.index(name)], label=name, linewidth=1)
    top = float(np.nanmax(speed)) if speed.size else 1.0
    for i, kind in enumerate(KINDS):
        if kind == "retrieved":
            continue
        mask = kinds == i
        if np.any(mask):
            ax.fill_between(t, 0, top, where=mask, color=_KIND_COLOURS[kind], alpha=0.15, step="mid", label=kind)
    ax.set_xlabel("composed time (s)")
    ax.set_ylabel("joint speed (m/s)")
    ax.legend(fontsize=7, ncol=5, loc="upper right")
    ax.set_title("joint speeds (shaded: synthesised frames)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _keyframe_choice(composed: Composed, limit: int) -> list[int]:
    lay = composed.layout
    frames = [0]
    for j in lay.joins:
        if j.n_frames:
            frames.append((j.frames[0] + j.frames[1]) // 2)
    for k in lay.order:
        frames.append(lay.first[k] + lay.count[k] // 2)
    frames.append(composed.n_frames - 1)
    seen: list[int] = []
    for f in frames:
        if 0 <= f < composed.n_frames and f not in seen:
            seen.append(int(f))
    return sorted(seen)[: max(1, int(limit))]


# ----------------------------------------------------------------------------- building


def build_report(input_path, db=None, *, foot_lock: bool = True, units: str = "m", render: bool = True,
                 max_keyframes: int = 8, size=(480, 360)) -> Report:
    """Verify and compose ``input_path`` and gather the report (see the module docstring).

    The verification (:func:`storage.verify.verify_input`) runs first; its result is the
    document's ``verification`` and each source's ``sha256_now`` / ``verified``. When the
    database is not this program's or a clip's stored motion is not what was imported, nothing
    is composed from it: the report holds the verification, the sources and the audit log, and
    ``composition_refused`` says why.

    Parameters
    ----------
    input_path : path
        A ``.sketchanim`` project or a ``sketchanim.sequence/1`` JSON file.
    db : path, optional
        The database; default the project's recorded database, else the user's default one.
        Opened read-only.
    foot_lock, units
        As ``sketchanim export`` (``--no-foot-lock``, ``--units``).
    render : bool
        Render key frames and plots (off: the document alone).

    Raises
    ------
    ReportError
        The input or the database cannot be used (the message names the file).
    """
    from dataclasses import replace

    from sketchanim.core.compose import PlacementSynthesisError, compose
    from sketchanim.core.measure import MeasureError, measure_all
    from sketchanim.core.timeline import TimelineError

    from .db import DatabaseError
    from .export import ExportError, export
    from .scene import Scene, SceneError, calibration_of, compose_in_context, placement_residuals
    from .sequence import SequenceError, clip_motions, load_timeline, provenance
    from .verify import VerifyError, open_database_read_only, verify_input

    src = Path(input_path)
    try:
        verification = verify_input(src, db)
    except VerifyError as exc:
        raise ReportError(str(exc)) from None
    project = verification.project
    if not verification.motion_ok:
        if not verification.database.get("recognised"):
            reason = f"the database {verification.database['path']} is not this program's: nothing in it was read"
        else:
            bad = [str(c["clip_id"]) for c in verification.sources.values() if not c.get("motion_verified")]
            reason = (f"the stored motion of clip{'s' if len(bad) > 1 else ''} {', '.join(bad)} is not the motion "
                      "imported: nothing is composed from it")
        return _unverified_report(src, project, verification, reason)
    db_path = verification.database["path"]
    try:
        database = open_database_read_only(db_path)
    except DatabaseError as exc:
        raise ReportError(str(exc)) from None
    settings = dict(project.settings) if project is not None else {}
    with database:
        db_warning = verification.database.get("mismatch")
        try:
            timeline = load_timeline(src, database)
        except (SequenceError, TimelineError) as exc:
            raise ReportError(str(exc) if str(src) in str(exc) else f"{src}: {exc}") from None
        violations = synthesis_joins(timeline)
        refused = timeline.retrieved_only and bool(violations)
        relaxed = timeline.with_retrieved_only(False) if refused else timeline

        def compose_it(tl):
            if project is not None:
                # the export's code path (scene.apply_project_context) in one composition
                return compose_in_context(tl, clip_motions(tl, database), settings, foot_lock=foot_lock)
            return compose(tl, clip_motions(tl, database), foot_lock=foot_lock)

        try:
            try:
                composed = compose_it(relaxed)
            except PlacementSynthesisError:
                # a placement that needs synthesised frames: shown relaxed, not exported
                refused, relaxed = True, timeline.with_retrieved_only(False)
                composed = compose_it(relaxed)
        except (SequenceError, TimelineError, SceneError) as exc:
            raise ReportError(f"{src}: {exc}") from None
        except DatabaseError as exc:
            # The stored motion changed (or stopped reading) after it was verified: nothing composed.
            verification = replace(verification, ok=False, problems=verification.problems + (str(exc),))
            return _unverified_report(src, project, verification, str(exc))
        if timeline.retrieved_only:
            for r in composed.placements:
                if r.needs_synthesis:
                    violations.append({"what": "placement", "kind": "placement", "a": r.block, "b": r.block,
                                       "frames": [r.frame, r.frame], "n_frames": 0, "times": [None, None],
                                       "description": r.describe() + ": honouring it needs synthesised frames"})
        doc = provenance(composed, database)
        rows = {r["id"]: r for r in database.sources()}
        checked = {s["clip_id"]: s for s in verification.sources.values()}
        for key, s in doc["sources"].items():
            if s.get("clip_id") is None:
                continue
            info = database.clip(s["clip_id"])
            row = rows.get(info.source_id, {})
            s.update({"take": info.name, "format": info.format, "frames": info.n_frames, "fps": info.fps,
                      "imported_at": row.get("imported_at"), "abs_path": row.get("abs_path")})
            if row.get("asf_path"):
                s["skeleton_file"] = {"path": row["asf_path"], "sha256": row.get("asf_sha256")}
            _merge_check(s, checked.get(s["clip_id"]))
        for s in doc["sources"].values():
            s.setdefault("sha256_now", None)
            s.setdefault("verified", False)
        doc["database"]["path"] = verification.database["path"]

    per_frame = doc["per_frame"]
    _annotate_per_frame(per_frame, composed)
    doc["verification"] = _verification_summary(verification)
    doc["input"] = dict(verification.input)
    cal = calibration_of(settings) if project is not None else None
    from sketchanim.core.calibrate import STATURE_DEFINITION
    from sketchanim.core.snapshots import stature

    doc["settings"] = {
        "foot_lock": bool(foot_lock), "units": units, "retrieved_only": timeline.retrieved_only,
        "calibration": None if cal is None else cal.to_dict(),
        "stature_m": stature(offsets=composed.motion.skeleton.offsets), "stature_definition": STATURE_DEFINITION,
        "scene": settings.get("scene"), "camera": settings.get("camera"),
    }
    if db_warning:
        doc["settings"]["database_warning"] = db_warning

    # The export the report was made with, written by the export code path in this process.
    db_abs = verification.database["path"]
    if refused:
        doc["export"] = {"command": None, "bvh_sha256": None,
                         "refused": "retrieved_only is set and the joins listed under retrieved_only need "
                                    "synthesised frames: sketchanim export refuses this sequence"}
    else:
        with tempfile.TemporaryDirectory(prefix="sketchanim-report-") as tmp:
            out = Path(tmp) / "report-export.bvh"
            try:
                export(out, composed, units=units)
            except ExportError as exc:
                raise ReportError(str(exc)) from None
            sha = file_sha256(out)
            size_b = out.stat().st_size
        cmd = export_command(src, db_abs, foot_lock=foot_lock, units=units)
        doc["export"] = {"command": cmd, "bvh_sha256": sha, "bvh_bytes": size_b,
                         "check": f"{cmd} && sha256sum rebuilt.bvh   # must print {sha}"}

    # Blocks, the queries that led to them, and the joins.
    lay = composed.layout
    hits = block_matches(project, timeline)
    blocks = []
    for k, b in enumerate(timeline.blocks):
        blocks.append({"index": k, "clip_id": b.clip_id, "source": b.source, "from_frame": b.from_frame,
                       "to_frame": b.to_frame, "start": b.start, "end": b.end, "duration": b.duration,
                       "yaw_deg": b.yaw_deg, "fps": b.fps, "speed": b.speed,
                       "composed_frames": [lay.first[k], lay.first[k] + lay.count[k] - 1],
                       "info": json.loads(json.dumps(dict(b.info), default=str)),
                       "matches": hits[k], "best_match": hits[k][0] if hits[k] else None})
    doc["blocks"] = blocks
    doc["queries_note"] = ("a sequence file records no sketches or queries: the blocks were chosen by hand or by a "
                           "script" if project is None else
                           f"{len(project.queries)} queries over {len(project.sketches)} sketches in the project")
    doc["joins"] = []
    for n, j in enumerate(lay.joins):
        doc["joins"].append({"index": n, "a": j.a, "b": j.b, "kind": j.kind, "frames": list(j.frames),
                             "n_frames": j.n_frames, "times": list(j.times),
                             "method": EASE_DESCRIPTIONS.get(j.kind, "none: the next block's first frame follows")})
    for br in composed.blends:
        for jd in doc["joins"]:
            if (jd["a"], jd["b"]) == (br.join.a, br.join.b):
                jd["foot_sliding_m_per_s"] = {"plain": [None if not np.isfinite(v) else float(v) for v in br.sliding_plain],
                                              "locked": [None if not np.isfinite(v) else float(v) for v in br.sliding_locked]}
    for r in composed.placements:
        for jd in doc["joins"]:
            if jd["b"] == r.block and not r.anchor:
                jd["placement"] = {"block": r.block, "offset_m": r.offset_m, "offset_deg": r.offset_deg,
                                   "jumps": r.jumps, "description": r.describe()}
    doc["resampling"] = EASE_DESCRIPTIONS["resampled"]
    doc["ranges"] = collapse_ranges(per_frame)
    counts = {k: int(np.sum(composed.provenance.kind == i)) for i, k in enumerate(KINDS)}
    doc["counts"] = counts
    doc["retrieved_only"] = {"set": timeline.retrieved_only, "refused": refused, "needs_synthesis": violations}

    # Measurements and placements.
    positions = composed.positions
    try:
        ms = measure_all(composed.motion, settings.get("measurements") or [])
    except MeasureError as exc:
        raise ReportError(f"{src}: settings.measurements: {exc}") from None
    doc["measurements"] = [m.to_dict() for m in ms]
    try:
        scene = Scene.from_dict(settings.get("scene"), src.resolve().parent) if project is not None else Scene()
        doc["placements"] = placement_residuals(composed, scene)
    except SceneError as exc:
        raise ReportError(f"{src}: {exc}") from None
    doc["scene_files"] = [dict(f) for f in verification.scene_files]
    doc["audit"] = _audit_section(src, project, verification)
    doc["software"]["python_packages"] = _versions()
    doc["software"]["version"] = _version()

    report = Report(doc, composed, timeline, {}, list(project.sketches) if project is not None else [],
                    verification)
    if render:
        frames = _keyframe_choice(composed, max_keyframes)
        pngs = render_keyframes(positions, frames, scene=scene, camera=settings.get("camera"), size=size,
                                trail=positions[:, 0], placements=scene.placements)
        for f, png in zip(frames, pngs):
            report.images[f"keyframe:{f}"] = png
        report.images["overview"] = _render_overview(positions, scene, scene.placements)
        report.images["scores"] = _plot_scores(blocks)
        report.images["speeds"] = _plot_speeds(positions, composed.fps, composed.provenance.kind)
    return report


def _version() -> str:
    from sketchanim import __version__

    return __version__


def _merge_check(entry: dict, checked: Mapping | None) -> None:
    """Add a source's verification (:class:`storage.verify.Verification` ``sources`` entry)."""
    if checked is None:
        entry.update({"sha256_now": None, "verified": False})
        return
    for k in ("abs_path", "sha256_now", "file_verified", "motion_verified", "motion_problem", "verified"):
        entry[k] = checked.get(k)
    if checked.get("skeleton_file"):
        entry["skeleton_file"] = dict(checked["skeleton_file"])


def _verification_summary(verification) -> dict:
    """The document's ``verification`` (FORMATS.md: ``ok``, ``problems``; with ``warnings``,
    ``checked_at`` and ``database`` beside them)."""
    return {"ok": verification.ok, "problems": list(verification.problems), "warnings": list(verification.warnings),
            "checked_at": verification.checked_at, "database": dict(verification.database)}


def _audit_section(src: Path, project, verification) -> dict:
    """The document's ``audit``: the log's verification, its anchor and its entries."""
    from . import audit as _audit

    if project is None or verification.audit is None:
        return {"path": None, "exists": False, "ok": None, "status": None, "signers": [], "n_entries": 0,
                "reason": "a sequence file has no audit log", "head": None, "anchor": None, "entries": []}
    au = dict(verification.audit)
    ap = Path(au["path"])
    try:
        entries = _audit.read_entries(ap) if ap.is_file() else []
    except (_audit.AuditError, ValueError):
        entries = []
    anchor = project.settings.get("audit_anchor")
    au.update({"exists": ap.is_file(), "anchor": anchor if isinstance(anchor, Mapping) else None,
               "entries": [_with_signer(e) for e in entries if isinstance(e, Mapping)]})
    return au


def _with_signer(entry: Mapping) -> dict:
    """An audit entry as the report shows it, with ``signer``: the fingerprint of the key whose
    signature of the entry holds (``"invalid signature (claims <fingerprint>)"`` when it does
    not, None when unsigned). Lone surrogates and non-finite numbers, which a hostile log can
    hold and no UTF-8 JSON or HTML can, are shown as U+FFFD and as text."""
    import base64
    import binascii

    from . import audit as _audit
    from . import signing

    out = _printable(dict(entry))
    out["signer"] = None
    key, sig = entry.get("key"), entry.get("sig")
    if isinstance(key, str):
        try:
            raw = base64.b64decode(key, validate=True)
            fp = signing.fingerprint(raw)
        except (binascii.Error, ValueError):
            out["signer"] = "invalid key"
            return out
        try:
            body = _audit.canonical_json(_audit.entry_body(entry)).encode("utf-8")
            holds = len(raw) == 32 and isinstance(sig, str) and signing.verify_signature(raw, body, sig)
        except (TypeError, ValueError, UnicodeEncodeError):
            holds = False
        out["signer"] = fp if holds else f"invalid signature (claims {fp})"
    return out


def _printable(value):
    """``value`` with every string's lone surrogates replaced (U+FFFD) and non-finite floats as
    their text, recursively: what a report (UTF-8, JSON without NaN) can carry."""
    if isinstance(value, str):
        return value.encode("utf-8", "surrogatepass").decode("utf-8", "replace")
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, Mapping):
        return {_printable(k): _printable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_printable(v) for v in value]
    return value


def _unverified_report(src: Path, project, verification, reason: str) -> Report:
    """A report of the verification alone: nothing composed from a database or stored motion
    that did not verify (``composition_refused`` says why)."""
    from sketchanim.core.compose import PROVENANCE_FORMAT
    from sketchanim.core.timeline import Timeline

    from .project import database_sha256
    from .verify import open_database_read_only

    db_sha = None
    if verification.database.get("recognised"):
        try:
            with open_database_read_only(verification.database["path"]) as database:
                db_sha = database_sha256(database)
        except Exception:  # noqa: BLE001 - the identity is shown when it can be read
            db_sha = None
    sources = {}
    for key, s in verification.sources.items():
        entry = {"path": s.get("path"), "sha256": s.get("sha256"), "clip_id": s.get("clip_id"), "take": s.get("take"),
                 "format": s.get("format")}
        if s.get("skeleton_file"):
            entry["skeleton_file"] = {"path": s["skeleton_file"].get("path"), "sha256": s["skeleton_file"].get("sha256")}
        _merge_check(entry, s)
        sources[key] = entry
    doc = {"format": PROVENANCE_FORMAT, "fps": None, "frames": 0,
           "software": {"name": "sketchanim", "version": _version(), "python_packages": _versions()},
           "database": {"path": verification.database["path"], "sha256": db_sha},
           "sources": sources, "per_frame": [], "verification": _verification_summary(verification),
           "input": dict(verification.input), "composition_refused": reason, "counts": {},
           "scene_files": [dict(f) for f in verification.scene_files],
           "audit": _audit_section(src, project, verification)}
    return Report(doc, None, Timeline(()), {}, [], verification)


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for name in ("numpy", "scipy", "numba", "pyvista", "vtk", "matplotlib"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


# ----------------------------------------------------------------------------- output files


def _same_file(a: Path, b: Path) -> bool:
    """``a`` and ``b`` name one file (resolved paths, or the same inode: hard links)."""
    try:
        if a.resolve() == b.resolve():
            return True
    except (OSError, RuntimeError):
        pass
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def refuse_inputs(out, protected) -> None:
    """Raise :class:`ReportError` when ``out`` is one of the ``protected`` paths (a report's inputs)."""
    o = Path(out)
    for p in protected:
        if _same_file(o, Path(p)):
            raise ReportError(f"{o}: is one of the report's inputs ({p}); it is not overwritten: choose another --out")


def write_report(report: Report, out, *, pdf: bool = False, browser: str | None = None) -> Path:
    """Write ``report`` to ``out``: ``.json`` (the provenance document), ``.html``, or ``.pdf``
    (``pdf=True`` or the suffix; the HTML page printed by a headless browser, JavaScript off).
    Every file is written atomically (a temporary file in its folder, fsync, rename): a failed
    write or print leaves an older file there as it was.

    Raises
    ------
    ReportError
        Unknown suffix; an output that is one of the report's inputs (the input file, the
        database, the audit log, a source or scene file); :class:`NoBrowserError` for a PDF
        without a browser; a print that wrote no PDF.
    """
    from .atomic import atomic_write_text

    p = Path(out)
    suffix = p.suffix.lower()
    if suffix not in (".json", ".html", ".htm", ".pdf"):
        raise ReportError(f"{p}: unknown report format {suffix or '(no suffix)'} (use .html, .json or .pdf)")
    targets = [p] + ([p.with_suffix(".pdf")] if pdf and suffix in (".html", ".htm") else [])
    protected = report.verification.protected_paths() if report.verification is not None else ()
    if report.document.get("input", {}).get("path"):
        protected = (*protected, Path(report.document["input"]["path"]))
    for t in targets:
        refuse_inputs(t, protected)
    if suffix == ".json":
        text = json.dumps(report.document, indent=1, ensure_ascii=False, allow_nan=False, default=json_default) + "\n"
        return atomic_write_text(p, text)
    if suffix == ".pdf" or pdf:
        printed = render_html(report, expand=True)
        pdf_path = targets[-1]
        if suffix != ".pdf":
            atomic_write_text(p, render_html(report))
        with tempfile.TemporaryDirectory(prefix="sketchanim-report-") as tmp:
            h = Path(tmp) / "report.html"
            h.write_text(printed, encoding="utf-8")
            html_to_pdf(h, pdf_path, browser)
        return pdf_path
    return atomic_write_text(p, render_html(report))
