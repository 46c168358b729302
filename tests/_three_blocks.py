"""Three blocks from two actors of the shared CMU data, imported into a temp database.

``build_three_blocks(tmp_path) -> (db_path, sequence_json_path)`` (a stable signature: other
tests reuse it). The blocks, all at 120 fps so every block plays its source frames unchanged:

0. ``cmu-bvh-variants/imusim/16_15.bvh`` (subject 16, walk; a centimetre BVH), frames 20-259,
   from 0.0 s;
1. ``cmu-bvh-variants/cgspeed-3dsmax/131_01.bvh`` (subject 131, start walk stop; CMU units),
   frames 200-439, from 1.8 s: it overlaps block 0 by 0.2 s (24 frames, a blend);
2. ``cmu-asfamc/131/131_04.amc`` (subject 131 again, dance; ASF/AMC), frames 100-339, from
   4.1 s: a 0.3 s gap after block 1 (interpolated).

Block 1 and 2 are another actor than block 0 (other bone lengths): the mode that poses every
block on block 0's bones re-proportions them.
"""

from __future__ import annotations

import json
from pathlib import Path

from _testdata import mocap_root

FILES = (
    "cmu-bvh-variants/imusim/16_15.bvh",
    "cmu-bvh-variants/cgspeed-3dsmax/131_01.bvh",
    "cmu-asfamc/131/131_04.amc",
)
# (file index, from_frame, to_frame, start s)
BLOCKS = ((0, 20, 259, 0.0), (1, 200, 439, 1.8), (2, 100, 339, 4.1))


def build_three_blocks(tmp_path) -> tuple[Path, Path]:
    """Import the three files into ``tmp_path/three.sqlite`` and write ``tmp_path/three.json``.

    Returns
    -------
    (db_path, sequence_json_path) : (Path, Path)
        The database and a ``sketchanim.sequence/1`` file naming its clips by ``clip_id``.

    Skips the calling test when the shared motion capture is absent.
    """
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    tmp_path = Path(tmp_path)
    root = mocap_root()
    if not all((root / f).is_file() for f in FILES):
        import pytest

        pytest.skip(f"motion-capture test data not found at {root} (set SKETCHANIM_TEST_DATA)")
    db_path = tmp_path / "three.sqlite"
    paths = [root / f for f in FILES]
    with Database.open(db_path) as db:
        report = import_paths(db, paths, jobs=1, progress=False)
        assert report.ok, [o.reason for o in report.failed]
        by_source = {Path(c.source).resolve(): c.id for c in db.clips()}
    ids = [by_source[p.resolve()] for p in paths]
    doc = {
        "format": "sketchanim.sequence/1",
        "blocks": [{"clip_id": ids[k], "from_frame": a, "to_frame": b, "start": s} for k, a, b, s in BLOCKS],
        "retrieved_only": False,
    }
    seq = tmp_path / "three.json"
    seq.write_text(json.dumps(doc, indent=1) + "\n")
    return db_path, seq
