"""The report document of a scene of several characters (FORMATS.md "Several people").

Every character is reported as :mod:`.document` reports one composition, and the characters
share one world, one clock, one database and one list of sources. The document is the
``sketchanim.provenance/1`` document with, instead of ``per_frame``:

- ``characters``: per character (listed order) ``{"name", "colour", "fps", "frames",
  "start_s", "per_frame"}`` (``per_frame`` as FORMATS.md's, frames 0-based composed frames of
  that character; frame ``i`` plays at scene time ``start_s + i / fps``) with ``ranges``,
  ``counts``, ``settings`` (its calibration and stature), ``retargeting``, ``measurements``,
  ``placements`` (stated, achieved, composed; ``relative_to`` as stated), ``retrieved_only``
  and ``export`` (the ``sketchanim export --character NAME`` command that rebuilds its BVH and
  that BVH's sha256), ``sketches`` and ``queries_note``;
- ``blocks``, ``joins`` and ``flags`` of every character, each with ``"character"`` (block,
  join and frame numbers are the character's own);
- ``sources`` shared: ``s1``, ``s2``, ... over the scene
  (:func:`sketchanim.storage.verify_cast.scene_source_keys`), each source once, with
  ``characters`` (the names of those whose blocks use it);
- ``interactions`` (:meth:`sketchanim.core.cast.Interaction.summary` per measurement) and
  ``scene_clock`` ``{"fps", "start_s", "frames"}`` (scene frame ``k`` at ``start_s + k / fps``);
  the top-level ``fps`` and ``frames`` are the scene clock's.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from sketchanim.core.calibrate import STATURE_DEFINITION
from sketchanim.core.cast import ComposedCast, Interaction
from sketchanim.core.compose import KINDS
from sketchanim.core.measure import MeasureError, measure_all
from sketchanim.core.snapshots import stature
from sketchanim.core.timeline import Timeline
from sketchanim.storage.scene import SceneError, calibration_of, placement_residuals
from sketchanim.storage.sequence import provenance
from sketchanim.storage.verify_cast import character_sources, scene_source_keys

from .deviation import add_deviations
from .document import (
    _clip_names,
    _database_identity,
    _describe_source,
    _exported_bvh,
    _name_sources,
    _placement_violations,
    _retargeting,
    _version,
    _versions,
    export_command,
)
from .errors import ReportError
from .flags import flags
from .interactions import interactions_section
from .queries import block_entries
from .render import camera_above_floor
from .synthesis import (
    EASE_DESCRIPTIONS,
    annotate_per_frame,
    collapse_ranges,
    join_entries,
    synthesis_joins,
)
from .verification import audit_section, merge_check, printable, verification_summary

__all__ = ["CharacterPart", "build_cast_report", "cast_document"]


@dataclass(frozen=True)
class CharacterPart:
    """What the report states of one character besides its composition.

    Attributes
    ----------
    name, colour : str
    timeline : Timeline
        Its blocks as the file states them (``retrieved_only`` as the scene sets it).
    project : Project or None
        Its sketches and queries (:class:`sketchanim.storage.project.Project`); None for a
        sequence file.
    settings : mapping
        Its own settings: ``calibration``, ``scene.placements`` (absolute or relative form),
        ``measurements``.
    """

    name: str
    colour: str
    timeline: Timeline
    project: object | None = None
    settings: Mapping = field(default_factory=dict)


_SAFE_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def _rebuilt_name(name: str, k: int) -> str:
    """The file name the rebuild command writes for character ``k`` (``rebuilt-A.bvh``; by its
    number when the name is not a plain file name)."""
    return f"rebuilt-{name}.bvh" if _SAFE_NAME.match(name) and name not in (".", "..") else f"rebuilt-{k + 1}.bvh"


def _remap(per_frame: list[dict], keymap: Mapping[str, str]) -> None:
    """Rename the composition's own source keys in ``per_frame`` to the scene's."""
    for e in per_frame:
        if "source" in e:
            e["source"] = keymap[e["source"]]
        if "inputs" in e:
            e["inputs"] = [[keymap[s], f, w] for s, f, w in e["inputs"]]


def _needs_synthesis(timeline: Timeline, composed) -> tuple[list[dict], bool]:
    """``(needs_synthesis, refused)`` of one character under the scene's ``retrieved_only``."""
    violations = synthesis_joins(timeline)
    if timeline.retrieved_only:
        violations.extend(_placement_violations(composed))
    return violations, bool(timeline.retrieved_only and violations)


def _placements(composed, settings: Mapping) -> list[dict]:
    """The character's placements as the single report states them (stated, achieved, composed,
    how the join absorbs it), from the placements its composition applied (relative ones
    resolved), with ``relative_to`` where the settings state one relative to another character."""
    applied = SimpleNamespace(placements=[SimpleNamespace(block=r.block, position=tuple(r.stated_position),
                                                          facing_deg=r.stated_facing_deg)
                                          for r in composed.placements])
    out = placement_residuals(composed, applied)
    scene = settings.get("scene") if isinstance(settings.get("scene"), Mapping) else {}
    stated = {p.get("block"): p for p in scene.get("placements") or [] if isinstance(p, Mapping)}
    for e in out:
        rel = (stated.get(e["block"]) or {}).get("relative_to")
        if isinstance(rel, Mapping):
            e["relative_to"] = printable(dict(rel))
    return out


def _export(composed, name: str, k: int, src: Path, db_abs: str, *, foot_lock: bool, units: str, bone_lengths: str,
            implied: str, refused: Sequence[str]) -> dict:
    """The character's BVH written by the export code path in this process: its sha256 and the
    ``sketchanim export --character NAME`` command that rebuilds it. ``refused``: the characters
    retrieved-only refuses; the export composes the whole scene, so it then refuses every one."""
    if refused:
        who = ", ".join(refused)
        return {"command": None, "bvh_sha256": None,
                "refused": f"retrieved_only is set and the joins of {who} listed under retrieved_only need synthesised "
                           f"frames: sketchanim export refuses the scene, {name} included"}
    sha, size_b = _exported_bvh(composed, units)
    cmd = export_command(src, db_abs, _rebuilt_name(name, k), foot_lock=foot_lock, units=units,
                         bone_lengths=bone_lengths, implied=implied, character=name)
    return {"command": cmd, "bvh_sha256": sha, "bvh_bytes": size_b,
            "check": f"{cmd} && sha256sum {_rebuilt_name(name, k)}   # must print {sha}"}


def _motions_of(composed, timeline: Timeline) -> dict:
    """``{Block.key: Motion}`` the composition was made from (what :func:`_retargeting` reads)."""
    m = composed.motions
    if m is None:
        return {}
    if isinstance(m, Mapping):
        return dict(m)
    out = {}
    for b in timeline.blocks:
        try:
            out.setdefault(b.key, m(b))
        except (KeyError, TypeError):
            pass
    return out


def cast_document(src, cast: ComposedCast, parts: Sequence[CharacterPart], interactions: Sequence[Interaction],
                  database, verification, *, shared_settings: Mapping | None = None, project=None,
                  foot_lock: bool = True, units: str = "m", bone_lengths: str = "own",
                  export_implies: str = "common") -> dict:
    """The report document of the scene ``cast`` (see the module docstring).

    Parameters
    ----------
    src : path
        The project or sequence file.
    cast : ComposedCast
        Every character composed (relaxed where ``retrieved_only`` refuses it: shown to locate
        the problem, not exported), members named as ``parts``.
    parts : sequence of CharacterPart
        Per character, in the scene's order.
    interactions : sequence of Interaction
        The measurements between characters (:func:`sketchanim.core.cast.measure`).
    database : Database
        Open (read-only).
    verification : Verification
        What :func:`sketchanim.storage.verify.verify_input` found (scene source keys).
    shared_settings : mapping, optional
        The scene's shared settings (``scene`` meshes and images, ``camera``, ...).
    project : Project, optional
        The project (None for a sequence file): its audit log.
    """
    src = Path(src)
    shared = dict(shared_settings or {})
    names = [p.name for p in parts]
    keys = scene_source_keys([p.timeline for p in parts])
    users = character_sources(names, [p.timeline for p in parts], keys)
    db_abs = verification.database["path"]
    checked = {s["clip_id"]: s for s in verification.sources.values()}
    rows = {r["id"]: r for r in database.sources()}
    clip_names: dict = {}
    for p in parts:
        clip_names.update(_clip_names(p.project, database))
    doc: dict = {}
    sources: dict = {}
    characters, blocks, joins, all_flags, placements, needs = [], [], [], [], [], []
    refused_any = False
    counts_total = {k: 0 for k in KINDS}
    for k, part in enumerate(parts):
        member = cast.member(part.name)
        composed = member.composed
        local = provenance(composed, database)
        if not doc:
            doc = {key: local[key] for key in ("format", "software", "database") if key in local}
        keymap = {s.key: keys[s.clip_id if s.clip_id is not None else s.path] for s in composed.sources}
        for lk, entry in local["sources"].items():
            sk = keymap[lk]
            if sk in sources:
                continue
            info = database.clip(entry["clip_id"]) if entry.get("clip_id") is not None else None
            if info is not None:
                _describe_source(entry, info, rows)
            merge_check(entry, checked.get(entry.get("clip_id")))
            entry.setdefault("sha256_now", None)
            entry.setdefault("verified", False)
            entry["characters"] = list(users.get(sk, [part.name]))
            sources[sk] = entry
        per_frame = local["per_frame"]
        _remap(per_frame, keymap)
        annotate_per_frame(per_frame, composed)
        violations, refused = _needs_synthesis(part.timeline, composed)
        refused_any |= refused
        needs += [{**v, "character": part.name} for v in violations]
        sub = {"sources": {sk: sources[sk] for sk in dict.fromkeys(keymap.values())}}
        retarget = _retargeting(composed, part.timeline.with_retrieved_only(False), _motions_of(composed, part.timeline),
                                sub)
        bl = block_entries(part.project, part.timeline, composed.layout, clip_names.get)
        add_deviations(bl, composed, database)
        _name_sources(bl, sources)
        blocks += [{**b, "character": part.name} for b in bl]
        joins += [{**j, "character": part.name} for j in join_entries(composed, foot_lock)]
        all_flags += [{**f, "character": part.name} for f in flags(composed)]
        try:
            pl = _placements(composed, part.settings)
            ms = measure_all(composed.motion, part.settings.get("measurements") or [])
        except SceneError as exc:
            raise ReportError(f"{src}: {part.name}: {exc}") from None
        except MeasureError as exc:
            raise ReportError(f"{src}: {part.name}: settings.measurements: {exc}") from None
        placements += [{**p, "character": part.name} for p in pl]
        counts = {kind: int(np.sum(composed.provenance.kind == i)) for i, kind in enumerate(KINDS)}
        for kind, n in counts.items():
            counts_total[kind] += n
        cal = calibration_of(part.settings)
        proj = part.project
        characters.append({
            "name": part.name, "colour": part.colour, "fps": float(composed.fps), "frames": int(composed.n_frames),
            "start_s": round(float(member.start_s), 6), "per_frame": per_frame,
            "scene_frames": [int(round((member.start_s - cast.start_s) * cast.fps)),
                             int(round((member.end_s - cast.start_s) * cast.fps))],
            "ranges": collapse_ranges(per_frame), "counts": counts,
            "settings": {"calibration": None if cal is None else cal.to_dict(),
                         "stature_m": stature(offsets=composed.motion.skeleton.offsets),
                         "stature_definition": STATURE_DEFINITION},
            "retargeting": retarget, "measurements": [m.to_dict() for m in ms],
            "placements": pl, "retrieved_only": {"set": part.timeline.retrieved_only, "refused": refused,
                                                 "needs_synthesis": violations},
            "export": None,  # below: the export composes the whole scene
            "sketches": printable(list(proj.sketches)) if proj is not None else [],
            "queries_note": ("a sequence file records no sketches or queries: the blocks were chosen by hand or by "
                             "a script" if proj is None else
                             f"{len(proj.queries)} queries over {len(proj.sketches)} sketches of {part.name}; "
                             f"{sum(1 for b in bl if b['found_by'] and 'problem' not in b['found_by'])} of "
                             f"{len(bl)} blocks were added from a query's result"),
        })
    refused_by = [c["name"] for c in characters if c["retrieved_only"]["refused"]]
    for k, c in enumerate(characters):
        c["export"] = _export(cast.member(c["name"]).composed, c["name"], k, src, db_abs, foot_lock=foot_lock,
                              units=units, bone_lengths=bone_lengths, implied=export_implies, refused=refused_by)
    doc["database"] = dict(doc.get("database") or {})
    doc["database"]["path"] = db_abs
    doc["database"].update(_database_identity(db_abs))
    from sketchanim.storage.validation import cited as cited_validation

    doc["validation"] = cited_validation(db_abs, doc["database"].get("sha256"))
    clock = interactions_section(cast, interactions)
    doc.update({"fps": clock["scene_clock"]["fps"], "frames": clock["scene_clock"]["frames"], "sources": sources,
                "characters": characters, "scene_clock": clock["scene_clock"],
                "interactions": clock["interactions"]})
    doc["verification"] = verification_summary(verification)
    doc["input"] = dict(verification.input)
    doc["settings"] = {"foot_lock": bool(foot_lock), "units": units, "bone_lengths": bone_lengths,
                       "retrieved_only": any(p.timeline.retrieved_only for p in parts),
                       "scene": shared.get("scene"), "camera": shared.get("camera")}
    if verification.database.get("mismatch"):
        doc["settings"]["database_warning"] = verification.database["mismatch"]
    doc["render_camera"] = camera_above_floor(shared.get("camera"))
    doc["export"] = {"command": None, "bvh_sha256": None, "per_character": True,
                     "note": "a BVH holds one character: each character's export command and BVH sha256 are under "
                             "characters[].export"}
    doc["blocks"], doc["joins"], doc["flags"] = blocks, joins, all_flags
    doc["resampling"] = EASE_DESCRIPTIONS["resampled"]
    doc["counts"] = counts_total
    doc["retrieved_only"] = {"set": doc["settings"]["retrieved_only"], "refused": refused_any, "needs_synthesis": needs}
    doc["placements"] = placements
    doc["measurements"] = []
    doc["queries_note"] = "; ".join(c["queries_note"] for c in characters)
    doc["sketches"] = []
    doc["scene_files"] = [dict(f) for f in verification.scene_files]
    doc["audit"] = audit_section(src, project, verification)
    doc["software"] = dict(doc.get("software") or {"name": "sketchanim"})
    doc["software"]["python_packages"] = _versions()
    doc["software"]["version"] = _version()
    return doc


def build_cast_report(src, verification, *, foot_lock: bool = True, units: str = "m", render: bool = True,
                      size=(480, 360), bone_lengths: str | None = None, max_frames: int = 6):
    """The report of a scene of several characters (``src`` in the characters form), after its
    ``verification`` (:func:`sketchanim.storage.verify.verify_input`) found the database and
    the stored motion sound: every character composed as ``sketchanim export`` composes the
    scene (:func:`sketchanim.storage.cast.compose_cast`, relative placements resolved), the
    interactions measured, and :func:`cast_document`. ``bone_lengths`` None: the mode the file
    states, else ``"own"`` (the forensic default, as for one character).

    Raises
    ------
    ReportError
        The scene cannot be composed (the message names the file and the place).
    """
    from sketchanim.core.timeline import TimelineError
    from sketchanim.storage.cast import cast_entries, compose_cast
    from sketchanim.storage.cast import interactions as measure_interactions
    from sketchanim.storage.cast_files import characters_of, split_settings
    from sketchanim.storage.db import DatabaseError
    from sketchanim.storage.projectsettings import (
        EXPORT_BONE_LENGTHS,
        FORENSIC_BONE_LENGTHS,
    )
    from sketchanim.storage.scene import Scene
    from sketchanim.storage.sequence import bone_lengths_of
    from sketchanim.storage.verify import open_database_read_only

    from .document import Report

    src = Path(src)
    project = verification.project
    try:
        database = open_database_read_only(verification.database["path"])
    except DatabaseError as exc:
        raise ReportError(str(exc)) from None
    with database:
        try:
            entries, specs = cast_entries(src, database)
            mode = bone_lengths_of(src, bone_lengths, default=FORENSIC_BONE_LENGTHS)
            implied = bone_lengths_of(src, None, default=EXPORT_BONE_LENGTHS)
            # shown relaxed where retrieved_only refuses a character (its problems listed, no export)
            relaxed = [dataclasses.replace(e, timeline=e.timeline.with_retrieved_only(False)) for e in entries]
            cast = compose_cast(relaxed, database, foot_lock=foot_lock, bone_lengths=mode,
                                base_dir=src.resolve().parent, file=str(src))
            inters = tuple(measure_interactions(cast, specs))
        except DatabaseError as exc:
            raise ReportError(str(exc)) from None
        except (ValueError, TimelineError) as exc:
            raise ReportError(str(exc) if str(src) in str(exc) else f"{src}: {exc}") from None
        people = {ch.name: ch.project for ch in characters_of(project)} if project is not None else {}
        parts = [CharacterPart(e.name, e.colour, e.timeline, people.get(e.name), dict(e.settings or {}))
                 for e in entries]
        shared = split_settings(project.settings)[0] if project is not None else {}
        doc = cast_document(src, cast, parts, inters, database, verification, shared_settings=shared,
                            project=project, foot_lock=foot_lock, units=units, bone_lengths=mode,
                            export_implies=implied)
    sketches = [s for p in parts if p.project is not None for s in p.project.sketches]
    report = Report(doc, None, Timeline(()), {}, sketches, verification, cast, inters)
    if render:
        from .render_cast import cast_images

        try:
            scene = Scene.from_dict(shared.get("scene"), src.resolve().parent) if project is not None else Scene()
        except SceneError as exc:
            raise ReportError(f"{src}: {exc}") from None
        report.images.update(cast_images(doc, cast, inters, scene=scene, camera=shared.get("camera"), size=size,
                                         max_frames=max_frames))
    return report
