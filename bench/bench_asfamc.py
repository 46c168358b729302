"""Read time of every AMC under the shared motion-capture folder (ASF pairing + parse + FK).

Prints one line per file (frames, bones, read ms, FK ms) and the totals.

With ``--against REV`` every AMC is also read with ``storage/asfamc.py`` as it was at git
revision REV (loaded beside the current one), the two interleaved (new, old, new, old, ...):
medians of wall and process CPU time per file, MB/s totals and the ratio.

Usage: python bench/bench_asfamc.py [MOCAP_ROOT] [--against REV] [--repeat 5]   (default ../shared/mocap)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from sketchanim.storage.asfamc import load_amc


def compare(files, root: Path, rev: str, repeat: int) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bvh_parse import interleaved_files, load_revision

    old = load_revision(rev, "storage/asfamc.py")
    load_amc(files[0])
    old.load_amc(files[0])  # compile / load both kernels before timing
    print(f"\nread, this tree vs {rev} (interleaved, median of {repeat}; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())})")
    for amc, mb, r in interleaved_files(files, load_amc, lambda f: old.load_amc(f), repeat):
        if amc is None:
            print(f"all {len(files)}: {mb:.1f} MB  new {mb / r['new'][0]:.1f} MB/s  old {mb / r['old'][0]:.1f} MB/s  "
                  f"new/old {r['old'][0] / r['new'][0]:.3f} (CPU {r['old'][1] / max(r['new'][1], 1e-9):.3f}; "
                  "> 1: this tree is faster)")
        else:
            print(f"{amc.relative_to(root).as_posix():60s} {mb:6.2f} MB  new {mb / r['new'][0]:6.1f} MB/s  old "
                  f"{mb / r['old'][0]:6.1f} MB/s  new/old {r['old'][0] / r['new'][0]:.3f} "
                  f"(CPU {r['old'][1] / max(r['new'][1], 1e-9):.3f})")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "mocap")
    ap.add_argument("--against", metavar="REV", help="also read every file with storage/asfamc.py at git revision REV")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    root = args.root
    files = sorted(root.rglob("*.amc"))
    if not files:
        print(f"no .amc files under {root}")
        return 1
    total_read = total_fk = 0.0
    total_frames = 0
    for amc in files:
        t0 = time.perf_counter()
        doc = load_amc(amc)
        t1 = time.perf_counter()
        doc.world_positions()
        t2 = time.perf_counter()
        total_read += t1 - t0
        total_fk += t2 - t1
        total_frames += doc.n_frames
        size_mb = amc.stat().st_size / 1e6
        print(f"{amc.relative_to(root)}: {doc.n_frames} frames, {doc.asf.n_bones} bones, {size_mb:.2f} MB, "
              f"read {1e3 * (t1 - t0):.0f} ms, fk {1e3 * (t2 - t1):.0f} ms")
    print(f"{len(files)} files, {total_frames} frames: read {total_read:.2f} s "
          f"({1e6 * total_read / total_frames:.1f} us/frame), fk {total_fk:.2f} s")
    if args.against:
        compare(files, root, args.against, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
