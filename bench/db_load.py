"""How fast the matcher gets every snapshot: ``Database.load_snapshots`` on a synthetic database.

Builds (or reuses, with --db) a database of --snapshots snapshots over --clips clips, then times
``load_snapshots()`` on a fresh connection, and for comparison a naive per-row read of the
``snapshots`` table. The clips' motion arrays are one frame each (load_snapshots never reads
them), so the file holds what the bulk load touches plus the per-row table.

    python bench/db_load.py                      # 200k snapshots, 2000 clips
    python bench/db_load.py --snapshots 1000000
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from sketchanim.core.clip import CanonicalClip
from sketchanim.core.skeleton import canonical_skeleton
from sketchanim.storage.db import Database, PreparedClip, pack, prepare_clip


def build(path: Path, n_snapshots: int, n_clips: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    counts = rng.multinomial(n_snapshots - n_clips, np.full(n_clips, 1.0 / n_clips)) + 1
    base = prepare_clip(
        CanonicalClip(canonical_skeleton().rest_positions()[None], 120.0, "x.bvh", "bvh"), sha256="0" * 64
    )  # column values to copy
    t = time.perf_counter()
    with Database.open(path) as db:
        for i, n in enumerate(counts):
            frames = np.sort(rng.choice(20 * int(n), size=int(n), replace=False)).astype(np.int32)
            p = PreparedClip(
                source=dict(base.source, path=f"synthetic/{i:05d}.bvh", sha256=f"{i:064x}"),
                clip=dict(base.clip, name=f"{i:05d}", n_frames=20 * int(n), n_snapshots=int(n)),
                arrays={"positions": pack(np.zeros((1, 18, 3)))},
                snap_frames=frames,
                snap_positions=rng.normal(0, 0.3, (int(n), 18, 3)).astype(np.float32),
                snap_yaw=rng.uniform(-np.pi, np.pi, int(n)).astype(np.float32),
                snap_pelvis=rng.normal(0, 1, (int(n), 3)).astype(np.float32),
            )
            db.add_prepared(p)
    print(f"built {path} ({n_snapshots:,} snapshots, {n_clips:,} clips) in {time.perf_counter() - t:.1f} s")


def per_row_load(db: Database):
    rows = db.db.execute("SELECT clip_id, frame, yaw, positions FROM snapshots ORDER BY clip_id, frame").fetchall()
    pos = np.stack([np.frombuffer(r[3], "<f4").reshape(18, 3) for r in rows])
    return pos, np.array([r[0] for r in rows], np.int32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--snapshots", type=int, default=200_000)
    ap.add_argument("--clips", type=int, default=2_000)
    ap.add_argument("--db", type=Path, default=None, help="reuse or create this file (default: a temporary one)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    tmp = None
    path = args.db
    if path is None:
        tmp = tempfile.TemporaryDirectory()
        path = Path(tmp.name) / "bench.sqlite"
    if not path.exists():
        build(path, args.snapshots, args.clips)

    times, opens = [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        db = Database.open(path, create=False)
        t1 = time.perf_counter()
        s = db.load_snapshots()
        t2 = time.perf_counter()
        db.close()
        opens.append(t1 - t0)
        times.append(t2 - t1)
    assert s.positions.dtype == np.float32 and s.positions.flags.c_contiguous
    mb = s.positions.nbytes / 1e6
    print(
        f"load_snapshots: {len(s):,} snapshots [{s.positions.shape}] ({mb:.0f} MB float32) in "
        f"median {statistics.median(times) * 1e3:.0f} ms, best {min(times) * 1e3:.0f} ms "
        f"(open + migrate check {statistics.median(opens) * 1e3:.1f} ms); file {path.stat().st_size / 1e6:.0f} MB"
    )
    with Database.open(path, create=False) as db:
        t = time.perf_counter()
        pos, ids = per_row_load(db)
        dt = time.perf_counter() - t
    assert np.array_equal(pos, s.positions) and np.array_equal(ids, s.clip_ids)
    print(f"for comparison, one row per snapshot: {dt * 1e3:.0f} ms (same arrays)")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
