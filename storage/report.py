"""The forensic report of a composition: provenance of every frame, renders, plots, audit log.

:func:`build_report` composes a project (``.sketchanim``) or a ``sketchanim.sequence/1`` file
exactly as ``sketchanim export`` does (the same code path: :func:`storage.sequence.compose_sequence`
then, for a project, :func:`storage.scene.apply_project_context`), writes the BVH to a temporary
file in the same process and records its sha256, and gathers:

- the ``sketchanim.provenance/1`` document (:func:`storage.sequence.provenance`: per frame, its
  source, take and frame, or the inputs and weights it was synthesised from), with added fields
  (FORMATS.md allows them): ``input`` (the file and its sha256), ``settings`` (foot locking,
  units, calibration, scene), ``export`` (the exact rebuild command and the BVH's sha256),
  ``blocks`` (each block's window, the query results and sketches that led to it), ``joins``
  (how every join was synthesised: ease curve, interpolation), ``ranges`` (runs of consecutive
  retrieved frames of one source collapsed), ``retrieved_only`` (the joins, resampled blocks
  and placements that would need synthesis), ``measurements``, ``placements`` (per placement:
  stated, achieved and composed position / facing, the match pivot's and how the join into the
  block absorbs the difference: :func:`storage.scene.placement_residuals`) and ``audit`` (the
  log's verification);
- key frames rendered off screen (pyvista) from the project's camera, with the scene;
- plots (matplotlib, Agg) of every block's match score and of joint speeds over time.

:func:`render_html` turns it into one self-contained HTML file (images as base64 data URIs, no
external resources); :func:`html_to_pdf` prints it with a headless Chromium-family browser.

Public API (Qt-free; the window can call every one)::

    build_report(input_path, db=None, *, foot_lock=True, units="m", render=True,
                 max_keyframes=8, size=(480, 360)) -> Report
    Report.document -> dict          # the sketchanim.provenance/1 document (with the added fields)
    render_html(report, *, expand=False) -> str
    write_report(report, out, *, pdf=False, browser=None) -> Path   # .html, .json or .pdf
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

import base64
import html
import io
import json
import math
import os
import shlex
import shutil
import subprocess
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


class ReportError(ValueError):
    """A report that cannot be made (bad input, unknown output format); names the file."""


class NoBrowserError(ReportError):
    """No headless browser to print a PDF with."""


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
    """

    document: dict
    composed: Composed | None
    timeline: Timeline
    images: dict = field(default_factory=dict)
    sketches: list = field(default_factory=list)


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
    """Compose ``input_path`` and gather the report (see the module docstring).

    Parameters
    ----------
    input_path : path
        A ``.sketchanim`` project or a ``sketchanim.sequence/1`` JSON file.
    db : path, optional
        The database; default the project's recorded database, else the user's default one.
    foot_lock, units
        As ``sketchanim export`` (``--no-foot-lock``, ``--units``).
    render : bool
        Render key frames and plots (off: the document alone).

    Raises
    ------
    ReportError
        The input or the database cannot be used (the message names the file).
    """
    from sketchanim import __version__
    from sketchanim.core.compose import compose
    from sketchanim.core.measure import MeasureError, measure_all
    from sketchanim.core.timeline import TimelineError

    from . import audit as _audit
    from .db import Database, DatabaseError
    from .export import ExportError, export
    from .project import PROJECT_SUFFIX, ProjectError, load_project
    from sketchanim.core.compose import PlacementSynthesisError

    from .scene import Scene, SceneError, calibration_of, compose_in_context, placement_residuals
    from .sequence import SequenceError, clip_motions, load_timeline, provenance

    src = Path(input_path)
    if not src.is_file():
        raise ReportError(f"{src}: no such file")
    is_project = src.suffix.lower() == PROJECT_SUFFIX
    project = None
    base_dir = src.resolve().parent
    if is_project:
        try:
            project = load_project(src)
        except ProjectError as exc:
            raise ReportError(str(exc)) from None
    db_path = db
    if db_path is None and project is not None and project.database is not None and project.database.path is not None:
        db_path = project.database.path
    try:
        database = Database.open(db_path, create=False)
    except DatabaseError as exc:
        raise ReportError(str(exc)) from None
    settings = dict(project.settings) if project is not None else {}
    with database:
        db_warning = project.database.mismatch(database) if project is not None and project.database else None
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
        if timeline.retrieved_only:
            for r in composed.placements:
                if r.needs_synthesis:
                    violations.append({"what": "placement", "kind": "placement", "a": r.block, "b": r.block,
                                       "frames": [r.frame, r.frame], "n_frames": 0, "times": [None, None],
                                       "description": r.describe() + ": honouring it needs synthesised frames"})
        doc = provenance(composed, database)
        rows = {r["id"]: r for r in database.sources()}
        for key, s in doc["sources"].items():
            if s.get("clip_id") is None:
                continue
            info = database.clip(s["clip_id"])
            row = rows.get(info.source_id, {})
            s.update({"take": info.name, "format": info.format, "frames": info.n_frames, "fps": info.fps,
                      "imported_at": row.get("imported_at"), "abs_path": row.get("abs_path")})
            if row.get("asf_path"):
                s["skeleton_file"] = {"path": row["asf_path"], "sha256": row.get("asf_sha256")}
        db_abs = str(Path(database.path).resolve())
        doc["database"]["path"] = db_abs

    per_frame = doc["per_frame"]
    _annotate_per_frame(per_frame, composed)
    doc["input"] = {"path": str(src.resolve()), "kind": "project" if is_project else "sequence",
                    "sha256": file_sha256(src)}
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
        scene = Scene.from_dict(settings.get("scene"), base_dir) if project is not None else Scene()
        doc["placements"] = placement_residuals(composed, scene)
    except SceneError as exc:
        raise ReportError(f"{src}: {exc}") from None
    doc["scene_files"] = ([{"path": str(m.path), "sha256": m.sha256,
                            "sha256_now": file_sha256(m.path) if m.path.is_file() else None, "kind": "mesh"}
                           for m in scene.meshes] +
                          [{"path": str(i.path), "sha256": i.sha256,
                            "sha256_now": file_sha256(i.path) if i.path.is_file() else None, "kind": "image"}
                           for i in scene.images])

    # The audit log.
    if project is not None:
        ap = _audit.audit_path(src)
        v = _audit.verify(ap, anchor=settings.get("audit_anchor"))
        try:
            entries = _audit.read_entries(ap) if ap.exists() else []
        except _audit.AuditError:
            entries = []
        doc["audit"] = {"path": str(ap), "exists": ap.exists(), "ok": v.ok, "n_entries": v.n_entries,
                        "first_bad_index": v.first_bad_index, "reason": v.reason, "head": v.head,
                        "anchor": settings.get("audit_anchor"), "entries": entries}
    else:
        doc["audit"] = {"path": None, "exists": False, "ok": None, "n_entries": 0, "first_bad_index": None,
                        "reason": "a sequence file has no audit log", "head": None, "anchor": None, "entries": []}
    doc["software"]["python_packages"] = _versions()
    doc["software"]["version"] = __version__

    report = Report(doc, composed, timeline, {}, list(project.sketches) if project is not None else [])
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


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for name in ("numpy", "scipy", "numba", "pyvista", "vtk", "matplotlib"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


# ----------------------------------------------------------------------------- HTML

_CSS = """
body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;margin:24px;color:#222;max-width:1150px}
h1{font-size:22px}h2{font-size:17px;border-bottom:1px solid #bbb;padding-bottom:3px;margin-top:28px}
table{border-collapse:collapse;font-size:12px;margin:6px 0}td,th{border:1px solid #ccc;padding:2px 6px;text-align:left;vertical-align:top}
th{background:#eee}code,.mono{font-family:DejaVu Sans Mono,monospace;font-size:12px;word-break:break-all}
.ok{color:#1b5e20;font-weight:bold}.bad{color:#b71c1c;font-weight:bold}
.kind-retrieved{background:#e8f5e9}.kind-blend{background:#fff3e0}.kind-interpolated{background:#ffebee}.kind-resampled{background:#f3e5f5}
.frames{display:flex;flex-wrap:wrap;gap:8px}.frames figure{margin:0}.frames figcaption{font-size:11px}
pre{background:#f6f6f6;padding:8px;white-space:pre-wrap;font-size:12px}
"""


def _img(png: bytes, alt: str, width: int | None = None) -> str:
    w = f' width="{width}"' if width else ""
    return f'<img alt="{html.escape(alt)}"{w} src="data:image/png;base64,{base64.b64encode(png).decode("ascii")}">'


def _sketch_svg(sketch: Mapping, width: int = 160) -> str:
    cw, ch = (sketch.get("canvas") or [1200, 900])[:2]
    h = int(width * ch / max(cw, 1))
    parts = []
    colours = {"spine": "#333", "head": "#333", "arm": "#1565c0", "leg": "#2e7d32", "motion": "#e65100",
               "rotation": "#6a1b9a"}
    for s in sketch.get("strokes", []):
        pts = " ".join(f"{p[0]:.1f},{p[1]:.1f}" for p in s.get("points", []))
        parts.append(f'<polyline points="{pts}" fill="none" stroke="{colours.get(s.get("role"), "#000")}" '
                     f'stroke-width="6" stroke-linecap="round"/>')
    return (f'<svg width="{width}" height="{h}" viewBox="0 0 {cw} {ch}" '
            f'style="border:1px solid #ccc;background:#fff">{"".join(parts)}</svg>')


def _inputs_text(inputs) -> str:
    return "; ".join(f"{s} frame {f} × {w:.4f}" for s, f, w in inputs)


def render_html(report: Report, *, expand: bool = False) -> str:
    """One self-contained HTML page (no external resources; images as data URIs).

    ``expand`` opens the collapsible sections (the full per-frame table, the audit entries):
    what a printed copy (PDF) shows.
    """
    d = report.document
    e = html.escape
    out: list[str] = []
    a = out.append
    a("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>")
    a(f"<title>sketchanim forensic report: {e(Path(d['input']['path']).name)}</title><style>{_CSS}</style></head><body>")
    a(f"<h1>Forensic reconstruction report — {e(Path(d['input']['path']).name)}</h1>")
    cnt = d["counts"]
    a(f"<p>{d['frames']} frames at {d['fps']:g} fps ({d['frames'] / d['fps']:.3f} s) from {len(d['blocks'])} blocks: "
      + ", ".join(f"<span class='kind-{k}'>{v} {k}</span>" for k, v in cnt.items()) + ".</p>")

    a("<h2>1. Key frames</h2>")
    cam = d["settings"].get("camera") or {"azimuth_deg": 35.0, "elevation_deg": 12.0, "distance_m": 5.0}
    a(f"<p>Rendered off screen from the camera {e(json.dumps(cam))} (azimuth about +Y from +Z). "
      "Left side red, right side blue; grid squares 1 m; grey line: the root's path.</p><div class='frames'>")
    kinds = {p["i"]: p["kind"] for p in d["per_frame"]}
    for key, png in report.images.items():
        if key.startswith("keyframe:"):
            f = int(key.split(":")[1])
            a(f"<figure>{_img(png, f'frame {f}', 270)}<figcaption>frame {f} ({f / d['fps']:.3f} s, {kinds.get(f)})"
              "</figcaption></figure>")
    a("</div>")
    if "overview" in report.images:
        a(f"<figure>{_img(report.images['overview'], 'top view')}<figcaption>top view: the root's path over the "
          "scene (first and last pose; green arrows: stated placements)</figcaption></figure>")
    if d["scene_files"]:
        a("<table><tr><th>scene file</th><th>kind</th><th>sha256 at import</th><th>sha256 now</th></tr>")
        for s in d["scene_files"]:
            same = s["sha256_now"] == s["sha256"]
            a(f"<tr><td class='mono'>{e(s['path'])}</td><td>{s['kind']}</td><td class='mono'>{s['sha256']}</td>"
              f"<td class='mono {'ok' if same else 'bad'}'>{e(str(s['sha256_now']))}</td></tr>")
        a("</table>")
    if d["placements"]:
        a("<p>Placements: each refers to the block's first frame (its root on the ground and its heading about +Y, "
          "0° = +Z). The earliest placed block carries the frames before it rigidly; the join into a later placed "
          "block absorbs the difference between the placement and where the match pivot would have put it.</p>")
        a("<table><tr><th>block</th><th>frame</th><th>stated position / facing</th><th>achieved (block's first "
          "frame)</th><th>residual</th><th>composed frame</th><th>match pivot / offset</th><th>how it is joined</th></tr>")
        for p in d["placements"]:
            piv = ("—" if p.get("pivot_position") is None else
                   f"[{p['pivot_position'][0]:.3f}, {p['pivot_position'][1]:.3f}] / {p['pivot_facing_deg']:.1f}°; "
                   f"{p['offset_m']:.3f} m, {p['offset_deg']:+.1f}°")
            bad = p.get("jumps") or p.get("needs_synthesis") and d["retrieved_only"]["set"]
            a(f"<tr><td>{p['block']}</td><td>{p['frame']}</td>"
              f"<td>[{p['stated_position'][0]:.3f}, {p['stated_position'][1]:.3f}] / {p['stated_facing_deg']:.1f}°</td>"
              f"<td>[{p['achieved_position'][0]:.4f}, {p['achieved_position'][1]:.4f}] / {p['achieved_facing_deg']:.2f}°</td>"
              f"<td>{p['distance_m'] * 1000:.3f} mm, {p['facing_error_deg']:.3f}°</td>"
              f"<td>{p['frame_kind']}: [{p['composed_position'][0]:.3f}, {p['composed_position'][1]:.3f}] / "
              f"{p['composed_facing_deg']:.1f}°</td><td>{e(piv)}</td>"
              f"<td class='{'bad' if bad else ''}'>{e(p['description'])}</td></tr>")
        a("</table>")

    a("<h2>2. Identity of the inputs</h2><table>")
    rows = [("input", f"{d['input']['path']} ({d['input']['kind']})"), ("input sha256", d["input"]["sha256"]),
            ("software", f"{d['software']['name']} {d['software']['version']} — "
                         + ", ".join(f"{k} {v}" for k, v in d["software"].get("python_packages", {}).items())),
            ("database", d["database"]["path"]), ("database content sha256", d["database"]["sha256"]),
            ("settings", json.dumps({k: v for k, v in d["settings"].items() if k not in ("scene",)}, default=str))]
    for k, v in rows:
        a(f"<tr><th>{e(k)}</th><td class='mono'>{e(str(v))}</td></tr>")
    a("</table>")
    if d["settings"].get("database_warning"):
        a(f"<p class='bad'>{e(d['settings']['database_warning'])}</p>")

    a("<h2>3. Rebuilding the export</h2>")
    ex = d["export"]
    if ex.get("command"):
        a(f"<p>The BVH this report was made with has sha256 <code>{ex['bvh_sha256']}</code> ({ex['bvh_bytes']} bytes). "
          "Rebuilding it from the input gives a byte-identical file; to check, run:</p>")
        a(f"<pre>{e(ex['command'])}\nsha256sum rebuilt.bvh    # must print {ex['bvh_sha256']}</pre>")
    else:
        a(f"<p class='bad'>No export: {e(ex.get('refused', ''))}</p>")

    a("<h2>4. Sources</h2><table><tr><th>key</th><th>file (as imported)</th><th>take</th><th>clip</th>"
      "<th>fps</th><th>sha256 (database sources table)</th><th>skeleton file</th></tr>")
    for k, s in d["sources"].items():
        sk = s.get("skeleton_file")
        a(f"<tr><td>{e(k)}</td><td class='mono'>{e(str(s.get('path')))}</td><td>{e(str(s.get('take', '')))}</td>"
          f"<td>{s.get('clip_id')}</td><td>{s.get('fps', '')}</td><td class='mono'>{e(str(s.get('sha256')))}</td>"
          f"<td class='mono'>{e(sk['path'] + ' ' + str(sk['sha256'])) if sk else ''}</td></tr>")
    a("</table>")

    a("<h2>5. Blocks and the queries that led to them</h2>")
    a(f"<p>{e(d['queries_note'])}.</p><table><tr><th>block</th><th>source window</th><th>timeline</th>"
      "<th>composed frames</th><th>speed / yaw</th><th>best match</th><th>all matches in the window</th></tr>")
    for b in d["blocks"]:
        best = b["best_match"]
        bm = "—" if best is None else (f"S = {best['score']:.4f}: query {best['query']} (sketches {best['sketches']}), "
                                       f"rank {best['rank']}, frame {best['frame']}, camera {best['camera']}, swap {best['swap']}")
        allm = "; ".join(f"q{h['query']}#{h['rank']} f{h['frame']} S={h['score']:.3f}" for h in b["matches"]) or "—"
        a(f"<tr><td>{b['index']}</td><td>{e(str(b['source']))} (clip {b['clip_id']}) frames {b['from_frame']}–{b['to_frame']}</td>"
          f"<td>{b['start']:.4f}–{b['end']:.4f} s</td><td>{b['composed_frames'][0]}–{b['composed_frames'][1]}</td>"
          f"<td>{b['speed']:.4f}× / {b['yaw_deg']:g}°</td><td>{e(bm)}</td><td>{e(allm)}</td></tr>")
    a("</table>")
    if report.sketches:
        a("<div class='frames'>")
        for i, s in enumerate(report.sketches):
            a(f"<figure>{_sketch_svg(s)}<figcaption>sketch {i}</figcaption></figure>")
        a("</div>")
    if "scores" in report.images:
        a(_img(report.images["scores"], "match scores per block"))

    a("<h2>6. Joins and synthesised frames</h2><table><tr><th>join</th><th>blocks</th><th>kind</th>"
      "<th>composed frames</th><th>method (ease curve, interpolation)</th><th>foot sliding m/s (plain → locked)</th></tr>")
    for j in d["joins"]:
        fs = j.get("foot_sliding_m_per_s")
        fs_t = "" if not fs else f"{fs['plain']} → {fs['locked']}"
        fr = f"{j['frames'][0]}–{j['frames'][1]}" if j["n_frames"] else "none"
        method = j["method"] + (f"; placement: {j['placement']['description']}" if j.get("placement") else "")
        a(f"<tr><td>{j['index']}</td><td>{j['a']} → {j['b']}</td><td>{j['kind']}</td><td>{fr}</td>"
          f"<td>{e(method)}</td><td>{e(fs_t)}</td></tr>")
    a("</table>")
    a(f"<p>Resampled blocks: {e(d['resampling'])}.</p>")
    ro = d["retrieved_only"]
    if ro["set"]:
        if ro["needs_synthesis"]:
            a("<p class='bad'>Retrieved-only mode is set, and these joins or blocks would need synthesised frames "
              "(the composition below shows them only to locate the problem; no export is made):</p><ul>")
            for v in ro["needs_synthesis"]:
                if v["what"] == "placement":
                    a(f"<li>placement: {e(v['description'])} (the animation jumps at composed frame {v['frames'][0]})</li>")
                    continue
                a(f"<li>{e(v['kind'])}: {e(v['description'])}; composed frames {v['frames'][0]}–{v['frames'][1]} "
                  f"({v['n_frames']} frames)</li>")
            a("</ul>")
        else:
            a("<p class='ok'>Retrieved-only mode: every frame is a source frame (no synthesis).</p>")
    elif ro["needs_synthesis"]:
        a(f"<p>Retrieved-only mode is off; {len(ro['needs_synthesis'])} joins or blocks are synthesised (listed above).</p>")

    a("<h2>7. Provenance of every frame</h2><table><tr><th>composed frames</th><th>kind</th><th>from</th></tr>")
    for r in d["ranges"]:
        fr = f"{r['from']}–{r['to']}" if r["to"] > r["from"] else f"{r['from']}"
        if r["kind"] == "retrieved":
            src = d["sources"][r["source"]]
            what = (f"{r['source']} = {src.get('path')} (take {src.get('take', '?')}), source frames "
                    f"{r['source_from']}–{r['source_to']} (block {r['block']})")
        else:
            what = f"first: {_inputs_text(r['inputs_first'])}"
            if r["to"] > r["from"]:
                what += f"; last: {_inputs_text(r['inputs_last'])}"
        a(f"<tr class='kind-{r['kind']}'><td>{fr}</td><td>{r['kind']}</td><td>{e(what)}</td></tr>")
    a("</table>")
    a(f"<details{' open' if expand else ''}><summary>Full per-frame table ({d['frames']} rows; also in the JSON report)</summary>"
      "<table><tr><th>i</th><th>time (s)</th><th>kind</th><th>source / inputs (source, frame, weight)</th></tr>")
    for p in d["per_frame"]:
        t = p["i"] / d["fps"]
        what = f"{p['source']} frame {p['frame']}" if p["kind"] == "retrieved" else _inputs_text(p["inputs"])
        a(f"<tr class='kind-{p['kind']}'><td>{p['i']}</td><td>{t:.4f}</td><td>{p['kind']}</td><td>{e(what)}</td></tr>")
    a("</table></details>")

    a("<h2>8. Motion and measurements</h2>")
    if "speeds" in report.images:
        a(_img(report.images["speeds"], "joint speeds"))
    st = d["settings"]
    a(f"<p>Stature of the exported character: {st['stature_m']:.6f} m ({e(st['stature_definition'])})"
      + (f"; calibrated to {e(json.dumps(st['calibration']))}" if st.get("calibration") else "; not calibrated")
      + f". Units of the export: {e(st['units'])}.</p>")
    if d["measurements"]:
        a("<table><tr><th>label</th><th>frame</th><th>time (s)</th><th>what</th><th>distance (m)</th></tr>")
        for m in d["measurements"]:
            what = f"{m['a']} – {m['b']}" if m["kind"] == "joint_joint" else f"{m['a']} above the ground (y = {m['ground_y']:g})"
            a(f"<tr><td>{e(m['label'])}</td><td>{m['frame']}</td><td>{m['time_s']:.4f}</td><td>{e(what)}</td>"
              f"<td>{m['distance_m']:.4f}</td></tr>")
        a("</table>")
    else:
        a("<p>No measurements recorded.</p>")

    a("<h2>9. Audit log</h2>")
    au = d["audit"]
    if au["path"] is None:
        a(f"<p>{e(au['reason'])}.</p>")
    elif not au["exists"]:
        a(f"<p class='bad'>No audit log at <code>{e(au['path'])}</code>.</p>")
    else:
        status = (f"<span class='ok'>verified</span>: {au['n_entries']} entries, hash chain intact, head <code>{au['head']}</code>"
                  if au["ok"] else f"<span class='bad'>FAILED</span> at entry {au['first_bad_index']}: {e(au['reason'])}")
        a(f"<p><code>{e(au['path'])}</code>: {status}"
          + ("" if au.get("anchor") else " (no anchor recorded in the project: removal of the last entries would not be "
                                          "detected)") + "</p>")
        a(f"<details{' open' if expand else ''}><summary>entries</summary><table><tr><th>n</th><th>time (UTC)</th><th>action</th><th>parameters</th>"
          "<th>hash</th></tr>")
        for en in au["entries"]:
            a(f"<tr><td>{e(str(en.get('n')))}</td><td>{e(str(en.get('time')))}</td><td>{e(str(en.get('action')))}</td>"
              f"<td class='mono'>{e(json.dumps(en.get('params'), ensure_ascii=False)[:400])}</td>"
              f"<td class='mono'>{e(str(en.get('hash'))[:16])}…</td></tr>")
        a("</table></details>")
    a("</body></html>")
    return "\n".join(out)


# ----------------------------------------------------------------------------- output files


def find_browser() -> str | None:
    """A headless-capable Chromium-family browser: ``$SKETCHANIM_BROWSER``, else the first of
    chromium, chromium-browser, google-chrome(-stable), microsoft-edge, msedge on the PATH."""
    env = os.environ.get("SKETCHANIM_BROWSER")
    if env:
        return env if (shutil.which(env) or Path(env).is_file()) else None
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "microsoft-edge", "msedge"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _run_browser(browser: str | None, args: list[str], target: Path, what: str) -> Path:
    b = browser or find_browser()
    if b is None:
        raise NoBrowserError(f"{target}: no headless browser found to make the {what} (install Chromium, e.g. "
                             "'apt-get install chromium', or set SKETCHANIM_BROWSER); the HTML report is the "
                             "complete report")
    with tempfile.TemporaryDirectory(prefix="sketchanim-browser-") as profile:
        cmd = [b, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", f"--user-data-dir={profile}",
               *args]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise ReportError(f"{target}: {b} failed ({exc})") from None
    if not target.is_file() or target.stat().st_size == 0:
        tail = (proc.stderr or proc.stdout or "").strip().splitlines()[-3:]
        raise ReportError(f"{target}: {b} wrote no {what} (exit {proc.returncode}: {' / '.join(tail)})")
    return target


def html_to_pdf(html_path, pdf_path, browser: str | None = None) -> Path:
    """Print an HTML file to PDF with a headless browser (:func:`find_browser`)."""
    target = Path(pdf_path).resolve()
    target.unlink(missing_ok=True)
    return _run_browser(browser, ["--no-pdf-header-footer", f"--print-to-pdf={target}",
                                  Path(html_path).resolve().as_uri()], target, "PDF")


def html_to_png(html_path, png_path, browser: str | None = None, window_size=(1200, 2000)) -> Path:
    """A screenshot of an HTML file by a headless browser (what a reader sees first)."""
    target = Path(png_path).resolve()
    target.unlink(missing_ok=True)
    return _run_browser(browser, [f"--screenshot={target}", f"--window-size={window_size[0]},{window_size[1]}",
                                  Path(html_path).resolve().as_uri()], target, "screenshot")


def write_report(report: Report, out, *, pdf: bool = False, browser: str | None = None) -> Path:
    """Write ``report`` to ``out``: ``.json`` (the provenance document), ``.html``, or ``.pdf``
    (``pdf=True`` or the suffix; the HTML is printed by a headless browser). Atomic for JSON/HTML.

    Raises
    ------
    ReportError
        Unknown suffix; :class:`NoBrowserError` for a PDF without a browser.
    """
    from .atomic import atomic_write_text

    p = Path(out)
    suffix = p.suffix.lower()
    if suffix == ".json":
        text = json.dumps(report.document, indent=1, ensure_ascii=False, allow_nan=False, default=json_default) + "\n"
        return atomic_write_text(p, text)
    if suffix not in (".html", ".htm", ".pdf"):
        raise ReportError(f"{p}: unknown report format {suffix or '(no suffix)'} (use .html, .json or .pdf)")
    page = render_html(report)
    if suffix == ".pdf" or pdf:
        printed = render_html(report, expand=True)
        pdf_path = p if suffix == ".pdf" else p.with_suffix(".pdf")
        if suffix != ".pdf":
            atomic_write_text(p, page)
        with tempfile.TemporaryDirectory(prefix="sketchanim-report-") as tmp:
            h = Path(tmp) / "report.html"
            h.write_text(printed, encoding="utf-8")
            html_to_pdf(h, pdf_path, browser)
        return pdf_path
    return atomic_write_text(p, page)


