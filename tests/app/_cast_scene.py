"""The two-people scene of tests/_two_people.py composed for the window's cast views.

:func:`two_people_cast` gives ``(cast, timelines, specs)``: the
:class:`~sketchanim.core.cast.ComposedCast` of A and B (B placed 1.2 m in front of A, facing
A, at its start), each character's :class:`~sketchanim.core.timeline.Timeline` and the scene's
:class:`~sketchanim.core.cast.MeasurementSpec` list. Composed with
``storage.cast.compose_cast_file`` when that exists, else here from the same document with the
same functions a single character's export uses (clip motions, ``compose_in_context`` with an
absolute placement worked out by ``core.cast.relative_pose``).
"""

from __future__ import annotations

from sketchanim.core.cast import CastMember, ComposedCast, MeasurementSpec, relative_pose, root_pose
from sketchanim.core.timeline import Block, Timeline

COLOURS = {"A": "#d62728", "B": "#1f77b4"}


def _timelines(db, doc) -> dict[str, Timeline]:
    out = {}
    for ch in doc["characters"]:
        blocks = []
        for b in ch["blocks"]:
            c = db.clip(b["clip_id"])
            blocks.append(Block(b["from_frame"], b["to_frame"], b["start"], c.fps, clip_id=c.id, source=c.source,
                                n_source_frames=c.n_frames))
        out[ch["name"]] = Timeline(tuple(blocks))
    return out


def two_people_cast(db_path, tmp_path):
    from _two_people import two_people_document, two_people_sequence

    from sketchanim.storage.db import Database
    from sketchanim.storage.scene import compose_in_context
    from sketchanim.storage.sequence import clip_motions

    with Database.open(db_path, read_only=True) as db:
        doc = two_people_document(db)
        timelines = _timelines(db, doc)
        specs = tuple(MeasurementSpec(**i) for i in doc["interactions"])
        try:
            from sketchanim.storage.cast import compose_cast_file
        except ImportError:
            compose_cast_file = None
        if compose_cast_file is not None:
            cast, specs = compose_cast_file(two_people_sequence(tmp_path, db), db)
            return cast, timelines, tuple(specs)
        members = []
        for ch in doc["characters"]:
            tl = timelines[ch["name"]]
            settings = {}
            for pl in ch.get("placements", []):
                rel = pl["relative_to"]
                anchor = root_pose(ComposedCast(tuple(members)), rel["character"], tl[pl["block"]].start)
                pos, facing = relative_pose(anchor, rel["distance_m"], rel["bearing_deg"], rel["facing"])
                settings = {"scene": {"placements": [{"block": pl["block"], "position": list(pos),
                                                      "facing_deg": facing}]}}
            composed = compose_in_context(tl, clip_motions(tl, db), settings)
            members.append(CastMember(ch["name"], ch["colour"], composed, float(tl.start)))
        return ComposedCast(tuple(members)), timelines, specs
