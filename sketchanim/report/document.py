"""The report document: verify, compose as ``sketchanim export`` does, and gather what the report states.

:func:`build_report` composes a project (``.sketchanim``) or a ``sketchanim.sequence/1`` file
exactly as ``sketchanim export`` does (:func:`sketchanim.storage.sequence.load_timeline`, then
for a project :func:`sketchanim.storage.scene.compose_in_context`), writes the BVH to a
temporary file in the same process and records its sha256, and gathers the
``sketchanim.provenance/1`` document with the added fields the package docstring lists
(:mod:`sketchanim.report`). The database is opened read-only.

Beside them: each source's ``conversion`` (FORMATS.md; how the file was read into metres, Y up,
on the canonical joints, from :func:`sketchanim.storage.verify.verify_input`, which reads every
verified source again) with its ``retargeting``; ``retargeting`` (the bone-lengths mode and
which offsets each source was posed on); ``database.sha256_covers`` (what the content sha256
is a hash of) and ``database.file_sha256`` (the database file's own bytes); each join's
foot sliding or ``foot_sliding_reason``; ``render_camera`` (the key frames' camera, mirrored
above the floor when the project's is below it: :func:`sketchanim.report.render.camera_above_floor`).
"""

from __future__ import annotations

import shlex
import tempfile
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path

import numpy as np

from sketchanim import __version__
from sketchanim.core.calibrate import STATURE_DEFINITION
from sketchanim.core.compose import KINDS, PROVENANCE_FORMAT, Composed, PlacementSynthesisError, compose
from sketchanim.core.measure import MeasureError, measure_all
from sketchanim.core.snapshots import stature
from sketchanim.core.timeline import Timeline, TimelineError
from sketchanim.storage.db import DatabaseError
from sketchanim.storage.export import ExportError, export
from sketchanim.storage.filehash import file_sha256
from sketchanim.storage.project import database_sha256
from sketchanim.storage.scene import Scene, SceneError, calibration_of, compose_in_context, placement_residuals
from sketchanim.storage.projectsettings import EXPORT_BONE_LENGTHS, FORENSIC_BONE_LENGTHS
from sketchanim.storage.sequence import (SequenceError, bone_lengths_of, clip_motions, load_timeline, provenance,
                                         read_sequence)
from sketchanim.storage.validation import cited as cited_validation
from sketchanim.storage.verify import VerifyError, open_database_read_only, verify_input

from .deviation import add_deviations
from .errors import ReportError
from .flags import flags
from .plots import plot_scores, plot_speeds
from .queries import block_entries
from .render import camera_above_floor, keyframe_choice, render_keyframes, render_overview
from .synthesis import EASE_DESCRIPTIONS, annotate_per_frame, collapse_ranges, join_entries, synthesis_joins
from .verification import audit_section, merge_check, printable, verification_summary

__all__ = ["Report", "build_report", "export_command"]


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
    verification : sketchanim.storage.verify.Verification or None
        What was verified when the report was made (the document's ``verification``).
    cast : sketchanim.core.cast.ComposedCast or None
        A scene of several characters: every character composed (``composed`` is then None
        and ``timeline`` empty); None for one composition.
    interactions : tuple of sketchanim.core.cast.Interaction
        The scene's measurements between characters (the document's ``interactions``).
    """

    document: dict
    composed: Composed | None
    timeline: Timeline
    images: dict = field(default_factory=dict)
    sketches: list = field(default_factory=list)
    verification: object = None
    cast: object = None
    interactions: tuple = ()


def build_report(input_path, db=None, *, foot_lock: bool = True, units: str = "m", render: bool = True,
                 max_keyframes: int = 8, size=(480, 360), bone_lengths: str | None = None) -> Report:
    """Verify and compose ``input_path`` and gather the report (see the module docstring).

    The verification (:func:`sketchanim.storage.verify.verify_input`) runs first; its result is the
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
    bone_lengths : {"own", "common"} or None
        ``"own"``: every block keeps its own clip's bone lengths, so a retrieved frame is its
        source frame only moved and turned (deviation well under 1 mm); ``"common"``: later
        blocks posed on the first block's skeleton. None: the mode the input states (a
        project's ``settings["bone_lengths"]``, a sequence file's ``"bone_lengths"``), else
        ``"own"``, the forensic default (:func:`sketchanim.storage.sequence.bone_lengths_of`).
        The rebuild command the report states names the mode whenever ``sketchanim export``
        would not pick it by itself, and always for ``"own"``.

    A project or sequence in the characters form (several people) is reported by
    :func:`sketchanim.report.cast_document.build_cast_report`: every character, and the
    interactions between them.

    Raises
    ------
    ReportError
        The input or the database cannot be used (the message names the file).
    """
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
    if verification.characters:
        # a scene of several characters (report/cast_document.py): every character, the interactions
        from .cast_document import build_cast_report

        return build_cast_report(src, verification, foot_lock=foot_lock, units=units, render=render, size=size,
                                 bone_lengths=bone_lengths, max_frames=max_keyframes)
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
            stated = settings if project is not None else read_sequence(src)  # the mode it states, if any
            bone_lengths = bone_lengths_of(stated, bone_lengths, default=FORENSIC_BONE_LENGTHS)
            export_implies = bone_lengths_of(stated, None, default=EXPORT_BONE_LENGTHS)
        except (SequenceError, TimelineError) as exc:
            raise ReportError(str(exc) if str(src) in str(exc) else f"{src}: {exc}") from None
        violations = synthesis_joins(timeline)
        refused = timeline.retrieved_only and bool(violations)
        relaxed = timeline.with_retrieved_only(False) if refused else timeline

        used_motions: dict = {}

        def compose_it(tl):
            motions = clip_motions(tl, database, bone_lengths=bone_lengths)
            used_motions.update(motions)  # their skeletons state the retargeting (_retargeting)
            if project is not None:
                # the export's code path (scene.apply_project_context) in one composition
                return compose_in_context(tl, motions, settings, foot_lock=foot_lock)
            return compose(tl, motions, foot_lock=foot_lock, bone_lengths=bone_lengths)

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
            violations.extend(_placement_violations(composed))
        doc = provenance(composed, database)
        rows = {r["id"]: r for r in database.sources()}
        checked = {s["clip_id"]: s for s in verification.sources.values()}
        for key, s in doc["sources"].items():
            if s.get("clip_id") is None:
                continue
            _describe_source(s, database.clip(s["clip_id"]), rows)
            merge_check(s, checked.get(s["clip_id"]))
        for s in doc["sources"].values():
            s.setdefault("sha256_now", None)
            s.setdefault("verified", False)
        doc["database"]["path"] = verification.database["path"]
        doc["database"].update(_database_identity(verification.database["path"]))
        doc["validation"] = cited_validation(doc["database"]["path"], doc["database"].get("sha256"))
        clip_names = _clip_names(project, database)

    per_frame = doc["per_frame"]
    annotate_per_frame(per_frame, composed)
    doc["verification"] = verification_summary(verification)
    doc["input"] = dict(verification.input)
    cal = calibration_of(settings) if project is not None else None
    doc["settings"] = {
        "foot_lock": bool(foot_lock), "units": units, "retrieved_only": timeline.retrieved_only,
        "calibration": None if cal is None else cal.to_dict(),
        "stature_m": stature(offsets=composed.motion.skeleton.offsets), "stature_definition": STATURE_DEFINITION,
        "scene": settings.get("scene"), "camera": settings.get("camera"),
    }
    if db_warning:
        doc["settings"]["database_warning"] = db_warning
    doc["retargeting"] = _retargeting(composed, relaxed, used_motions, doc)
    # the key frames' camera: a camera below the floor is rendered from the mirrored elevation
    doc["render_camera"] = camera_above_floor(settings.get("camera"))

    # The export the report was made with, written by the export code path in this process.
    db_abs = verification.database["path"]
    if refused:
        doc["export"] = {"command": None, "bvh_sha256": None,
                         "refused": "retrieved_only is set and the joins listed under retrieved_only need "
                                    "synthesised frames: sketchanim export refuses this sequence"}
    else:
        sha, size_b = _exported_bvh(composed, units)
        cmd = export_command(src, db_abs, foot_lock=foot_lock, units=units, bone_lengths=bone_lengths,
                             implied=export_implies)
        doc["export"] = {"command": cmd, "bvh_sha256": sha, "bvh_bytes": size_b,
                         "check": f"{cmd} && sha256sum rebuilt.bvh   # must print {sha}"}

    # Blocks, the queries that led to them, and the joins.
    lay = composed.layout
    blocks = block_entries(project, timeline, lay, clip_names.get)
    add_deviations(blocks, composed, db_abs)  # entry["deviation_mm"]: report/deviation.py
    _name_sources(blocks, doc["sources"])
    doc["blocks"] = blocks
    doc["queries_note"] = ("a sequence file records no sketches or queries: the blocks were chosen by hand or by a "
                           "script" if project is None else
                           f"{len(project.queries)} queries over {len(project.sketches)} sketches in the project; "
                           f"{sum(1 for b in blocks if b['found_by'] and 'problem' not in b['found_by'])} of "
                           f"{len(blocks)} blocks were added from a query's result")
    # The drawings the queries were asked with (FORMATS.md sketch/1), as the project holds them.
    doc["sketches"] = printable(list(project.sketches)) if project is not None else []
    doc["joins"] = join_entries(composed, foot_lock)  # report/synthesis.py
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
    doc["flags"] = flags(composed)  # what a reviewer should look at (report/flags.py)
    doc["scene_files"] = [dict(f) for f in verification.scene_files]
    doc["audit"] = audit_section(src, project, verification)
    doc["software"]["python_packages"] = _versions()
    doc["software"]["version"] = _version()

    report = Report(doc, composed, timeline, {}, list(project.sketches) if project is not None else [],
                    verification)
    if render:
        frames = keyframe_choice(composed, max_keyframes)
        pngs = render_keyframes(positions, frames, scene=scene, camera=settings.get("camera"), size=size,
                                trail=positions[:, 0], placements=scene.placements)
        for f, png in zip(frames, pngs):
            report.images[f"keyframe:{f}"] = png
        report.images["overview"] = render_overview(positions, scene, scene.placements)
        report.images["scores"] = plot_scores(blocks)
        report.images["speeds"] = plot_speeds(positions, composed.fps, composed.provenance.kind, doc["flags"])
    return report


#: What ``database.sha256`` covers (:func:`sketchanim.storage.project.database_sha256`).
DATABASE_CONTENT_COVERS = ("sha256 of the sorted sha256s of the imported source files (one per line): the same "
                           "imported files give the same value whatever the import order or location; it is not "
                           "the hash of the database file")


def _database_identity(path) -> dict:
    """``sha256_covers`` (what the content sha256 is of) and ``file_sha256``: the sha256 of the
    database file's bytes, read read-only (None, with ``file_sha256_problem``, when it cannot
    be read). A write-ahead log beside it (``-wal``) is not part of the file's bytes."""
    out = {"sha256_covers": DATABASE_CONTENT_COVERS, "file_sha256": None, "file_sha256_problem": None}
    try:
        out["file_sha256"] = file_sha256(path)
    except OSError as exc:
        out["file_sha256_problem"] = f"{path}: cannot be read ({exc.strerror or exc})"
    wal = Path(f"{path}-wal")
    if wal.is_file() and wal.stat().st_size > 0:
        out["file_sha256_problem"] = (f"{wal} exists ({wal.stat().st_size} bytes): changes not yet written into "
                                      "the database file are not covered by file_sha256")
    return out


def _retargeting(composed, timeline, motions: dict, doc: dict) -> dict:
    """The document's ``retargeting``, and each source's ``conversion["retargeting"]``: which
    bone offsets every block was posed on.

    The mode is the composition's ``bone_lengths`` (:data:`sketchanim.core.compose.BONE_LENGTHS`):
    ``"common"`` poses every block on the first block's clip offsets (the composition's
    skeleton), a clip with other offsets having its root translation scaled by the ratio of
    leg lengths; ``"own"`` keeps each clip's bones (:func:`sketchanim.core.compose.compose`).
    Each source states whether its clip's offsets are the composition's, their largest
    difference (mm) and the root scale the composition applied (``Composed.alignments``).
    """
    mode = str(getattr(composed, "bone_lengths", None) or "common")
    own = mode == "own"
    lay = timeline.layout()
    first = timeline.blocks[lay.order[0]]
    first_key = next((k for k, s in doc["sources"].items() if s.get("clip_id") == first.clip_id), None)
    skel = composed.motion.skeleton
    by_clip, block_of = {}, {}
    for k in lay.order:  # a source's first block in time
        b = timeline.blocks[k]
        by_clip.setdefault(b.clip_id, motions.get(b.key))
        block_of.setdefault(b.clip_id, k)
    # the root scale the composition applied (Composed.alignments), else as compose computes it
    scales = {a.block: float(a.root_scale) for a in getattr(composed, "alignments", ()) or ()}
    per_source = {}
    for key, s in doc["sources"].items():
        m = by_clip.get(s.get("clip_id"))
        if m is None:
            continue
        same = bool(np.array_equal(m.skeleton.offsets[1:], skel.offsets[1:]))
        diff_mm = float(np.max(np.linalg.norm(m.skeleton.offsets[1:] - skel.offsets[1:], axis=-1))) * 1000.0
        ratio = scales.get(block_of.get(s.get("clip_id")), 1.0 if same else _leg_ratio(skel, m.skeleton))
        if own:
            text = "its own clip's bones (per-frame joint translations); root translation not scaled"
        elif same:
            text = (f"posed on {first_key}'s bone offsets, which are its own" if key != first_key else
                    "its own bone offsets: the composition's skeleton")
        else:
            text = (f"posed on {first_key}'s bone offsets (the first block's clip): its own differ by up to "
                    f"{diff_mm:.1f} mm per bone; its root translation is scaled by the leg-length ratio {ratio:.3f}")
        entry = {"posed_on": key if own else first_key, "own_offsets": bool(own or same),
                 "max_offset_difference_mm": diff_mm, "root_scale": 1.0 if own else ratio, "description": text}
        per_source[key] = entry
        s.setdefault("conversion", {"read_from": "not recorded"})["retargeting"] = entry
    return {"bone_lengths": str(mode), "skeleton_from": first_key,
            "description": ("every block keeps its own clip's bones (per-frame joint translations); no block is "
                            "re-proportioned and no root translation scaled" if own else
                            f"every block is posed on the bone offsets of {first_key} (the first block's clip); a clip "
                            "with other offsets has its root translation scaled by the ratio of leg lengths so its "
                            "feet stay on the floor"),
            "sources": per_source}


def _leg_ratio(skel, other) -> float:
    """Leg length (rest pelvis height above the lower foot) of ``skel`` over ``other``'s: the
    factor :func:`sketchanim.core.compose.compose` scales a clip's root translation by."""
    def leg(sk):
        rest = sk.rest_positions()
        return float(rest[0, 1] - min(rest[14, 1], rest[17, 1]))
    return leg(skel) / max(leg(other), 1e-9)


def _exported_bvh(composed, units: str) -> tuple[str, int]:
    """``(sha256, bytes)`` of the BVH the export code path writes of ``composed`` in ``units``
    (written in a temporary folder, then removed). An export refused is one line (``ReportError``)."""
    with tempfile.TemporaryDirectory(prefix="sketchanim-report-") as tmp:
        out = Path(tmp) / "report-export.bvh"
        try:
            export(out, composed, units=units)
        except ExportError as exc:
            raise ReportError(str(exc)) from None
        return file_sha256(out), out.stat().st_size


def _placement_violations(composed) -> list[dict]:
    """The ``needs_synthesis`` entries (as :func:`.synthesis.synthesis_joins` writes them) of the
    placements of ``composed`` that need synthesised frames to be honoured."""
    return [{"what": "placement", "kind": "placement", "a": r.block, "b": r.block,
             "frames": [r.frame, r.frame], "n_frames": 0, "times": [None, None],
             "description": r.describe() + ": honouring it needs synthesised frames"}
            for r in composed.placements if r.needs_synthesis]


def _describe_source(entry: dict, info, rows: dict) -> None:
    """Add to a provenance ``sources`` entry what the library says of its take: ``take``,
    ``format``, ``frames``, ``fps``, ``imported_at``, ``abs_path`` and, for an ASF/AMC take,
    ``skeleton_file``. ``info``: the take's :class:`ClipInfo`; ``rows``: the library's sources by id."""
    row = rows.get(info.source_id, {})
    entry.update({"take": info.name, "format": info.format, "frames": info.n_frames, "fps": info.fps,
                  "imported_at": row.get("imported_at"), "abs_path": row.get("abs_path")})
    if row.get("asf_path"):
        entry["skeleton_file"] = {"path": row["asf_path"], "sha256": row.get("asf_sha256")}


def _clip_names(project, database) -> dict[int, str | None]:
    """``{clip_id: take name}`` of every clip the project's query results name (None for a
    clip the database lacks): the candidates' names, read while the database is open."""
    names: dict[int, str | None] = {}
    for q in project.queries if project is not None else ():
        for r in (q.get("matches") or {}).get("results") or []:
            cid = r.get("clip_id")
            if isinstance(cid, int) and not isinstance(cid, bool) and cid not in names:
                try:
                    names[cid] = database.clip(cid).name
                except (KeyError, DatabaseError, OverflowError):
                    names[cid] = None
    return names


def _name_sources(blocks: list[dict], sources: dict) -> None:
    """FORMATS.md's block fields: ``block`` (its index) and ``source``, the key of its entry in
    the document's ``sources`` (``"s1"``...); the file as imported moves to ``path``."""
    keys = {(s.get("clip_id"), s.get("path")): k for k, s in sources.items()}
    for b in blocks:
        b["block"] = b["index"]
        b["path"] = b["source"]
        b["source"] = keys.get((b["clip_id"], b["path"]))


def _version() -> str:
    return __version__


def _unverified_report(src: Path, project, verification, reason: str) -> Report:
    """A report of the verification alone: nothing composed from a database or stored motion
    that did not verify (``composition_refused`` says why)."""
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
        merge_check(entry, s)
        sources[key] = entry
    doc = {"format": PROVENANCE_FORMAT, "fps": None, "frames": 0,
           "software": {"name": "sketchanim", "version": _version(), "python_packages": _versions()},
           "database": {"path": verification.database["path"], "sha256": db_sha,
                        **_database_identity(verification.database["path"])},
           "sources": sources, "per_frame": [], "verification": verification_summary(verification),
           "input": dict(verification.input), "composition_refused": reason, "counts": {}, "flags": [],
           "scene_files": [dict(f) for f in verification.scene_files],
           "audit": audit_section(src, project, verification)}
    return Report(doc, None, Timeline(()), {}, [], verification)


def _versions() -> dict:
    out = {}
    for name in ("numpy", "scipy", "numba", "pyvista", "vtk", "matplotlib"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def export_command(input_path, db_path, out: str = "rebuilt.bvh", *, foot_lock: bool = True, units: str = "m",
                   bone_lengths: str = "common", implied: str = "common", character: str | None = None) -> str:
    """The ``sketchanim export`` command line that rebuilds the report's BVH (POSIX quoting).

    ``--bone-lengths`` is written for ``"own"`` (stated for a reader) and whenever
    ``bone_lengths`` is not ``implied``, the mode ``sketchanim export INPUT`` picks without it
    (:func:`sketchanim.storage.sequence.bone_lengths_of`); ``--character NAME`` when
    ``character`` is given (one character of a scene). ``--out FILE`` comes last."""
    args = ["sketchanim", "export", str(Path(input_path).resolve()), "--db", str(Path(db_path).resolve())]
    if units != "m":
        args += ["--units", units]
    if not foot_lock:
        args.append("--no-foot-lock")
    if bone_lengths != "common" or bone_lengths != implied:
        args += ["--bone-lengths", bone_lengths]
    if character is not None:
        args += ["--character", character]
    return shlex.join(args + ["--out", out])


