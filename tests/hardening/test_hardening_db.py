"""Fuzzing the snapshot database reader with mutated real databases (seeded, bounded).

Seed: a real import of two BVH takes of ../shared/mocap (two synthetic clips without them),
see _dbmutate.py. Mutations, one to four per input, applied with Python's sqlite3 as an attacker
with the file would: dropped and renamed tables, added triggers, views, tables and indexes,
column values set to text, NULL, negative, huge or infinite numbers, blobs with flipped bits,
truncated, extended, with NaN or a zero quaternion written in, other dtype and shape strings,
deleted and duplicated rows (orphans), schema_version set to 0, 99 or removed, settings that are
not JSON, snapshot frames out of range, the motion hash rewritten, ANALYZE's own tables.

The oracle (_dbmutate.check_db) opens each input read-only and runs ``Database.info``,
``load_snapshots``, ``motion_problem`` and ``clip_motion`` on every clip and the ``info``
command: each must give its result or a DatabaseError of one line naming the file, never
another exception, and the file's bytes must not change. Run with ``-s`` to see how many
inputs were tried and their outcomes. The longer run is bench/fuzz_long.py (``db_fuzz``).
"""

from __future__ import annotations

import random
import time
from collections import Counter

import pytest

from _dbmutate import N_OPS, check_db, db_fuzz, mutate_db, seed_database  # noqa: E402  (tests/hardening on sys.path)
from _testdata import mocap_root  # noqa: E402  (tests/ on sys.path via tests/conftest.py)

N_INPUTS = 1500
TIME_BUDGET_S = 60.0


@pytest.fixture(scope="module")
def seed(tmp_path_factory):
    root = mocap_root()
    return seed_database(tmp_path_factory.mktemp("dbfuzz"), root if (root / "MANIFEST.tsv").is_file() else None)


def test_the_seed_database_reads_whole(seed, tmp_path):
    assert check_db(mutate_db(seed, tmp_path / "same.sqlite", [])) == "ok"


@pytest.mark.parametrize("op", range(N_OPS))
def test_every_operation_alone(seed, tmp_path, op):
    """Each mutation on its own, a few placements: a result or a one-line refusal."""
    rng = random.Random(op)
    outcomes = Counter()
    for _ in range(6):
        ops = [(op, rng.randrange(1 << 16), rng.randrange(1 << 16))]
        outcomes[check_db(mutate_db(seed, tmp_path / "m.sqlite", ops), cli=False)] += 1
    assert sum(outcomes.values()) == 6


def test_fuzz_hostile_databases(seed, tmp_path):
    rng = random.Random(15)
    tally: Counter = Counter()
    failures = []
    t0 = time.perf_counter()
    n = 0
    while n < N_INPUTS and time.perf_counter() - t0 < TIME_BUDGET_S:
        state = rng.getstate()
        try:
            _, outcome = db_fuzz(seed, rng, tmp_path)
        except Exception as exc:  # noqa: BLE001 - every unexpected exception is a failure to report
            replay = random.Random()
            replay.setstate(state)
            from _dbmutate import random_ops

            failures.append(f"ops {random_ops(replay)}: {type(exc).__name__}: {exc}"[:600])
            outcome = "FAILED"
        tally[outcome] += 1
        n += 1
    elapsed = time.perf_counter() - t0
    print(f"\nhostile databases: {n} inputs in {elapsed:.1f} s: {dict(sorted(tally.items()))}")
    assert not failures, "\n".join(failures)
    assert n >= 100, f"only {n} inputs within {TIME_BUDGET_S} s"
    # the mutations reach every layer: recognition, the rows, the blobs, the motion hash
    kinds = {k.split()[-1] for k in tally}
    assert {"UnrecognisedDatabaseError", "DatabaseContentError", "StoredMotionError", "ok"} <= kinds, tally


def test_random_bit_flips_in_the_file_never_export_other_motion(seed, tmp_path, capsys):
    """24 copies of the database with 1 to 8 random bits of the file flipped, as a disk, a copy
    or an attacker might: ``sketchanim export`` of one sequence either writes exactly the BVH of
    the untouched database or refuses in one line naming the file. Never other motion."""
    import json
    import shutil

    from sketchanim.cli import main
    from sketchanim.storage.db import Database

    with Database.open(seed, read_only=True) as db:
        clips = db.clips()
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps({"format": "sketchanim.sequence/1", "blocks": [
        {"clip_id": c.id, "from_frame": 0, "to_frame": min(40, c.n_frames - 1), "start": 2.0 * k}
        for k, c in enumerate(clips)]}))

    def export(db_path, out):
        rc = main(["export", str(seq), "--db", str(db_path), "--out", str(out)])
        return rc, capsys.readouterr().err.strip()

    rc, err = export(seed, tmp_path / "ref.bvh")
    assert rc == 0, err
    reference = (tmp_path / "ref.bvh").read_bytes()
    rng = random.Random(24)
    size = seed.stat().st_size
    outcomes = Counter()
    for n in range(24):
        db = tmp_path / f"flip{n}.sqlite"
        shutil.copyfile(seed, db)
        data = bytearray(db.read_bytes())
        for _ in range(rng.randint(1, 8)):
            bit = rng.randrange(100 * 8, size * 8)  # past the 100-byte SQLite header
            data[bit // 8] ^= 1 << (bit % 8)
        db.write_bytes(bytes(data))
        out = tmp_path / f"flip{n}.bvh"
        rc, err = export(db, out)
        assert "Traceback" not in err
        if rc == 0:
            assert out.read_bytes() == reference, f"flip{n}: exported other motion without a word"
            outcomes["same motion"] += 1
        else:
            assert rc == 1 and "\n" not in err and str(db) in err, (rc, err)
            assert not out.exists()
            outcomes["refused: stored motion" if "stored motion" in err else "refused: other"] += 1
    print(f"bit-flipped databases exported: {dict(outcomes)}")
    assert sum(outcomes.values()) == 24 and outcomes["refused: stored motion"] > 0
