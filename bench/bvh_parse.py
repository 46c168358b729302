"""BVH read throughput on the largest files of the shared motion-capture folder.

Prints MB/s (file bytes per second, best of ``--repeat`` runs) for each of the largest
``--count`` BVH files, three ways:

- ``text``: decoding, the hierarchy and the MOTION block parsed into a float array [F, C];
- ``read``: the whole :func:`read_bvh`, adding Euler -> quaternion conversion and the Motion;
- ``write``: :func:`format_bvh` of the document with its own channels (quaternion -> Euler and
  ``%.6f`` text), for comparison.

Usage: ``python bench/bvh_parse.py [--root DIR] [--count 5] [--repeat 5]``
(default root: $SKETCHANIM_TEST_DATA or ../shared/mocap next to the repository).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from sketchanim.storage import bvh


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _text_only(path: Path) -> None:
    # The reader's own stages up to the value array, without the rotations (private API on
    # purpose: this is what the figure measures).
    text = path.read_bytes().decode("utf-8-sig")
    warns: list[str] = []
    header = bvh._parse_header(text, str(path), warns)
    bvh._parse_motion_block(text, header, str(path), warns)


def main(argv=None) -> int:
    repo = Path(__file__).resolve().parents[1]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path(os.environ.get("SKETCHANIM_TEST_DATA", repo.parent / "shared" / "mocap")))
    ap.add_argument("--count", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    files = sorted(args.root.rglob("*.bvh"), key=lambda p: p.stat().st_size, reverse=True)[: args.count]
    if not files:
        print(f"no .bvh files under {args.root}")
        return 1
    print(f"{'file':36s} {'MB':>6s} {'frames':>7s} {'joints':>6s} {'text MB/s':>10s} {'read MB/s':>10s} {'write MB/s':>11s}")
    tot_mb = tot_text = tot_read = tot_write = 0.0
    for p in files:
        mb = p.stat().st_size / 1e6
        t_text = _best(lambda: _text_only(p), args.repeat)
        t_read = _best(lambda: bvh.read_bvh(p), args.repeat)
        doc = bvh.read_bvh(p)
        t_write = _best(
            lambda: bvh.format_bvh(doc.skeleton, doc.motion, doc.end_sites, doc.channels, 6, doc.frame_time), args.repeat
        )
        tot_mb += mb
        tot_text += t_text
        tot_read += t_read
        tot_write += t_write
        name = p.relative_to(args.root).as_posix()
        print(
            f"{name:36s} {mb:6.2f} {doc.n_frames:7d} {doc.skeleton.n_joints:6d} "
            f"{mb / t_text:10.1f} {mb / t_read:10.1f} {mb / t_write:11.1f}"
        )
    print(
        f"{'all ' + str(len(files)):36s} {tot_mb:6.2f} {'':7s} {'':6s} "
        f"{tot_mb / tot_text:10.1f} {tot_mb / tot_read:10.1f} {tot_mb / tot_write:11.1f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
