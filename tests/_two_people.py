"""Two people walking toward each other, from two CMU takes of the shared data (a stable API:
the export, report, verify and window tests reuse it).

The scene (``sketchanim.sequence/1``, characters form; :func:`two_people_document`):

- **A**: ``cmu-asfamc/02/02_01.amc`` (subject 02, walk, 343 frames at 120 fps), frames
  0-342 from 0.0 s, where the take walks it (about 1.1 m/s along +Z);
- **B**: ``cmu-asfamc/16/16_15.amc`` (subject 16, walk, 471 frames at 120 fps), frames
  0-470 from :data:`B_START_S` (0.5 s), placed :data:`DISTANCE_M` (1.2 m) in front of A
  (``bearing_deg`` 0) facing A (``relative_to``), so the two walk toward each other and
  meet about 0.55 s later, pass through each other and walk apart;
- interactions: :data:`INTERACTIONS` (pelvis to pelvis, and the nearest joints of the two).

Public API::

    FILES, BLOCKS, DISTANCE_M, B_START_S, INTERACTIONS
    two_people_db(db_path) -> Path                    # imports FILES into db_path (created)
    two_people_clip_ids(db) -> (int, int)             # clip ids of A's and B's take
    two_people_document(db, *, distance_m=DISTANCE_M, b_start_s=B_START_S,
                        interactions=INTERACTIONS) -> dict
    two_people_sequence(tmp_path, db, **kw) -> Path    # writes tmp_path/two_people.json
    two_people_project(tmp_path, db, name="two_people.sketchanim", **kw) -> Path   # the project form
    build_two_people(tmp_path) -> (db_path, sequence_path)

``db`` is an open :class:`~sketchanim.storage.db.Database` or the path of one. Each function
that needs the shared data skips the calling test when it is absent.
"""

from __future__ import annotations

import json
from pathlib import Path

from _testdata import mocap_root

FILES = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/16/16_15.amc")
# per character: (name, file index, from_frame, to_frame)
BLOCKS = (("A", 0, 0, 342), ("B", 1, 0, 470))
DISTANCE_M = 1.2
B_START_S = 0.5
INTERACTIONS = (
    {"a": "A", "joint_a": "pelvis", "b": "B", "joint_b": "pelvis", "threshold_m": 0.3, "label": "pelvis - pelvis"},
    {"a": "A", "joint_a": "any", "b": "B", "joint_b": "any", "threshold_m": 0.1, "label": "nearest joints"},
)


def _skip_without_data() -> Path:
    root = mocap_root()
    if not all((root / f).is_file() for f in FILES):
        import pytest

        pytest.skip(f"motion-capture test data not found at {root} (set SKETCHANIM_TEST_DATA)")
    return root


def two_people_db(db_path) -> Path:
    """Import :data:`FILES` into the database ``db_path`` (created when absent); returns the path."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    root = _skip_without_data()
    db_path = Path(db_path)
    with Database.open(db_path) as db:
        report = import_paths(db, [root / f for f in FILES], jobs=1, progress=False)
        assert report.ok, [o.reason for o in report.failed]
    return db_path


def two_people_clip_ids(db) -> tuple[int, int]:
    """The clip ids of :data:`FILES` in ``db`` (an open Database or a path)."""
    from sketchanim.storage.db import Database

    if not isinstance(db, Database):
        with Database.open(db, read_only=True) as opened:
            return two_people_clip_ids(opened)
    root = mocap_root()
    by_source = {Path(c.source).resolve(): c.id for c in db.clips()}
    return tuple(by_source[(root / f).resolve()] for f in FILES)


def two_people_document(db, *, distance_m: float = DISTANCE_M, b_start_s: float = B_START_S,
                        interactions=INTERACTIONS) -> dict:
    """The scene as a ``sketchanim.sequence/1`` document (characters form), clips by ``clip_id``."""
    ids = two_people_clip_ids(db)
    (na, fa, a0, a1), (nb, fb, b0, b1) = BLOCKS
    doc = {
        "format": "sketchanim.sequence/1",
        "characters": [
            {"name": na, "colour": "#d62728",
             "blocks": [{"clip_id": ids[fa], "from_frame": a0, "to_frame": a1, "start": 0.0}]},
            {"name": nb, "colour": "#1f77b4",
             "blocks": [{"clip_id": ids[fb], "from_frame": b0, "to_frame": b1, "start": float(b_start_s)}],
             "placements": [{"block": 0, "relative_to": {"character": na, "distance_m": float(distance_m),
                                                         "bearing_deg": 0.0, "facing": "toward"}}]},
        ],
        "retrieved_only": False,
    }
    if interactions is not None:
        doc["interactions"] = [dict(i) for i in interactions]
    return doc


def two_people_sequence(tmp_path, db, **kw) -> Path:
    """Write :func:`two_people_document` to ``tmp_path/two_people.json``; returns its path."""
    path = Path(tmp_path) / "two_people.json"
    path.write_text(json.dumps(two_people_document(db, **kw), indent=1) + "\n")
    return path


def two_people_project(tmp_path, db, *, name: str = "two_people.sketchanim", **kw) -> Path:
    """The same scene as a project file (characters form: B's relative placement in B's
    ``settings.scene.placements``, the interactions in the shared ``settings``, the database
    recorded), saved to ``tmp_path/name``; keywords as :func:`two_people_document`."""
    from sketchanim.storage.cast import Character, with_characters
    from sketchanim.storage.db import Database
    from sketchanim.storage.project import DatabaseRef, Project, save_project

    if not isinstance(db, Database):
        with Database.open(db, read_only=True) as opened:
            return two_people_project(tmp_path, opened, name=name, **kw)
    doc = two_people_document(db, **kw)
    chars = []
    for ch in doc["characters"]:
        blocks = tuple({**b, "fps": 120.0, "n_source_frames": db.clip(b["clip_id"]).n_frames} for b in ch["blocks"])
        settings = {"scene": {"placements": ch["placements"]}} if "placements" in ch else {}
        chars.append(Character(ch["name"], ch["colour"], Project(blocks=blocks, settings=settings)))
    shared = {"interactions": doc["interactions"]} if "interactions" in doc else {}
    project = with_characters(Project(database=DatabaseRef.of(db), settings=shared), chars)
    return save_project(Path(tmp_path) / name, project)


def build_two_people(tmp_path) -> tuple[Path, Path]:
    """Import the takes into ``tmp_path/two_people.sqlite`` and write the sequence beside it.

    Returns
    -------
    (db_path, sequence_path) : (Path, Path)
    """
    db_path = two_people_db(Path(tmp_path) / "two_people.sqlite")
    return db_path, two_people_sequence(tmp_path, db_path)
