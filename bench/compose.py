"""Composition figures on real CMU walks: time to compose and export, and foot sliding in
blends with and without foot locking.

    python bench/compose.py [MOCAP_DIR]

Every pair of three walks (02_01, 16_15, 07_05; 120 fps) is blended over 0.6 s and 1.0 s
overlaps at three phase offsets; the table prints the mean horizontal foot speed over the
frames where a foot is in contact in both inputs (m/s), plain and locked. Then one long
timeline (40 blocks, about 2 minutes at 120 fps) is composed and exported to BVH, timed.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sketchanim.core.compose import compose
from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.export import export
from sketchanim.storage.loader import load_clip

REPO = Path(__file__).resolve().parents[1]
WALKS = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/16/16_15.amc", "cmu-asfamc/07/07_05.amc")


def block(c, a, z, start, **kw) -> Block:
    return Block(a, z, start, c.fps, source=c.source, n_source_frames=c.n_frames, **kw)


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else os.environ.get("SKETCHANIM_TEST_DATA", REPO.parent / "shared" / "mocap"))
    clips = [load_clip(root / w) for w in WALKS]
    motions = {c.source: c.motion for c in clips}
    print(f"{'first':>10} {'second':>10} {'overlap':>7} {'offset':>6}  {'contact L/R':>11}  {'plain L/R m/s':>15}  {'locked L/R m/s':>15}")
    plain_all, locked_all = [], []
    for i, x in enumerate(clips):
        for y in clips[i + 1 :]:
            for ov in (0.6, 1.0):
                for off in (0, 30, 60):
                    bx = block(x, 50, 300, 0.0)
                    tl = Timeline((bx, block(y, 20 + off, 250 + off, bx.end - ov)))
                    (bl,) = compose(tl, motions).blends
                    ok = bl.contact_frames >= 10
                    plain_all += list(bl.sliding_plain[ok])
                    locked_all += list(bl.sliding_locked[ok])
                    f = lambda v: " ".join(f"{t:7.3f}" for t in v)  # noqa: E731
                    print(f"{Path(x.source).stem:>10} {Path(y.source).stem:>10} {ov:7.1f} {off:6d}  "
                          f"{bl.contact_frames[0]:5d} {bl.contact_frames[1]:5d}  {f(bl.sliding_plain)}  {f(bl.sliding_locked)}")
    print(f"feet with >= 10 contact frames: {len(plain_all)}; mean sliding plain {np.mean(plain_all):.3f} m/s, "
          f"locked {np.mean(locked_all):.3f} m/s (median ratio {np.median(np.array(locked_all) / np.array(plain_all)):.2f})")

    # A long timeline: 40 blocks of 2 s alternating overlaps and gaps.
    blocks, t = [], 0.0
    for k in range(40):
        c = clips[k % 3]
        b = block(c, 20 + 7 * k % 50, 260 + 7 * k % 50, t, yaw_deg=10.0 * (k % 5))
        blocks.append(b)
        t = b.end + (-0.5 if k % 2 == 0 else 0.3)
    tl = Timeline(tuple(blocks))
    t0 = time.perf_counter()
    comp = compose(tl, motions)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        export(Path(d) / "long.bvh", comp)
        t2 = time.perf_counter()
        size = (Path(d) / "long.bvh").stat().st_size
    print(f"long timeline: {len(tl)} blocks, {comp.n_frames} frames ({comp.n_frames / comp.fps:.1f} s): "
          f"compose {1000 * (t1 - t0):.0f} ms, BVH export {1000 * (t2 - t1):.0f} ms ({size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
