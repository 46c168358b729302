"""End-to-end import throughput on ../shared/mocap, and where the time goes.

1. ``import_paths`` over the whole folder with --jobs workers (default 2) into a fresh
   database: wall time, MB/s of file text and frames/s, with the machine's load average (this
   machine is shared, so figures move with what else runs).
2. The same files once more in this process, one stage at a time (CPU seconds, so other
   processes matter less): hashing, loading (per format: parsing + mapping + retargeting,
   the loader's work), snapshot selection, preparing (stature, normalisation, packing) and
   the database write (this process's share of a commit).
3. What that means for the whole CMU collection (about 4M frames): the measured end-to-end
   rate, and the CPU-bound rate with --jobs cores.

    python bench/import.py [--data ../shared/mocap] [--jobs 2] [--no-stages]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from sketchanim.core import snapshots as snap
from sketchanim.storage.db import AlreadyPresentError, Database, prepare_clip
from sketchanim.storage.importer import discover, file_sha256, import_paths
from sketchanim.storage.loader import load_clip

REPO = Path(__file__).resolve().parents[1]
CMU_FRAMES = 4_000_000


def end_to_end(data: Path, jobs: int) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        load0 = os.getloadavg()[0]
        r0s, r0c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        with Database.open(Path(tmp) / "bench.sqlite") as db:
            report = import_paths(db, [data], jobs=jobs)
            size = db.file_size()
        r1s, r1c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_parent = (r1s.ru_utime + r1s.ru_stime) - (r0s.ru_utime + r0s.ru_stime)
        cpu_workers = (r1c.ru_utime + r1c.ru_stime) - (r0c.ru_utime + r0c.ru_stime)
        secs = report.seconds
        fps = report.frames / secs
        mbps = report.bytes_read / secs / 1e6
        print(
            f"end to end, {jobs} workers: {len(report.imported)} files imported, {len(report.failed)} refused, "
            f"{report.frames:,} frames -> {report.snapshots:,} snapshots ({report.frames / max(report.snapshots, 1):.1f}x) "
            f"in {secs:.1f} s: {fps:,.0f} frames/s, {mbps:.1f} MB/s of file text; database {size / 1e6:.0f} MB "
            f"(load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)"
        )
        print(
            f"  CPU used: workers {cpu_workers:.1f} s (incl. ~1 s start-up each), parent {cpu_parent:.1f} s "
            f"(hashing, unpickling, writing): {(cpu_workers + cpu_parent) / secs:.2f} of the {os.cpu_count()} cores "
            f"over the wall time; the rest went to other processes on this shared machine"
        )
        return fps, report.frames


def stages(data: Path) -> dict:
    items, _ = discover([data])
    cpu = defaultdict(float)
    frames = defaultdict(int)
    sizes = defaultdict(int)
    snap.select_frames(np.tile([1.0, 0, 0, 0], (3, 18, 1)))  # compile (or load the cached kernel) first
    with tempfile.TemporaryDirectory() as tmp, Database.open(Path(tmp) / "stages.sqlite") as db:
        for it in items:
            t = time.process_time()
            sha = file_sha256(it.path)
            cpu["hash"] += time.process_time() - t
            t = time.process_time()
            try:
                clip = load_clip(it.path)
            except (ValueError, OSError):
                continue
            cpu[f"load {it.kind}"] += time.process_time() - t
            frames[f"load {it.kind}"] += clip.n_frames
            sizes[f"load {it.kind}"] += it.size
            t = time.process_time()
            snap.select_frames(clip.motion.rotations)
            cpu["select snapshots"] += time.process_time() - t
            t = time.process_time()
            prepared = prepare_clip(clip, sha256=sha, path=it.path)
            cpu["prepare (incl. selection)"] += time.process_time() - t
            t = time.process_time()
            try:
                db.add_prepared(prepared)
            except AlreadyPresentError:
                pass
            cpu["database write"] += time.process_time() - t
            for k in ("hash", "select snapshots", "prepare (incl. selection)", "database write"):
                frames[k] += clip.n_frames
    total = sum(v for k, v in cpu.items() if k != "select snapshots")
    print("where the time goes (CPU seconds in one process; frames/s per core):")
    for k, v in sorted(cpu.items(), key=lambda kv: -kv[1]):
        extra = f", {sizes[k] / v / 1e6:.1f} MB/s" if sizes.get(k) else ""
        share = "" if k == "select snapshots" else f" {100 * v / total:5.1f}%"
        print(f"  {k:28s} {v:7.2f} s{share}  {frames[k] / max(v, 1e-9):>10,.0f} frames/s{extra}")
    return {"cpu_total": total, "frames": frames["hash"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=Path(os.environ.get("SKETCHANIM_TEST_DATA", REPO.parent / "shared" / "mocap")))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--no-stages", action="store_true", help="only the end-to-end run")
    args = ap.parse_args()
    fps, n = end_to_end(args.data, args.jobs)
    print(
        f"the CMU collection ({CMU_FRAMES / 1e6:.0f}M frames) at this end-to-end rate: {CMU_FRAMES / fps / 60:.1f} min "
        f"(goal: under 5 min, about 13,300 frames/s)"
    )
    if not args.no_stages:
        s = stages(args.data)
        per_core = s["frames"] / s["cpu_total"]
        print(
            f"CPU-bound with {args.jobs} free cores: {per_core * args.jobs:,.0f} frames/s, CMU in "
            f"{CMU_FRAMES / (per_core * args.jobs) / 60:.1f} min (the real collection's mix of formats "
            f"differs: see the per-format rates above)"
        )


if __name__ == "__main__":
    main()
