"""Read time of every AMC under the shared motion-capture folder (ASF pairing + parse + FK).

Prints one line per file (frames, bones, read ms, FK ms) and the totals.

Usage: python bench/bench_asfamc.py [MOCAP_ROOT]   (default ../shared/mocap)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from sketchanim.storage.asfamc import load_amc


def main(argv: list[str]) -> int:
    root = Path(argv[0]) if argv else Path(__file__).resolve().parents[2] / "shared" / "mocap"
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
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
