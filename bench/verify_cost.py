"""What the trust checks cost: recognising a database, checking stored motion, one verification.

    python bench/verify_cost.py            # the forensic case of tests/_forensic.py (3 CMU takes)
    python bench/verify_cost.py --repeat 20

Imports the three takes of ``tests/_forensic.py`` into a temporary database and times, median of
``--repeat`` runs:

- ``Database.open(read_only=True)``: recognising the file (schema compared with the migrations');
- ``clip_motion(check=False)`` against ``clip_motion()`` (blobs validated, then their sha256
  compared with ``clips.motion_sha256``), per clip;
- ``motion_problem`` per clip;
- ``verify_input`` of the forensic sequence (sources re-hashed and read again, stored motion)
  and of a signed project (plus the audit log and the project's last save).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

import _forensic as F  # noqa: E402
from _testdata import mocap_root  # noqa: E402


def timed(fn, repeat: int) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1000.0)
    return statistics.median(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=10)
    args = ap.parse_args()
    mocap = mocap_root()
    if not (mocap / "MANIFEST.tsv").is_file():
        print(f"no motion-capture data at {mocap} (set SKETCHANIM_TEST_DATA)", file=sys.stderr)
        return 1
    import json
    import os

    from sketchanim.storage.audit import save_project_logged
    from sketchanim.storage.db import Database
    from sketchanim.storage.project import load_project
    from sketchanim.storage.verify import verify_input

    with tempfile.TemporaryDirectory(prefix="verify_cost_") as tmp:
        folder = Path(tmp)
        os.environ.setdefault("SKETCHANIM_DATA_DIR", str(folder / "data"))  # the signing key
        db, clips = F.make_library(mocap, folder)
        seq = folder / "seq.json"
        seq.write_text(json.dumps(F.sequence_doc(clips)))
        proj = F.make_project(folder, db, clips)
        save_project_logged(proj, load_project(proj))
        r = args.repeat
        print(f"{len(clips)} clips; median of {r} runs (ms)")
        print(f"Database.open(read_only=True) + close: {timed(lambda: Database.open(db, read_only=True).close(), r):.2f}")
        with Database.open(db, read_only=True) as database:
            for c in sorted(clips.values(), key=lambda c: c.id):
                plain = timed(lambda: database.clip_motion(c.id, check=False), r)
                checked = timed(lambda: database.clip_motion(c.id), r)
                problem = timed(lambda: database.motion_problem(c.id), r)
                print(f"clip {c.id} {Path(c.source).name} ({c.n_frames} frames): clip_motion {plain:.1f} unchecked, "
                      f"{checked:.1f} checked; motion_problem {problem:.1f}")
        print(f"verify_input(sequence): {timed(lambda: verify_input(seq, db), r):.0f}")
        v = verify_input(proj, db)
        assert v.ok, v.problems
        print(f"verify_input(signed project): {timed(lambda: verify_input(proj, db), r):.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
